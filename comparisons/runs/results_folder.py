"""The results folder: what every driver command leaves behind, machine-readable.

Format: **JSON + NPZ**.  A run folder holds::

    summary.json        the command's JSON output plus "provenance"
    scenario.toml       the scenario as run (after --set), TOML as `mbxval scenarios show` prints
    scenario.ENGINE.toml  the scenario an engine was given when it differs (--perturb)
    ENGINE.json         that engine's Result without samples: status, message, impacts,
                        contact phases, stats, engine provenance
    ENGINE.npz          the samples and the impact records as arrays

Why these two: the summaries are small nested records (dicts of lists), for
which JSON is the lingua franca -- every language and ``jq`` read it, and it
diffs well in review.  The samples are dense float64 arrays, for which numpy's
NPZ (a zip of ``.npy`` files, a documented, versioned format) is lossless,
compact, needs no dependency beyond numpy (which mbxval already requires) and
reads from other languages with a zip reader (e.g. ``cnpy``, ``npyz``).
NetCDF or Parquet would add a heavy dependency (netCDF4/h5py or pyarrow) for
no gain at these sizes (a run is at most a few hundred thousand samples).

NPZ arrays (all non-dimensional, t = α1 τ; see ``time_unit`` in ENGINE.json):
``t`` (n,), ``x`` (n, 6) with columns ψ1 ψ2 ψ3 ψ̇1 ψ̇2 ψ̇3, ``impact_t`` (k,),
``impact_constraint`` (k,) int (1, 2, 3 = O2, O3, O4), ``impact_psi``,
``impact_dpsi_minus``, ``impact_dpsi_plus`` (k, 3), ``contacts`` (c, 3) rows
(t_start, t_end, constraint), ``contact_force`` (m, 3) rows (phase index, t, normal force in
M1/l1) of the phases' force samples.

The default root is ``./results`` (``$MBXVAL_RESULTS`` overrides it); each
command writes ``ROOT/COMMAND/NAME-YYYYmmddTHHMMSSZ/`` unless given ``--out``.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import platform
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from mbxval.reference.results import ContactPhase, Impact, Result, Status

from .locks import acquire_lock, release_lock

__all__ = ["results_root", "new_run_dir", "provenance", "save_result", "load_result", "save_run",
           "load_run", "git_revision", "versions", "jsonable", "write_json", "acquire_lock", "refuse_reuse",
           "release_lock", "claim_folder"]

#: the distributions every run's provenance names besides the engines' own
#: (:attr:`mbxval.engines.Engine.distributions`)
_PACKAGES = ("mbxval", "casadi", "numpy", "scipy", "matplotlib", "xarray")


def jsonable(obj):
    """``obj`` with numpy values converted and non-finite floats as strings ("inf") or null (nan)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path, obj) -> None:
    """``obj`` as indented JSON (see :func:`jsonable`) to ``path``."""
    with open(path, "w") as fh:
        json.dump(jsonable(obj), fh, indent=2)
        fh.write("\n")


@contextlib.contextmanager
def claim_folder(path, flag: str = "--out"):
    """Hold ``path`` (created) for this process: a second command writing there is refused."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    lock = acquire_lock(path / ".mbxval", f"{flag} {path}", flag)
    try:
        yield path
    finally:
        release_lock(lock)


def results_root() -> Path:
    """``$MBXVAL_RESULTS``, else ``./results`` (validated: see :func:`.outputs.results_root`)."""
    from .outputs import results_root as root
    return root()


def new_run_dir(command: str, name: str, out: str | os.PathLike | None = None, *,
                overwrite: bool = False) -> Path:
    """The folder a command writes to (created): ``out`` if given, else a fresh stamped one.

    An ``out`` that already holds files (an earlier run's: ``summary.json``, ``check.json``,
    ``junit.xml``, ... or anything else) is refused unless ``overwrite``: two runs into one
    folder would mix their files, and the second would replace the first's.
    """
    if out is not None:
        path = refuse_reuse(out, overwrite)
    else:
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        path = results_root() / command / f"{_safe(name)}-{stamp}"
        n = 1
        while path.exists():
            n += 1
            path = path.with_name(f"{_safe(name)}-{stamp}-{n}")
    path.mkdir(parents=True, exist_ok=True)
    return path


def refuse_reuse(out, overwrite: bool = False) -> Path:
    """``out``, unless it is a folder that already holds files (an earlier run's, or anything
    else) and not ``overwrite``: a ValueError then (two runs would mix, the second replacing)."""
    path = Path(out)
    held = sorted(p.name for p in path.iterdir() if p.name != ".mbxval.lock") if path.is_dir() else []
    if held and not overwrite:
        shown = ", ".join(held[:3]) + (f" and {len(held) - 3} more" if len(held) > 3 else "")
        raise ValueError(f"--out {path}: already holds files ({shown}), e.g. an earlier run's; "
                         "choose another folder or pass --overwrite")
    return path


def _safe(name: str) -> str:
    """A file or folder name from any text: letters, digits, '-', '_' and single inner dots."""
    out = "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))
    while ".." in out:
        out = out.replace("..", "_")
    return out.strip("._") or "run"


def versions() -> dict:
    """Installed versions of mbxval, its libraries and every registered engine's distributions,
    by distribution name (None: not installed)."""
    from mbxval.engines import engine_classes
    dists = dict.fromkeys(_PACKAGES)
    for cls in engine_classes().values():
        dists.update(dict.fromkeys(cls.distributions))
    out = {"python": platform.python_version()}
    for dist in dists:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def git_revision() -> dict | None:
    """{"commit", "dirty"} of the source tree mbxval runs from, or None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                text=True, timeout=10)
        if commit.returncode != 0:
            return None
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}


