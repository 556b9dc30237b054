"""Benchmarks of the paper's studies: bifurcation points and basin cells, serial vs all cores.

:func:`run` is what ``mbxval bench`` calls.  It times

* a bifurcation point (Fig. 4a's mix: three seeds, both directions, the
  default settings of ``mbxval bifurcation``) and a basin cell (default
  settings of ``mbxval basins``, the paper's ψ2, ψ3 family at q1 = 0.75),
  once in this process (serial) and once on all cores (local processes);
* unless ``quick``: the whole of Fig. 4a at 400 points (three seeds, both
  directions) and the 100x100 basin of Fig. 5a, on all cores.

``quick`` keeps to a few points and cells (about half a minute) and
extrapolates the full-scale times from the measured per-point and per-cell
costs (small sweeps pay the worker start-up, so their speedup understates
the full runs').  Targets of issue 6
(2 cores): Fig. 4a at 400 points in under 10 minutes, the 100x100 basin in
under 30 minutes.  No assertion is made here: the numbers are printed.
"""
from __future__ import annotations

import os
import tempfile
import time

__all__ = ["run", "TARGETS"]

#: seconds allowed on 2 cores (issue 6)
TARGETS = {"fig4a_400": 600.0, "basin_100x100": 1800.0}


_SEEDS: dict = {}


def _seeds():
    """The three continuation seeds of Fig. 4 (found once, outside every timing)."""
    from mbxval.reference import load_scenario

    from .. import studies
    if "fig4" not in _SEEDS:
        sc = load_scenario("paper-q07885-green")
        _SEEDS["fig4"] = [s.state for s in studies.discover_seeds(sc, 3)]
    return _SEEDS["fig4"]


def _fig4a(points: int, *, workers, store=None):
    """Fig. 4a as ``mbxval bifurcation`` runs it: 3 seeds, both directions, default settings."""
    from mbxval.reference import load_scenario

    from .. import studies
    sc = load_scenario("paper-q07885-green")
    seeds = _seeds()
    t = time.perf_counter()
    res = studies.bifurcation(sc, param="q1", lo=0.75, hi=0.7885, points=points, seeds=seeds,
                              run=studies.SweepOptions(workers=workers, progress=False,
                                                       store=store))
    return time.perf_counter() - t, res


def _basin(n: int, *, workers, store=None):
    """Fig. 5a (q1 = 0.75, mostly the hyperchaotic attractor) as ``mbxval basins`` runs it."""
    from mbxval.reference import load_scenario

    from .. import studies
    sc = load_scenario("paper-q0750-green")
    t = time.perf_counter()
    res = studies.basins(sc, resolution=(n, n),
                         run=studies.SweepOptions(workers=workers, progress=False, store=store))
    return time.perf_counter() - t, res


def run(quick: bool = True) -> dict:
    """Time the studies; returns a JSON-able dict (seconds), see the module docstring."""
    cores = os.cpu_count() or 1
    out = {"cores": cores, "targets_s": TARGETS, "quick": bool(quick)}
    with tempfile.TemporaryDirectory(prefix="mbxval-bench-") as tmp:
        _seeds()  # and compiles/loads the engine
        n_pts = 8 if quick else 20
        bif = {}
        for label, w in (("serial", 1), ("all_cores", cores)):
            wall, res = _fig4a(n_pts, workers=w, store=os.path.join(tmp, f"b-{label}.jsonl"))
            n = len(res.points)
            bif[label] = {"points": n, "wall_s": wall, "s_per_point": wall / n}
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
        n_cells = 6 if quick else 12
        bas = {}
        for label, w in (("serial", 1), ("all_cores", cores)):
            wall, res = _basin(n_cells, workers=w, store=os.path.join(tmp, f"c-{label}.jsonl"))
            n = n_cells * n_cells
            bas[label] = {"cells": n, "wall_s": wall, "s_per_cell": wall / n,
                          "mean_periods_per_cell": res.mean_periods_per_cell}
        bas["speedup"] = bas["serial"]["wall_s"] / bas["all_cores"]["wall_s"]
        bas["basin_100x100_estimate_s"] = {
            "serial": 100 * 100 * bas["serial"]["s_per_cell"],
            "all_cores": 100 * 100 * bas["all_cores"]["s_per_cell"]}
        out["basin_cell"] = bas
        if not quick:
            wall, res = _fig4a(400, workers=cores, store=os.path.join(tmp, "fig4a.jsonl"))
            out["fig4a_400"] = {"wall_s": wall, "points": len(res.points),
                                "target_s": TARGETS["fig4a_400"],
                                "transitions": len(res.transitions)}
            wall, res = _basin(100, workers=cores, store=os.path.join(tmp, "basin.jsonl"))
            out["basin_100x100"] = {"wall_s": wall, "target_s": TARGETS["basin_100x100"],
                                    "attractors": len(res.attractors),
                                    "mean_periods_per_cell": res.mean_periods_per_cell}
    return out


if __name__ == "__main__":  # python -m mbxval.comparisons.bench.studies [--full]
    import json
    import sys
    print(json.dumps(run(quick="--full" not in sys.argv), indent=2))
