"""Measurements of the Drake engines against the rigid reference (the numbers their settings
and tests rest on).  ``python -m mbxval.engines.drake.measure [--quick] [--json]``.

* :func:`smooth_accuracy` -- the smooth scenario: global error against a tight reference run
  as a function of Drake's ``accuracy`` (each error-controlled scheme) and the observed slope
  d log(error) / d log(accuracy); for ``drake-discrete`` the error against ``time_step`` and
  the observed order.
* :func:`impact_convergence` -- an impacting scenario: the first impact's time error (the
  onset after free flight), the effective restitution -ḣ⁺/ḣ⁻ of that impact (normal at
  onset, Drake's gap rates from :mod:`.probe`), the state error at a time after the first
  contact has ended (half way to the rigid run's second impact) and the cost, for each
  stiffness and accuracy (or time step).
* :func:`span_errors` -- a whole run (the span a check compares): the largest state error on
  the output grid away from the impacts, the largest impact-time error over the impacts
  matched to the rigid run's (same constraint, nearest within ``window``) and the unmatched
  count.
* :func:`resting_contact` -- unequal-rods with e = 0.5 (collapse onto the wall at t ≈ 1.97,
  the tip at rest until t ≈ 4.66): the contact phase's start and end against the
  reference's, and the normal force against the reference's constraint multiplier.
* :func:`cost` -- wall time per simulated (non-dimensional) time unit, and its ratio to the
  reference engine's on the same run (its default RK4, compiled).

Wall times depend on the machine; they are measurements, never asserted.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

__all__ = ["smooth_accuracy", "discrete_order", "impact_convergence", "span_errors", "resting_contact",
           "cost", "main"]


def _truth(scenario, t_end, **kw):
    from mbxval.engines import make_engine
    return make_engine("reference", scenario, integrator="dopri5", rtol=1e-13,
                       atol=1e-14).simulate(t_end=t_end, **kw)


def _slope(xs, ys) -> float:
    return float(np.polyfit(np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float)), 1)[0])


def smooth_accuracy(integrators=("runge_kutta3", "runge_kutta5", "bogacki_shampine3", "radau3",
                                 "implicit_euler"),
                    accuracies=(1e-4, 1e-6, 1e-8, 1e-10), t_end: float = 10.0) -> list[dict]:
    """Max-norm error over the output grid of the smooth scenario, per scheme and accuracy."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario("smooth")
    ref = _truth(sc, t_end)
    rows = []
    for integ in integrators:
        errs = []
        for acc in accuracies:
            if integ == "implicit_euler" and acc < 1e-7:  # first order: too slow below
                continue
            start = time.perf_counter()
            res = make_engine("drake", sc, integrator=integ, accuracy=acc).simulate(t_end=t_end)
            wall = time.perf_counter() - start
            err = float(np.abs(res.x - ref.x).max())
            errs.append((acc, err))
            rows.append({"integrator": integ, "accuracy": acc, "error": err, "error/accuracy": err / acc,
                         "steps": res.stats["steps"], "wall_per_unit": wall / t_end})
        if len(errs) > 1:
            rows[-1]["slope"] = _slope(*zip(*errs))
    return rows


