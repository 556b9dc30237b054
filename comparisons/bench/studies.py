"""Benchmarks of the paper's studies: bifurcation points and basin cells, serial vs all cores.

:func:`run` is what ``mbxval bench`` calls.  It times

* a bifurcation point (Fig. 4a's mix: three seeds, both directions, the
  default settings of ``mbxval bifurcation``) and a basin cell (default
  settings of ``mbxval basins``, the paper's ψ2, ψ3 family at q1 = 0.75),
  once in this process (serial) and once on all cores (local processes);
* the recurrence rules (:mod:`mbxval.comparisons.studies.sections.recurrence`) on
  Fig. 6a's 50x50 grid (q1 = 0.7885): mean periods per cell, and the share
  of cells labelled as the current rules label them (recurrence off), on that
  grid with ``full``, on a 12x12 grid otherwise;
* Dask scaling: one basins sweep on a distributed ``LocalCluster`` of 1 and
  of 2 worker processes (speedup and efficiency = speedup / workers, best of
  two runs each, and the workers' CPU seconds);
* unless ``quick``: the whole of Fig. 4a at 400 points (three seeds, both
  directions) and the 100x100 basin of Fig. 5a, on all cores.

``quick`` keeps to a few points and cells and extrapolates the full-scale
times from the measured per-point and per-cell costs (small sweeps pay the
worker start-up, so their speedup understates the full runs').  Every sweep
reports its wall time and the CPU time of this process and of its worker
processes: on a machine shared with other work the wall time grows, the CPU
time does not, and CPU time / cores is the wall time the sweep takes on
quiet cores.  Targets of issue 14 (2 cores): Fig. 4a at 400 points in under
90 s, the 100x100 basin in under 60 s, at most 25 periods per cell on Fig.
6a with the current rules' label on at least 99 % of its cells.  No
assertion is made here: the numbers are printed (:func:`summary_lines`).
"""
from __future__ import annotations

import logging
import os
import resource
import tempfile
import time
import warnings

import numpy as np

__all__ = ["run", "TARGETS", "summary_lines", "label_agreement"]

#: seconds allowed on 2 cores, periods per cell, share of cells (issue 14)
TARGETS = {"fig4a_400": 90.0, "basin_100x100": 60.0, "fig6a_mean_periods": 25.0,
           "fig6a_agreement": 0.99}


_SEEDS: dict = {}


def _seeds():
    """The three continuation seeds of Fig. 4 (found once, outside every timing)."""
    from mbxval.reference import load_scenario

    from .. import studies
    if "fig4" not in _SEEDS:
        sc = load_scenario("paper-q07885-green")
        _SEEDS["fig4"] = [s.state for s in studies.discover_seeds(sc, 3)]
    return _SEEDS["fig4"]


def _cpu() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its finished child processes."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def _timed(fn):
    """``fn()`` with its wall time and CPU times: ``(result, {"wall_s", "cpu_s", "cpu_main_s",
    "cpu_workers_s"})``; worker processes count once they have ended (a local pool ends with
    its sweep; Dask workers are not children of this process and do not count)."""
    c0, t0 = _cpu(), time.perf_counter()
    res = fn()
    wall, c1 = time.perf_counter() - t0, _cpu()
    main, workers = c1[0] - c0[0], c1[1] - c0[1]
    return res, {"wall_s": wall, "cpu_s": main + workers, "cpu_main_s": main,
                 "cpu_workers_s": workers}


def _fig4a(points: int, *, workers, store=None, recurrence: bool = True):
    """Fig. 4a as ``mbxval bifurcation`` runs it: 3 seeds, both directions, default settings."""
    from mbxval.reference import load_scenario

    from .. import studies
    sc = load_scenario("paper-q07885-green")
    seeds = _seeds()
    return _timed(lambda: studies.bifurcation(
        sc, param="q1", lo=0.75, hi=0.7885, points=points, seeds=seeds,
        settings=studies.BifurcationSettings(recurrence=recurrence),
        run=studies.SweepOptions(workers=workers, progress=False, store=store)))


