"""Small helpers shared by the command modules: flag types, scenario arguments, KEY=VALUE lists,
output locations checked before any work, JSON output.

Flag values are validated by the ``type=`` functions here, so a bad value is a one-line
argparse error naming the flag (exit 2); values that are scenario fields (``--t-end``) go
through the scenario's own validation, and its message is reworded to name the flag.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tomllib

from ..runs.outputs import check_output_dir, check_output_file, check_results_root
from ..runs.results_folder import jsonable

__all__ = ["positive_int", "nonnegative_int", "positive_float", "nonnegative_float", "tolerance",
           "optional_tolerance", "TOL_MIN", "workers", "seconds", "MAX_SECONDS",
           "finite_float", "name_list", "add_scenario_argument", "scenario_from_args",
           "dump_json", "parse_options", "parse_perturbations", "add_sweep_arguments",
           "check_output_dir", "check_output_file", "check_results_root", "check_figure", "engine_list",
           "exit_code",
           "SWEEP_TIME_LIMIT"]


def _number(text: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    return _number(text)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    v = _number(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return v


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    v = _number(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be non-negative, got {text!r}")
    return v


#: the smallest tolerance a flag takes: 100 ε (double precision; below it nothing is resolved)
TOL_MIN = 100.0 * 2.220446049250313e-16


def tolerance(text: str) -> float:
    """argparse type: a tolerance, finite and at least :data:`TOL_MIN`."""
    v = _number(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    if v < TOL_MIN:
        raise argparse.ArgumentTypeError(f"{v:g} is below 100 ε = {TOL_MIN:.2g} (double precision), "
                                         "which no computation resolves")
    return v


def optional_tolerance(text: str) -> float:
    """argparse type: 0 (off) or a :func:`tolerance`."""
    v = _number(text)
    return 0.0 if v == 0 else tolerance(text)


def _integer(text: str) -> int:
    try:
        return int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    v = _integer(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return v


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    v = _integer(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return v


def workers(text: str) -> int:
    """argparse type: a number of worker processes, 1 to four per core (more only wait, and each
    holds its own interpreter and engine libraries: a large number exhausts memory)."""
    v = positive_int(text)
    most = max(8, 4 * (os.cpu_count() or 1))
    if v > most:
        raise argparse.ArgumentTypeError(f"at most {most} (four per core), got {text!r}")
    return v


#: the longest time limit a flag takes: beyond it a limit is no limit (and overflows clocks)
MAX_SECONDS = 1e9


def seconds(text: str) -> float:
    """argparse type: a time limit in seconds, > 0 and at most :data:`MAX_SECONDS`."""
    v = positive_float(text)
    if v > MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"at most {MAX_SECONDS:g} s, got {text!r}")
    return v


def name_list(text: str) -> list[str]:
    """argparse type: a non-empty comma-separated list of names."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of names, got {text!r}")
    return names


def as_flags(message: str, fields) -> str:
    """A settings object's message in the CLI's spelling: each of ``fields`` (``min_periods``)
    as its flag (``--min-periods``)."""
    import re
    for f in sorted(fields, key=len, reverse=True):
        message = re.sub(rf"\b{f}\b", "--" + f.replace("_", "-"), message)
    return message


def engine_list(names, flag: str) -> list[str]:
    """Engine names checked against the registry and this machine; the error names ``flag``.

    ``names`` None: every engine available here.
    """
    from mbxval.engines import ENGINES, available_engines, unavailable_reason
    if names is None:
        return available_engines()
    for e in names:
        if e not in ENGINES:
            raise ValueError(f"{flag}: unknown engine {e!r} (known: {', '.join(ENGINES)})")
        why = unavailable_reason(e)
        if why:
            raise ValueError(f"{flag}: engine {e!r} is unavailable here ({why})")
    return list(dict.fromkeys(names))


def add_scenario_argument(parser, *, optional: bool = False):
    """SCENARIO positional plus the ``--set key=value`` overrides every command takes."""
    parser.add_argument("scenario", nargs="?" if optional else None,
                        help="built-in scenario name (see `mbxval scenarios`) or a TOML file")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario field, e.g. --set run.t_end=50 "
                             "--set nondimensional.q1=0.7885 (repeatable)")


