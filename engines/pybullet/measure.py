"""Measurements of the PyBullet engines against the converged rigid reference (the numbers their
docstrings, tests and findings rest on).  ``python -m mbxval.engines.pybullet.measure [--quick] [--json]``.

* :func:`smooth_order` -- the smooth scenario (no wall): the final-state error against the
  time step, its fitted order (least squares of log error on log Δt, 95% interval) and the
  constant C = error / Δt;
* :func:`impact_errors` -- an impacting scenario: per time step, the first impact's time error
  (after free flight only), the largest impact-time error over the first ``n`` impacts of the
  reference (each matched to the engine's nearest impact of the same constraint within
  ``window``; unmatched ones counted), the state error at ``t_state``, the effective
  restitutions -ḣ⁺/ḣ⁻ PyBullet produced, the contact phases (start and end against the
  reference's, the wall's impulse ∫ f dt over the common part) and the CPU cost per simulated
  time unit;
* the orders of those errors in Δt (same fit).

Errors are non-dimensional (states, times t = α1 τ); the reference is the reference engine's
DOPRI5 at rtol 1e-13 (errors ~1e-11 on these runs).  CPU times depend on the machine: they
are measurements, never asserted.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

__all__ = ["fit_order", "smooth_order", "impact_errors", "main", "ENGINES", "CONFIGS"]

ENGINES = ("pybullet", "pybullet-corrected")
#: what :func:`main` measures: the two engines and the defaults without predictive contacts
CONFIGS = (("pybullet", {}), ("pybullet", {"predictive_contacts": False}), ("pybullet-corrected", {}))


def fit_order(xs, ys) -> dict:
    """Slope of log ys on log xs with its standard error and 95% interval (t, n - 2 dof)."""
    from scipy import stats
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.abs(np.asarray(ys, float)))
    if lx.size < 3:
        slope = float((ly[-1] - ly[0]) / (lx[-1] - lx[0])) if lx.size == 2 else math.nan
        return {"order": slope, "stderr": math.nan, "ci95": math.nan}
    fit = stats.linregress(lx, ly)
    return {"order": float(fit.slope), "stderr": float(fit.stderr),
            "ci95": float(stats.t.ppf(0.975, lx.size - 2) * fit.stderr)}


def _truth(scenario, t_end, **kw):
    from mbxval.engines import make_engine
    return make_engine("reference", scenario, integrator="dopri5", rtol=1e-13, atol=1e-14).simulate(t_end=t_end, **kw)


def smooth_order(engine: str = "pybullet-corrected", dts=(4e-3, 2e-3, 1e-3, 5e-4), t_end: float = 5.0,
                 options: dict | None = None) -> dict:
    """Final-state error of the smooth scenario per Δt, its order and C = error / Δt."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario("smooth")
    ref = _truth(sc, t_end, dt_out=0.0)
    errs = [float(np.abs(make_engine(engine, sc, time_step=dt, **(options or {})).simulate(t_end=t_end, dt_out=0.0).x_final
                         - ref.x_final).max()) for dt in dts]
    return {"engine": engine, "options": dict(options or {}), "scenario": "smooth", "t_end": t_end, "time_steps": list(dts), "errors": errs,
            "constants": [e / dt for e, dt in zip(errs, dts)], **fit_order(dts, errs)}


def _match(ref_impacts, impacts, window):
    """For each reference impact the time error of the engine's nearest one of the same
    constraint within ``window`` (nan: none)."""
    out = []
    for r in ref_impacts:
        cands = [imp.t - r.t for imp in impacts if imp.constraint == r.constraint and abs(imp.t - r.t) <= window]
        out.append(min(cands, key=abs) if cands else math.nan)
    return out


def _impulse(phase, t0, t1):
    ft, f = np.asarray(phase.force_t, float), np.asarray(phase.force, float)
    if ft.size < 2:
        return math.nan
    sel = (ft >= t0) & (ft <= t1)
    return float(np.trapezoid(f[sel], ft[sel])) if np.count_nonzero(sel) > 1 else math.nan