def discrete_order(time_steps=(0.02, 0.01, 0.005, 0.0025), t_end: float = 10.0) -> list[dict]:
    """drake-discrete on the smooth scenario: final-state error per time step and the order."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario("smooth")
    ref = _truth(sc, t_end)
    rows, prev = [], None
    for dt in time_steps:
        start = time.perf_counter()
        res = make_engine("drake-discrete", sc, time_step=dt).simulate(t_end=t_end)
        wall = time.perf_counter() - start
        err = float(np.abs(res.x_final - ref.x_final).max())
        row = {"time_step": dt, "error": err, "wall_per_unit": wall / t_end}
        if prev is not None:
            row["order"] = math.log(prev[1] / err) / math.log(prev[0] / dt)
        rows.append(row)
        prev = (dt, err)
    return rows


def _e_eff(probe, imp) -> float:
    k = imp.constraint - 1
    hm = probe.evaluate("gap_rates", np.r_[imp.psi, imp.dpsi_minus], imp.t)[k]
    hp = probe.evaluate("gap_rates", np.r_[imp.psi, imp.dpsi_plus], imp.t)[k]
    return float(-hp / hm)


def impact_convergence(name: str, engine: str = "drake", *, stiffnesses=(1e4, 1e5, 1e6, 1e7, 1e8),
                       settings=None) -> list[dict]:
    """First-impact time error, effective restitution and post-contact state error on scenario
    ``name`` for each stiffness x setting (accuracy for ``drake``, time_step for
    ``drake-discrete``)."""
    from mbxval.engines import make_engine
    from mbxval.engines.drake.probe import DrakeProbe
    from mbxval.reference import load_scenario
    sc = load_scenario(name)
    e = sc.physical.restitution
    key = "accuracy" if engine == "drake" else "time_step"
    if settings is None:
        settings = (1e-6, 1e-8) if engine == "drake" else (1e-3, 1e-4)
    rigid = _truth(sc, 20.0, dt_out=0.0)
    t1 = rigid.impacts[0].t
    t_c = t1 + min(0.5 * (rigid.impacts[1].t - t1), 1.0)
    x_c = _truth(sc, t_c, dt_out=0.0).x_final
    probe = DrakeProbe(sc.physical)
    rows = []
    for k in stiffnesses:
        for s in settings:
            start = time.perf_counter()
            res = make_engine(engine, sc, stiffness=k, **{key: s}).simulate(t_end=t_c, dt_out=0.0)
            wall = time.perf_counter() - start
            row = {"scenario": name, "engine": engine, "stiffness": k, key: s,
                   "status": res.status.name, "wall_per_unit": wall / t_c}
            if res.impacts:
                first = res.impacts[0]
                row.update({"constraint": first.constraint, "impact_time_error": first.t - t1,
                            "e_eff": _e_eff(probe, first), "e": e,
                            "contacts": len(res.impacts),
                            "state_error": float(np.abs(res.x_final - x_c).max()),
                            "max_penetration": res.stats.get("max_penetration")})
            rows.append(row)
    return rows


def span_errors(name: str, engine: str, t_end: float, *, window: float = 0.05,
                exclusion: float = 0.01, **options) -> dict:
    """State and impact-time errors of ``engine`` against the rigid reference over [t0, t_end]
    (state errors left out between a matched pair of impacts and ``exclusion`` around it,
    where the velocities jump at different times)."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario(name)
    ref = _truth(sc, t_end)
    start = time.perf_counter()
    res = make_engine(engine, sc, **options).simulate(t_end=t_end)
    wall = time.perf_counter() - start
    n = min(len(res.t), len(ref.t))
    keep = np.ones(n, bool)
    errs, unmatched = [], 0
    for imp in ref.impacts:
        mine = [i.t for i in res.impacts if i.constraint == imp.constraint and abs(i.t - imp.t) < window]
        if mine:
            t_m = min(mine, key=lambda t: abs(t - imp.t))
            errs.append(abs(t_m - imp.t))
            keep &= ~((ref.t[:n] >= min(t_m, imp.t) - exclusion) & (ref.t[:n] <= max(t_m, imp.t) + exclusion))
        else:
            unmatched += 1
    d = np.abs(res.x[:n] - ref.x[:n])[keep]
    return {"scenario": name, "engine": engine, "options": options, "t_end": t_end,
            "status": res.status.name, "wall_per_unit": wall / t_end,
            "state_error": float(d.max()) if d.size else math.nan,
            "impacts": len(res.impacts), "reference_impacts": len(ref.impacts),
            "unmatched": unmatched, "impact_time_error": max(errs) if errs else math.nan}


def resting_contact(stiffnesses=(1e3, 1e4, 1e5, 1e6), t_end: float = 5.0, **options) -> list[dict]:
    """The resting phase of unequal-rods at e = 0.5 on ``drake``: phase times and force error."""
    import dataclasses

    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario, model, to_nondim
    base = load_scenario("unequal-rods")
    ph = base.physical.replace(restitution=0.5)
    sc = dataclasses.replace(base, physical=ph, params=to_nondim(ph))
    dense = _truth(sc, t_end, dt_out=0.002)
    (phase,) = dense.contacts
    p, md = sc.params.vector(), model()
    ts = np.linspace(phase.t_start + 0.2, min(phase.t_end, t_end) - 0.2, 50)
    lam = []
    for t in ts:
        x = np.array([np.interp(t, dense.t, dense.x[:, j]) for j in range(6)])
        lam.append(float(np.array(md.contact_rhs[2](x, t, p)[1]).ravel()[0]))
    rows = []
    for k in stiffnesses:
        start = time.perf_counter()
        res = make_engine("drake", sc, stiffness=k, **{"accuracy": 1e-6, **options}).simulate(t_end=t_end)
        wall = time.perf_counter() - start
        mine = [c for c in res.contacts if c.constraint == 3 and c.t_end > phase.t_start]
        row = {"stiffness": k, "status": res.status.name, "wall_per_unit": wall / t_end,
               "reference_start": phase.t_start, "reference_end": phase.t_end}
        if mine:
            c = max(mine, key=lambda c: c.duration)
            f = np.interp(ts, c.force_t, c.force)
            row.update({"start_error": c.t_start - phase.t_start,
                        "end_error": (c.t_end - phase.t_end) if phase.t_end < t_end else math.nan,
                        "force_error": float(np.median(np.abs(f - lam) / np.abs(lam)))})
        rows.append(row)
    return rows