def scenario_from_args(args, flags: dict | None = None):
    """The scenario of ``args.scenario`` with ``--set`` overrides and scenario-field flags.

    flags: {flag: scenario key}, e.g. {"--t-end": "run.t_end"}: a flag given on the command
    line becomes that override (in the scenario's units) and is validated by the scenario;
    an error about the key names the flag instead.
    """
    from mbxval.reference import ScenarioError, load_scenario
    sets = list(args.set)
    given = {}
    for flag, key in (flags or {}).items():
        value = getattr(args, flag.lstrip("-").replace("-", "_"), None)
        if value is not None:
            sets.append(f"{key}={value!r}")
            given[key] = flag
    try:
        return load_scenario(args.scenario, sets)
    except ScenarioError as exc:
        msg = str(exc)
        for key, flag in given.items():
            if msg.startswith(f"{key}:"):
                raise ScenarioError(flag + msg[len(key):]) from None
        raise


def dump_json(obj, stream=None):
    """Write ``obj`` as JSON (numpy values converted, non-finite floats as strings/null)."""
    json.dump(jsonable(obj), stream or sys.stdout, indent=2)
    (stream or sys.stdout).write("\n")


def parse_options(items, flag: str = "--option") -> dict:
    """``KEY=VALUE`` strings -> dict (values parsed as TOML scalars, else kept as strings)."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise ValueError(f"{flag} {item!r}: expected KEY=VALUE, e.g. integrator=dopri5")
        key, raw = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        out[key.strip().replace("-", "_")] = value
    return out


def parse_perturbations(specs) -> dict[str, list[str]]:
    """``["ENGINE:KEY=VALUE", ...]`` -> {engine: [KEY=VALUE, ...]} (engine names checked)."""
    from mbxval.engines import ENGINES
    out: dict[str, list[str]] = {}
    for spec in specs or ():
        engine, sep, assignment = str(spec).partition(":")
        if not sep or "=" not in assignment or not engine:
            raise ValueError(f"--perturb {spec!r}: expected ENGINE:KEY=VALUE, "
                             "e.g. pinocchio:wall.restitution=0.9")
        if engine not in ENGINES:
            raise ValueError(f"--perturb {spec!r}: unknown engine {engine!r} "
                             f"(known: {', '.join(ENGINES)})")
        out.setdefault(engine, []).append(assignment.strip())
    return out


#: a sweep estimated to take longer than this (wall seconds) needs --allow-long
SWEEP_TIME_LIMIT = 6 * 3600.0


def add_sweep_arguments(parser, study: str):
    """The options every sweep command shares: parallelism, store, progress."""
    g = parser.add_argument_group("parallel sweep")
    g.add_argument("--workers", type=workers, default=None, metavar="N",
                   help="local worker processes (default: all cores; 1 runs in this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask distributed cluster, e.g. tcp://host:8786 "
                        "(needs `pip install mbxval[dask]` here and on the workers)")
    g.add_argument("--store", default=f"mbxval-store/{study}-{{scenario}}-{{hash}}.jsonl",
                   metavar="PATH",
                   help="results store (JSON lines, one per finished point); {scenario} and "
                        "{hash} (of the settings) are filled in (default: %(default)s)")
    reuse = g.add_mutually_exclusive_group()  # reuse the store, or start it afresh: not both
    reuse.add_argument("--resume", action="store_true",
                       help="reuse the finished points of the store (same settings)")
    reuse.add_argument("--overwrite", action="store_true",
                       help="start an existing store afresh (the old one is kept as PATH.old, or "
                            "PATH.old.N when a backup is there: none is ever replaced); "
                            "without --resume or --overwrite an existing store is an error")
    g.add_argument("--allow-long", action="store_true",
                   help="run even when the sweep is estimated to take longer than "
                        f"{SWEEP_TIME_LIMIT / 3600:g} h")
    g.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def check_sweep_outputs(args) -> None:
    """A sweep's store (its {scenario}, {hash} placeholders filled) and its figures, if asked
    for, checked by creating them before any work."""
    if args.store:
        check_output_file(args.store.replace("{scenario}", "x").replace("{hash}", "x"), "--store")
    check_figure(args, ("", "-zoom") if getattr(args, "zoom", None) else ("",))


def check_figure(args, suffixes=("",)) -> None:
    """The files of ``--figure STEM`` (STEM{suffix}.png and .svg for each suffix), if given,
    checked by creating them before any work."""
    stem = getattr(args, "figure", None)
    if stem:
        for suffix in suffixes:
            for ext in (".png", ".svg"):
                check_output_file(stem + suffix + ext, "--figure")


def exit_code(crashes, passed: bool) -> int:
    """3 if any run crashed (reported on stderr, one line each), else 0 or 1 by ``passed``."""
    for c in crashes:
        print(f"mbxval: internal error in {c['engine']} ({c['job']}): {c['error']}", file=sys.stderr)
    if crashes:
        return 3
    return 0 if passed else 1