def _basin(n: int, *, workers=None, scheduler=None, store=None, scenario="paper-q0750-green",
           recurrence: bool = True, exponent_periods: int | None = None):
    """A basin as ``mbxval basins`` runs it: Fig. 5a (q1 = 0.75, mostly the hyperchaotic
    attractor) by default, Fig. 6a with ``scenario="paper-q07885-green"``."""
    from mbxval.reference import load_scenario

    from .. import studies
    sc = load_scenario(scenario)
    kw = {} if exponent_periods is None else {"exponent_periods": exponent_periods}
    return _timed(lambda: studies.basins(
        sc, resolution=(n, n), settings=studies.BasinSettings(recurrence=recurrence, **kw),
        run=studies.SweepOptions(workers=workers, scheduler=scheduler, progress=False,
                                 store=store)))


def label_agreement(a, b, match_tol: float = 0.1) -> float:
    """Share of the cells of two basins results (same grid) labelled with the same attractor:
    both infeasible or both failed, or attractors of the same kind, period and impacts per
    cycle whose cycles are within ``match_tol`` (periodic) or whose impact rates are within
    20 % + 0.05 per period (non-periodic), the rules of
    :func:`~mbxval.comparisons.studies.merge_attractors`."""
    from .. import studies
    ta, tb = {x.id: x for x in a.attractors}, {x.id: x for x in b.attractors}

    def same(i: int, j: int) -> bool:
        return i == j if i < 0 or j < 0 else studies.same_attractor(ta[i], tb[j], match_tol)

    la, lb = np.asarray(a.labels), np.asarray(b.labels)
    ok = [same(int(i), int(j)) for i, j in zip(la.ravel(), lb.ravel())]
    return float(np.mean(ok))


def _recurrence_section(quick: bool, cores: int, tmp: str) -> dict:
    """Fig. 6a with the recurrence rules; agreement with the current rules."""
    res, t = _basin(50, workers=cores, scenario="paper-q07885-green", exponent_periods=0,
                    store=os.path.join(tmp, "fig6a.jsonl"))
    out = {"fig6a_50x50": {**t, "mean_periods_per_cell": res.mean_periods_per_cell,
                           "target_mean_periods": TARGETS["fig6a_mean_periods"],
                           "attractors": len(res.attractors)}}
    n = 12 if quick else 50
    if n == 50:
        new = res
    else:
        new, _ = _basin(n, workers=cores, scenario="paper-q07885-green", exponent_periods=0)
    old, t_old = _basin(n, workers=cores, scenario="paper-q07885-green", exponent_periods=0,
                        recurrence=False)
    out["agreement"] = {"grid": f"{n}x{n}", "fraction": label_agreement(new, old),
                        "target": TARGETS["fig6a_agreement"],
                        "mean_periods_recurrence": new.mean_periods_per_cell,
                        "mean_periods_current_rules": old.mean_periods_per_cell,
                        "current_rules": t_old}
    return out