def cost(name: str, engine: str, t_end: float, **options) -> dict:
    """Wall time per simulated time unit of ``engine`` on ``name`` and its ratio to the reference's."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario(name)
    ref = make_engine("reference", sc)
    ref.simulate(t_end=min(t_end, 1.0))  # warm (compiled library loaded)
    w_ref = math.inf
    for _ in range(3):  # the fastest of three: the reference's runs are short
        start = time.perf_counter()
        ref.simulate(t_end=t_end)
        w_ref = min(w_ref, time.perf_counter() - start)
    eng = make_engine(engine, sc, **options)
    start = time.perf_counter()
    res = eng.simulate(t_end=t_end)
    w = time.perf_counter() - start
    return {"scenario": name, "engine": engine, "options": options, "t_end": t_end,
            "status": res.status.name, "wall_per_unit": w / t_end,
            "reference_wall_per_unit": w_ref / t_end, "ratio": w / w_ref}


def _table(rows: list[dict]) -> str:
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["  ".join(keys)]
    lines += ["  ".join(fmt(r.get(k, "")) for k in keys) for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mbxval.engines.drake.measure", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer settings (about a minute)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of tables")
    args = ap.parse_args(argv)
    out = {}
    say = (lambda msg: print(msg, file=sys.stderr, flush=True))
    say("smooth: error vs accuracy")
    out["smooth_accuracy"] = smooth_accuracy(
        ("runge_kutta3", "runge_kutta5") if args.quick else smooth_accuracy.__defaults__[0],
        (1e-5, 1e-7) if args.quick else (1e-4, 1e-6, 1e-8, 1e-10))
    say("smooth: drake-discrete order")
    out["discrete_order"] = discrete_order((0.01, 0.005) if args.quick else (0.02, 0.01, 0.005, 0.0025))
    ks = (1e4, 1e6) if args.quick else (1e4, 1e5, 1e6, 1e7, 1e8)
    for name in ("impacting-periodic", "unequal-rods"):
        say(f"{name}: drake")
        out[f"{name}/drake"] = impact_convergence(name, "drake", stiffnesses=ks,
                                                  settings=(1e-6,) if args.quick else None)
        say(f"{name}: drake-discrete")
        out[f"{name}/drake-discrete"] = impact_convergence(
            name, "drake-discrete", stiffnesses=ks, settings=(1e-3,) if args.quick else (1e-3, 1e-4, 1e-5))
    say("spans")
    from mbxval.reference import load_scenario
    # the ci profile's spans: 40 units of impacting-periodic, 6 s of unequal-rods
    spans = [("impacting-periodic", 40.0), ("unequal-rods", 6.0 * load_scenario("unequal-rods").scaling.alpha1)]
    out["spans"] = [span_errors(n, "drake", t, stiffness=k, accuracy=1e-6)
                    for n, t in spans for k in ((1e6, 1e8) if args.quick else (1e6, 1e7, 1e8))]
    out["spans"] += [span_errors("smooth", "drake", 30.0, accuracy=a) for a in (1e-6, 1e-8)]
    out["spans"] += [span_errors("smooth", "drake-discrete", 30.0)]
    say("resting contact")
    out["resting_contact"] = resting_contact((1e3, 1e5) if args.quick else (1e3, 1e4, 1e5, 1e6))
    say("cost")
    out["cost"] = [cost("smooth", "drake", 30.0, accuracy=1e-8),
                   cost("impacting-periodic", "drake", 20.0, accuracy=1e-8, stiffness=1e6),
                   cost("unequal-rods", "drake", 15.0, accuracy=1e-8, stiffness=1e6),
                   cost("smooth", "drake-discrete", 30.0),
                   cost("impacting-periodic", "drake-discrete", 20.0, time_step=1e-4, stiffness=1e6)]
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for section, rows in out.items():
            print(f"== {section}\n{_table(rows)}\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