def impact_errors(engine: str, scenario: str = "paper-q07885-blue", dts=(4e-3, 2e-3, 1e-3, 5e-4), *,
                  t_end: float = 25.0, t_state: float | None = None, n: int = 10, window: float = 0.05,
                  options: dict | None = None) -> dict:
    """Impact-time, state, restitution and contact-phase errors of ``engine`` per Δt (module docstring)."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario(scenario)
    t0 = sc.t0
    t_end = t0 + t_end
    t_state = t_end if t_state is None else t0 + t_state
    reference = make_engine("reference", sc, integrator="dopri5", rtol=1e-13, atol=1e-14)
    ref = reference.run(sc.x0, t0, np.array([t_state, t_end]), t_end)
    ref_state = ref.x[0]
    # the reference's contact forces are sampled on its output grid: a dense one for the impulses
    ref_phases = reference.run(sc.x0, t0, np.arange(t0, t_end, 0.005), t_end).contacts if ref.contacts else ()
    ref_impacts = list(ref.impacts[:n])
    rows = []
    for dt in dts:
        eng = make_engine(engine, sc, time_step=dt, **(options or {}))
        cpu = time.process_time()
        res = eng.run(sc.x0, t0, np.array([t_state, t_end]), t_end)
        cpu = time.process_time() - cpu
        errs = _match(ref_impacts, res.impacts, window)
        finite = [abs(e) for e in errs if math.isfinite(e)]
        e_eff = [v for v in res.stats.get("restitution", [])[:n] if math.isfinite(v)]
        phases = []
        for rp in ref_phases:
            mine = [c for c in res.contacts if c.constraint == rp.constraint and c.t_end > rp.t_start
                    and c.t_start < rp.t_end]
            if mine:
                c = max(mine, key=lambda c: min(c.t_end, rp.t_end) - max(c.t_start, rp.t_start))
                lo, hi = max(c.t_start, rp.t_start), min(c.t_end, rp.t_end)
                ia, ib = _impulse(rp, lo, hi), _impulse(c, lo, hi)
                phases.append({"constraint": rp.constraint, "start_error": c.t_start - rp.t_start,
                               "end_error": c.t_end - rp.t_end,
                               "impulse_error": abs(ib - ia) / abs(ia) if ia else math.nan})
            else:
                phases.append({"constraint": rp.constraint, "missing": True})
        rows.append({"time_step": dt, "status": res.status.name,
                     "first_impact_error": errs[0] if errs else math.nan,
                     "max_impact_error": max(finite) if finite else math.nan,
                     "unmatched": sum(not math.isfinite(e) for e in errs), "impacts": len(res.impacts),
                     "state_error": float(np.abs(res.x[0] - ref_state).max()) if res.status.ok else math.nan,
                     "restitution": e_eff, "contact_phases": len(res.contacts), "phases": phases,
                     "cpu_per_time_unit": cpu / (t_end - t0)})
    out = {"engine": engine, "options": dict(options or {}), "scenario": scenario, "t_end": t_end - t0, "t_state": t_state - t0, "n_impacts": n,
           "reference_impacts": [r.t for r in ref_impacts],
           "reference_phases": [(c.constraint, c.t_start, c.t_end) for c in ref_phases], "rows": rows}
    for key in ("first_impact_error", "max_impact_error", "state_error"):
        pts = [(r["time_step"], r[key]) for r in rows if math.isfinite(r[key]) and r[key] != 0.0]
        if len(pts) >= 2:
            out[f"order_{key}"] = fit_order([p[0] for p in pts], [p[1] for p in pts])
            out[f"constant_{key}"] = [abs(p[1]) / p[0] for p in pts]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mbxval.engines.pybullet.measure", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="three time steps instead of five")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    dts = (4e-3, 1e-3, 2.5e-4) if args.quick else (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)
    out = {"smooth": [smooth_order(e, dts, options=o) for e, o in CONFIGS[::2]],
           "blue": [impact_errors(e, "paper-q07885-blue", dts, t_end=25.0, options=o) for e, o in CONFIGS],
           "collapse": [impact_errors(e, "unequal-rods-collapse", dts, t_end=12.0, options=o) for e, o in CONFIGS]}
    if args.json:
        json.dump(out, sys.stdout, indent=1, default=float)
        print()
        return 0
    for s in out["smooth"]:
        print(f"{s['engine']} {s['options'] or ''} smooth: errors {', '.join(f'{e:.3g}' for e in s['errors'])} at Δt "
              f"{', '.join(f'{d:g}' for d in s['time_steps'])}: order {s['order']:.4f} ± {s['ci95']:.2g}, "
              f"C = {', '.join(f'{c:.3f}' for c in s['constants'])}")
    for key in ("blue", "collapse"):
        for m in out[key]:
            print(f"{m['engine']} {m['options'] or ''} {m['scenario']} (first {m['n_impacts']} impacts, state at {m['t_state']:g}):")
            for r in m["rows"]:
                e = r["restitution"]
                print(f"  Δt {r['time_step']:g}: first impact {r['first_impact_error']:+.3g}, max {r['max_impact_error']:.3g}"
                      f" ({r['unmatched']} unmatched, {r['impacts']} impacts), state {r['state_error']:.3g}, e_eff "
                      f"{(f'{min(e):.4f}..{max(e):.4f}' if e else '-')}, phases {r['contact_phases']} "
                      f"{r['phases']}, {r['cpu_per_time_unit']:.3g} CPU s per time unit")
            for k in ("first_impact_error", "max_impact_error", "state_error"):
                if f"order_{k}" in m:
                    o = m[f"order_{k}"]
                    print(f"  order of {k}: {o['order']:.3f} ± {o['ci95']:.2g}; C = "
                          f"{', '.join(f'{c:.3g}' for c in m[f'constant_{k}'])}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