def _worker_cpu() -> float:
    """CPU seconds of the calling process (run on every Dask worker by ``client.run``)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _dask_section(quick: bool, repeats: int = 2) -> dict:
    """The same basins sweep on a LocalCluster of 1 and of 2 worker processes.

    Each is run ``repeats`` times, alternating, and the shortest wall time
    counts (on a shared machine other work only ever adds time); the workers'
    CPU seconds (``client.run`` on each worker) say what the sweep cost them:
    equal CPU on 1 and 2 workers means no work lost to the distribution.
    """
    try:
        import distributed
    except ImportError:
        return {"skipped": "Dask distributed is not installed (pip install 'mbxval[dask]')"}
    n = 20 if quick else 50
    out: dict = {"sweep": f"basins paper-q0750-green {n}x{n} (recurrence)",
                 "repeats": repeats}
    # the scheduler runs in this process: keep its INFO lines and the dashboard's port notice
    # off the bench's output
    logging.getLogger("distributed").setLevel(logging.WARNING)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        clusters = {k: distributed.LocalCluster(n_workers=k, threads_per_worker=1, processes=True,
                                                dashboard_address=None, silence_logs=logging.WARNING)
                    for k in (1, 2)}
    try:
        clients = {k: distributed.Client(c) for k, c in clusters.items()}
        for c in clients.values():
            _basin(2, scheduler=c, exponent_periods=0)  # warm-up: imports, engine load
        runs: dict = {1: [], 2: []}
        for _ in range(repeats):
            for k, c in clients.items():
                before = sum(c.run(_worker_cpu).values())
                _, t = _basin(n, scheduler=c, exponent_periods=0)
                runs[k].append((t["wall_s"], sum(c.run(_worker_cpu).values()) - before))
        for k, rs in runs.items():
            out[f"workers_{k}"] = {"wall_s": min(w for w, _ in rs),
                                   "wall_s_all": [w for w, _ in rs],
                                   "cpu_workers_s": min(c for _, c in rs)}
        for c in clients.values():
            c.close()
    finally:
        for c in clusters.values():
            c.close()
    out["speedup"] = out["workers_1"]["wall_s"] / out["workers_2"]["wall_s"]
    out["efficiency"] = out["speedup"] / 2
    out["cpu_ratio_2_to_1"] = out["workers_2"]["cpu_workers_s"] / out["workers_1"]["cpu_workers_s"]
    return out


def run(quick: bool = True) -> dict:
    """Time the studies; returns a JSON-able dict (seconds), see the module docstring."""
    cores = os.cpu_count() or 1
    out = {"cores": cores, "targets": TARGETS, "quick": bool(quick),
           "clock": "wall seconds; CPU seconds of this process and its worker processes"}
    with tempfile.TemporaryDirectory(prefix="mbxval-bench-") as tmp:
        _seeds()  # and compiles/loads the engine
        n_pts = 8 if quick else 20
        bif = {}
        for label, w in (("serial", 1), ("all_cores", cores)):
            res, t = _fig4a(n_pts, workers=w, store=os.path.join(tmp, f"b-{label}.jsonl"))
            n = len(res.points)
            bif[label] = {**t, "points": n, "s_per_point": t["wall_s"] / n,
                          "recognised": sum(p.recognised for p in res.points)}
        bif["speedup"] = bif["serial"]["wall_s"] / bif["all_cores"]["wall_s"]
        # per-point cost inside the workers: a chain's first point (long transient from the
        # seed) and a continuation point; Fig. 4a has 3 seeds x 2 directions x 400 values
        first = [p.wall_time for p in res.points if p.index == 0]
        cont = [p.wall_time for p in res.points if p.index > 0]
        bif["s_first_point"] = sum(first) / len(first)
        bif["s_continuation_point"] = sum(cont) / len(cont)
        serial_est = 6 * bif["s_first_point"] + 6 * 399 * bif["s_continuation_point"]
        bif["fig4a_400_estimate_s"] = {"serial": serial_est,
                                       "all_cores_ideal": serial_est / min(cores, 6)}
        out["bifurcation_point"] = bif
        n_cells = 20 if quick else 30
        bas = {}
        for label, w in (("serial", 1), ("all_cores", cores)):
            res, t = _basin(n_cells, workers=w, store=os.path.join(tmp, f"c-{label}.jsonl"))
            n = n_cells * n_cells
            bas[label] = {**t, "cells": n, "s_per_cell": t["wall_s"] / n,
                          "cpu_s_per_cell": t["cpu_s"] / n,
                          "mean_periods_per_cell": res.mean_periods_per_cell}
        bas["speedup"] = bas["serial"]["wall_s"] / bas["all_cores"]["wall_s"]
        bas["basin_100x100_estimate_s"] = {
            "serial": 100 * 100 * bas["serial"]["s_per_cell"],
            "all_cores": 100 * 100 * bas["all_cores"]["s_per_cell"],
            "all_cores_from_cpu": 100 * 100 * bas["all_cores"]["cpu_s_per_cell"] / cores}
        out["basin_cell"] = bas
        out["recurrence"] = _recurrence_section(quick, cores, tmp)
        out["dask"] = _dask_section(quick)
        if not quick:
            res, t = _fig4a(400, workers=cores, store=os.path.join(tmp, "fig4a.jsonl"))
            out["fig4a_400"] = {**t, "points": len(res.points), "target_s": TARGETS["fig4a_400"],
                                "transitions": len(res.transitions),
                                "recognised": sum(p.recognised for p in res.points)}
            res, t = _basin(100, workers=cores, store=os.path.join(tmp, "basin.jsonl"))
            out["basin_100x100"] = {**t, "target_s": TARGETS["basin_100x100"],
                                    "attractors": len(res.attractors),
                                    "mean_periods_per_cell": res.mean_periods_per_cell}
    return out


def summary_lines(st: dict) -> list[str]:
    """The numbers of :func:`run`'s result as lines of text (what the bench prints)."""
    lines = []
    cores = st.get("cores", 1)

    def sweep(t):
        return (f"{t['wall_s']:.1f} s wall, {t['cpu_s']:.1f} s CPU "
                f"(= {t['cpu_s'] / cores:.1f} s on {cores} quiet cores)")

    rec = st.get("recurrence")
    if rec:
        f6 = rec["fig6a_50x50"]
        lines.append(f"Fig. 6a 50x50 (recurrence): {f6['mean_periods_per_cell']:.1f} periods per "
                     f"cell (target <= {f6['target_mean_periods']:g}), {sweep(f6)}")
        ag = rec["agreement"]
        lines.append(f"Fig. 6a {ag['grid']}: {100 * ag['fraction']:.2f} % of cells labelled as "
                     f"the current rules label them (target >= {100 * ag['target']:g} %); "
                     f"current rules {ag['mean_periods_current_rules']:.1f} periods per cell, "
                     f"{sweep(ag['current_rules'])}")
    dk = st.get("dask")
    if dk and "skipped" not in dk:
        lines.append(f"Dask LocalCluster, {dk['sweep']}, best of {dk['repeats']}: 1 worker "
                     f"{dk['workers_1']['wall_s']:.1f} s, 2 workers {dk['workers_2']['wall_s']:.1f} s: "
                     f"speedup {dk['speedup']:.2f}, efficiency {dk['efficiency']:.2f} (workers' CPU "
                     f"{dk['workers_1']['cpu_workers_s']:.1f} s and "
                     f"{dk['workers_2']['cpu_workers_s']:.1f} s)")
    elif dk:
        lines.append(f"Dask: {dk['skipped']}")
    if st.get("quick") and "bifurcation_point" in st:
        bp = st["bifurcation_point"]
        est = bp["fig4a_400_estimate_s"]
        lines.append(f"Fig. 4a at 400 points estimated {est['all_cores_ideal']:.0f} s wall on {cores} cores "
                     f"({est['serial']:.0f} s serial: {bp['s_first_point']:.2f} s per chain's first "
                     f"point, {1e3 * bp['s_continuation_point']:.0f} ms per continuation point; "
                     f"target {st['targets']['fig4a_400']:g} s)")
    if st.get("quick") and "basin_cell" in st:
        est = st["basin_cell"]["basin_100x100_estimate_s"]
        lines.append(f"100x100 Fig. 5a basin estimated {est['all_cores']:.0f} s wall "
                     f"({est['all_cores_from_cpu']:.0f} s from CPU time; target "
                     f"{st['targets']['basin_100x100']:g} s)")
    for key, what in (("fig4a_400", "Fig. 4a at 400 points"), ("basin_100x100", "100x100 Fig. 5a basin")):
        if key in st:
            lines.append(f"{what}: {sweep(st[key])} (target {st[key]['target_s']:g} s)")
    return lines


if __name__ == "__main__":  # python -m mbxval.comparisons.bench.studies [--full] [--json]
    import json
    import sys
    result = run(quick="--full" not in sys.argv)
    if "--json" in sys.argv:
        print(json.dumps(result, indent=2))
    else:
        print("\n".join(summary_lines(result)))
