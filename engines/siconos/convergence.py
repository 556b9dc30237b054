"""The Siconos engines' error laws: event-driven over LSODAR's rtol, Moreau–Jean over its step.

Runs a scenario on the reference engine's DOPRI5 at rtol 1e-13 (the yardstick; the rigid engine
of mbxval that is converged to ~3e-11) and on both Siconos engines over their settings, and
prints the impact-time and state errors, their constants (error / setting), the fitted order
(least-squares slope of log error against log setting, with its 95 % interval) and the cost
(the worker's CPU seconds per simulated time unit; Moreau–Jean also per step)::

    python -m mbxval.engines.siconos.convergence paper-q07885-blue --t-end 20
    python -m mbxval.engines.siconos.convergence unequal-rods-collapse --t-end 1.7 --impacts 3

(``--t-end`` in the scenario's units: seconds for the physical collapse, whose impacts
accumulate at 1.74 s, where the event-driven scheme stops.)  Nothing here enters the engines'
dynamics: the reference is the yardstick only.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from mbxval.reference.scenario import load_scenario

__all__ = ["error_laws", "fit", "main"]

RTOLS = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
STEPS = (1000, 2000, 4000, 8000, 16000)


def fit(xs, ys) -> tuple[float, float]:
    """Slope of log ys against log xs and the half-width of its 95 % interval."""
    from scipy import stats
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    res = stats.linregress(lx, ly)
    return float(res.slope), float(stats.t.ppf(0.975, len(lx) - 2) * res.stderr)


def error_laws(scenario, *, impacts: int = 10, rtols=RTOLS, steps=STEPS) -> dict:
    """{"event-driven": rows over rtol, "moreau-jean": rows over N, "orders": {...}}; each row:
    setting, status, impact-time error (first ``impacts``), state error (max over the grid),
    error / setting and the worker's CPU seconds per time unit."""
    from mbxval.engines import make_engine

    ref = make_engine("reference", scenario, integrator="dopri5", rtol=1e-13, atol=1e-14).simulate()

    def row(res, setting):
        n = min(impacts, len(ref.impacts), len(res.impacts))
        dt = float(np.abs(res.impact_times[:n] - ref.impact_times[:n]).max()) if n else math.nan
        dx = float(np.abs(res.x - ref.x).max()) if res.x.shape == ref.x.shape else math.nan
        span = res.t_final - scenario.t0
        out = {"setting": setting, "status": res.status.name, "impacts": n, "impact_time_error": dt,
               "state_error": dx, "constant": dt / setting,
               "cpu_per_time_unit": res.stats.get("worker_cpu_time", math.nan) / span if span > 0 else math.nan}
        if "steps" in res.stats:
            out["cpu_per_step"] = res.stats["worker_cpu_time"] / max(res.stats["steps"], 1)
        return out

    ed = [row(make_engine("siconos-event-driven", scenario, rtol=r, atol=r / 10).simulate(), r) for r in rtols]
    mj = [row(make_engine("siconos-moreau-jean", scenario, steps_per_period=N).simulate(), scenario.period / N)
          for N in steps]
    orders = {"event-driven rtol": fit([r["setting"] for r in ed], [r["impact_time_error"] for r in ed]),
              "moreau-jean h": fit([r["setting"] for r in mj], [r["impact_time_error"] for r in mj])}
    return {"event-driven": ed, "moreau-jean": mj, "orders": orders, "reference_impacts": len(ref.impacts)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mbxval.engines.siconos.convergence",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--t-end", type=float, default=None, help="end time in the scenario's units")
    ap.add_argument("--impacts", type=int, default=10, help="impacts compared (default 10)")
    args = ap.parse_args(argv)
    sets = [f"run.t_end={args.t_end}"] if args.t_end is not None else []
    sc = load_scenario(args.scenario, sets)
    out = error_laws(sc, impacts=args.impacts)
    print(f"{sc.name}: t in [{sc.t0:g}, {sc.run.t_end:.6g}], {out['reference_impacts']} reference impacts")
    for name, axis in (("event-driven", "rtol"), ("moreau-jean", "h")):
        for r in out[name]:
            extra = f", {1e6 * r['cpu_per_step']:.1f} us/step" if "cpu_per_step" in r else ""
            print(f"  {name:<12} {axis} = {r['setting']:.3g}: {r['status']}, impact-time error "
                  f"{r['impact_time_error']:.3g} (first {r['impacts']}), state error {r['state_error']:.3g}, "
                  f"error/{axis} {r['constant']:.3g}, {r['cpu_per_time_unit']:.3g} CPU s per time unit{extra}")
    for label, (order, ci) in out["orders"].items():
        print(f"  order in {label}: {order:.3f} ± {ci:.3f} (95 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