def provenance(*, command: str | None = None, timings: dict | None = None, extra: dict | None = None) -> dict:
    """Versions, git revision, host and timings of a command (JSON-able)."""
    prov = {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": command if command is not None else " ".join(["mbxval", *sys.argv[1:]]),
        "versions": versions(),
        "git": git_revision(),
        "host": {"name": socket.gethostname(), "platform": platform.platform(),
                 "machine": platform.machine(), "cpus": os.cpu_count()},
        "timings": dict(timings or {}),
    }
    if extra:
        prov.update(extra)
    return prov


# ----------------------------------------------------------------- results --

def save_result(folder: Path, result: Result, *, stem: str | None = None) -> None:
    """``STEM.json`` (no samples) and ``STEM.npz`` (samples, impacts) of one Result."""
    stem = _safe(stem or result.engine)
    write_json(folder / f"{stem}.json", result.to_dict(samples=False))
    imp = result.impacts
    np.savez_compressed(
        folder / f"{stem}.npz", t=result.t, x=result.x,
        impact_t=np.array([i.t for i in imp], float),
        impact_constraint=np.array([i.constraint for i in imp], np.int64),
        impact_psi=np.array([i.psi for i in imp], float).reshape(-1, 3),
        impact_dpsi_minus=np.array([i.dpsi_minus for i in imp], float).reshape(-1, 3),
        impact_dpsi_plus=np.array([i.dpsi_plus for i in imp], float).reshape(-1, 3),
        contacts=np.array([[c.t_start, c.t_end, c.constraint] for c in result.contacts],
                          float).reshape(-1, 3),
        contact_force=np.array([[k, t, f] for k, c in enumerate(result.contacts)
                                for t, f in zip(c.force_t, c.force)], float).reshape(-1, 3))


def load_result(folder: Path, stem: str) -> Result:
    """The :class:`Result` saved by :func:`save_result` (provenance and stats included)."""
    folder = Path(folder)
    meta = json.loads((folder / f"{stem}.json").read_text())
    with np.load(folder / f"{stem}.npz") as z:
        impacts = tuple(Impact(t=float(t), constraint=int(c), psi=p, dpsi_minus=m, dpsi_plus=q)
                        for t, c, p, m, q in zip(z["impact_t"], z["impact_constraint"], z["impact_psi"],
                                                 z["impact_dpsi_minus"], z["impact_dpsi_plus"]))
        forces = z["contact_force"] if "contact_force" in z.files else np.zeros((0, 3))
        contacts = tuple(ContactPhase(float(a), float(b), int(c),
                                      tuple(forces[forces[:, 0] == k, 1].tolist()),
                                      tuple(forces[forces[:, 0] == k, 2].tolist()))
                         for k, (a, b, c) in enumerate(z["contacts"]))
        t, x = z["t"], z["x"]
    fin = meta["final"]
    return Result(engine=meta["engine"], t=t, x=x, impacts=impacts, contacts=contacts,
                  t_final=float(fin["t"]), x_final=np.array(fin["psi"] + fin["dpsi"], float),
                  status=Status[meta["status"]], message=meta.get("message", ""),
                  stats=meta.get("stats", {}), provenance=meta.get("provenance", {}))


def save_run(folder: Path, summary: dict, *, scenarios: dict | None = None,
             results: dict | None = None) -> Path:
    """Write a run folder: ``summary.json``, ``scenario*.toml`` and one JSON + NPZ per result.

    scenarios: file stem -> Scenario (written as ``STEM.toml``);
    results: file stem -> Result.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for stem, sc in (scenarios or {}).items():
        (folder / f"{_safe(stem)}.toml").write_text(sc.to_toml())
    for stem, res in (results or {}).items():
        save_result(folder, res, stem=stem)
    write_json(folder / "summary.json", summary)
    return folder


def load_run(folder) -> tuple[dict, dict]:
    """(summary, {stem: Result}) of a run folder."""
    folder = Path(folder)
    summary = json.loads((folder / "summary.json").read_text())
    results = {p.stem: load_result(folder, p.stem) for p in sorted(folder.glob("*.npz"))}
    return summary, results
