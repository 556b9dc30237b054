"""Measurements of the MuJoCo engine against the rigid reference: orders, impact times, restitution, cost.

``python -m mbxval.engines.mujoco.study [--quick]`` prints the tables quoted in the
engine's documentation and the tests:

* :func:`smooth_orders` -- the error at fixed output times on the smooth scenario for a
  few timesteps per integrator and forcing mode, and the fitted order (slope of
  log error against log timestep);
* :func:`first_contact` -- on an impacting scenario, the first impact time (onset,
  reached before any contact: only the free flight's integration error) against
  the reference, and the restitution -ḣ⁺/ḣ⁻ MuJoCo's soft contact produced;
* :func:`span_errors` -- a whole run: the time errors of the impacts matched in
  sequence (same constraint, in order, up to the first mismatch), the state error at
  the end and the CPU cost per non-dimensional time unit, with the reference's.

The rigid yardstick is the reference engine at DOPRI5, rtol 1e-13 (accurate to ~1e-13).
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from .engine import MuJoCoEngine

__all__ = ["fit_order", "rigid_engine", "smooth_orders", "first_contact", "span_errors", "main"]


def fit_order(xs, ys) -> float:
    """Least-squares slope of log(ys) against log(xs)."""
    return float(np.polyfit(np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float)), 1)[0])


def rigid_engine(scenario):
    """The reference engine at DOPRI5, rtol 1e-13, atol 1e-14 (the rigid yardstick)."""
    from mbxval.engines import make_engine
    return make_engine("reference", scenario, integrator="dopri5", rtol=1e-13, atol=1e-14)


def smooth_orders(scenario, cases, *, t_end: float = 5.0, dt_out: float = 0.5, reference=None) -> list[dict]:
    """For each (integrator, forcing, steps_per_period list) in ``cases``: the max-norm state
    error on the output grid against the reference, per timestep, and the fitted order."""
    ref = reference or rigid_engine(scenario).simulate(t_end=t_end, dt_out=dt_out)
    out = []
    for integrator, forcing, steps in cases:
        hs, errs = [], []
        for n in steps:
            eng = MuJoCoEngine(scenario, integrator=integrator, forcing=forcing, steps_per_period=n)
            res = eng.simulate(t_end=t_end, dt_out=dt_out)
            hs.append(eng.timestep)
            errs.append(float(np.abs(res.x - ref.x).max()))
        out.append({"integrator": integrator, "forcing": forcing, "steps_per_period": list(steps),
                    "timestep": hs, "error": errs, "order": fit_order(hs, errs) if len(hs) > 1 else math.nan})
    return out


def first_contact(scenario, *, t_rigid: float, constraint: int, x0=None, t0=None, **options) -> dict:
    """The first contact of a MuJoCo run (``options``) from (x0, t0) (default: the scenario's start).

    Runs until the contact has ended (t_rigid + 4 T + a margin); returns the onset time error
    against ``t_rigid`` (a contact on ``constraint`` is expected), the measured restitution, the
    contact duration relative to the nominal T, the timestep, and the settings.
    """
    eng = MuJoCoEngine(scenario, **options)
    T = eng.contact_time
    res = eng.simulate(x0=x0, t0=t0, t_end=t_rigid + 4.0 * T + 10.0 * eng.timestep, dt_out=0.0)
    if not res.impacts:
        raise RuntimeError(f"mujoco: no contact ended by t = {res.t_final:.6g} (rigid impact at {t_rigid:.6g})")
    imp = res.impacts[0]
    if imp.constraint != constraint:
        raise RuntimeError(f"mujoco: first contact on constraint {imp.constraint}, the rigid one on {constraint}")
    return {"contact_time": T, "timestep": eng.timestep, "integrator": eng.options["integrator"],
            "steps_per_contact": T / eng.timestep, "impact_time_error": imp.t - t_rigid,
            "restitution": res.stats["restitution"][0], "duration_ratio": res.stats["contact_durations"][0] / T}


def _sequential_errors(ref_impacts, impacts, window: float):
    """Time errors of impacts matched in order (same constraint, within ``window``) until a mismatch."""
    errs = []
    for a, b in zip(ref_impacts, impacts):
        if a.constraint != b.constraint or abs(a.t - b.t) > window:
            break
        errs.append(b.t - a.t)
    return np.array(errs)


def span_errors(scenario, settings, *, t_end: float | None = None, window: float = 0.2) -> list[dict]:
    """Whole runs of each ``settings`` (option dicts) against the rigid reference: impact time errors
    (matched in sequence), state error at t_end, CPU seconds per time unit (and the reference
    engine's at its defaults)."""
    from mbxval.engines import make_engine
    t_end = scenario.run.t_end if t_end is None else t_end
    ref = rigid_engine(scenario).simulate(t_end=t_end, dt_out=0.0)
    default = make_engine("reference", scenario)  # its cost at its own defaults (RK4, the scenario's step)
    default.simulate(t_end=scenario.t0 + 1.0, dt_out=0.0)
    c0 = time.process_time()
    default.simulate(t_end=t_end, dt_out=0.0)
    ref_cost = (time.process_time() - c0) / (t_end - scenario.t0)
    out = []
    for opts in settings:
        eng = MuJoCoEngine(scenario, **opts)
        c0 = time.process_time()
        res = eng.simulate(t_end=t_end, dt_out=0.0)
        cost = (time.process_time() - c0) / (t_end - scenario.t0)
        errs = _sequential_errors(ref.impacts, res.impacts, window)
        e = np.asarray(res.stats["restitution"], float)
        out.append({**opts, "contact_time": eng.contact_time, "timestep": eng.timestep, "status": res.status.name,
                    "impacts": len(res.impacts), "impacts_rigid": len(ref.impacts), "matched_in_sequence": len(errs),
                    "first_impact_time_error": float(errs[0]) if len(errs) else math.nan,
                    "max_impact_time_error": float(np.abs(errs).max()) if len(errs) else math.nan,
                    "max_impact_time_error_first5": float(np.abs(errs[:5]).max()) if len(errs) else math.nan,
                    "restitution_median": float(np.median(e)) if len(e) else math.nan,
                    "state_error_end": float(np.abs(res.x_final - ref.x_final).max()),
                    "cpu_per_time_unit": cost, "reference_cpu_per_time_unit": ref_cost,
                    "contact_phases": len(res.contacts), "contact_phases_rigid": len(ref.contacts)})
    return out


def main(argv=None) -> int:
    from mbxval.reference import load_scenario
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer settings, shorter spans")
    args = p.parse_args(argv)
    smooth = load_scenario("smooth")
    cases = [("rk4", "native", [100, 200, 400, 800]), ("rk4", "hold", [1000, 2000, 4000]),
             ("euler", "native", [1000, 2000, 4000]), ("implicit", "native", [1000, 2000, 4000]),
             ("implicitfast", "native", [1000, 2000, 4000])]
    print("smooth scenario, t <= 5: max state error per timestep and fitted order")
    for row in smooth_orders(smooth, cases):
        errs = ", ".join(f"{e:.3g}" for e in row["error"])
        print(f"  {row['integrator']:12s} forcing={row['forcing']:6s} N={row['steps_per_period']}: "
              f"{errs}  order {row['order']:.3f}")
    contact_times = (1e-2, 3e-3, 1e-3) if args.quick else (2e-2, 1e-2, 5e-3, 2e-3, 1e-3)
    for name in ("impacting-periodic", "unequal-rods"):
        sc = load_scenario(name)
        first = rigid_engine(sc).simulate(t_end=sc.t0 + 10.0, dt_out=0.0).impacts[0]
        print(f"{name} (e = {sc.physical.restitution}): first rigid impact t = {first.t:.12g} on "
              f"constraint {first.constraint}")
        for integrator in ("rk4", "euler"):
            for spc in (10, 20, 40):
                for T in contact_times:
                    r = first_contact(sc, t_rigid=first.t, constraint=first.constraint, contact_time=T,
                                      steps_per_contact=spc, integrator=integrator)
                    print(f"  {integrator:5s} T={T:<6g} h={r['timestep']:<9.3g} first-impact dt={r['impact_time_error']:+.2e}"
                          f"  e_eff={r['restitution']:.5f}  duration/T={r['duration_ratio']:.4f}")
        t_end = min(sc.run.t_end, 30.0) if args.quick else sc.run.t_end
        settings = [{"contact_time": T} for T in contact_times]
        print(f"  whole run to t = {t_end:g} (RK4, 20 steps per contact):")
        for r in span_errors(sc, settings, t_end=t_end):
            print(f"    T={r['contact_time']:<6g} matched {r['matched_in_sequence']}/{r['impacts_rigid']} "
                  f"max |dt| {r['max_impact_time_error']:.3g} (first 5: {r['max_impact_time_error_first5']:.3g})  "
                  f"median e_eff {r['restitution_median']:.4f}  "
                  f"|dx(t_end)| {r['state_error_end']:.3g}  phases {r['contact_phases']}/{r['contact_phases_rigid']}  "
                  f"cost {r['cpu_per_time_unit'] * 1e3:.3g} ms/unit (reference "
                  f"{r['reference_cpu_per_time_unit'] * 1e3:.3g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
