"""Orders, Pareto fronts, recommendations and checks of the work-precision study, from its rows
(one dict per configuration, :func:`.study.assemble`).

* :func:`fit_orders`: the slope of log error against log axis value per line (the observed
  convergence order, with its standard error and 95% interval, by the project's one fit,
  :func:`mbxval.comparisons.analysis.calibration.fit_order`) on the points above ten
  times the yardstick's floor (and, for a fixed step h, ten times the round-off n ε of its
  n = t_s/h steps) and below 0.2, compared with the line's theoretical order where it has
  one (:func:`_verdict`: the verdict and, where the interval excludes the theory, what the
  local orders say);
* :func:`dynamics_orders`: the same slope for the ``dynamics`` metric (a transition's value
  against the line's setting) over the points above FLOOR_FACTOR × their locations' floor,
  against the line's theoretical order: a transition value is a smooth function of the period
  map, which the setting perturbs by its global error O(s^p), so it moves by O(s^p) too;
* :func:`pareto_front`, :func:`spectrum_front`, :func:`dynamics_front`: per scenario, the
  configurations no cheaper one beats on an error;
* :func:`recommend`: for each ε and engine, the cheapest configuration whose impact-time
  error reaches ε on a run that completed, or "cannot" with the engine's floor (its best);
* :func:`study_checks`: the yardstick's convergence and the orders' verdicts.
"""
from __future__ import annotations

import math

import numpy as np

from ...analysis.calibration import fit_order
from .matrix import PLANS, study_lines

__all__ = ["EPSILONS", "PENALTY_SLOPE_TOL", "fit_order", "fit_orders", "dynamics_orders",
           "pareto_front", "spectrum_front", "dynamics_front", "recommend", "study_checks"]

#: the impact-time accuracies of the recommendation table
EPSILONS = (1e-2, 1e-4, 1e-6, 1e-8)
#: points of an order fit: errors above FLOOR_FACTOR × the yardstick's floor and below ORDER_CAP
FLOOR_FACTOR, ORDER_CAP = 10.0, 0.2
#: axes that are a fixed step: their points also need an error above FLOOR_FACTOR × the
#: round-off a run of n = t_s / h steps may accumulate, n ε_mach (states of order 1)
STEP_AXES = ("h", "timestep", "time_step")
EPS_MACH = float(np.finfo(float).eps)
#: the issue's acceptance of the compliant walls' slope: k^(-1/2) within this (absolute)
PENALTY_SLOPE_TOL = 0.05


def _lower_bound(row: dict, floor_bound: float) -> float:
    """The smallest error an order fit uses: FLOOR_FACTOR × the yardstick's floor and, for a
    fixed step h, FLOOR_FACTOR × the round-off n ε_mach of its n = t_s / h steps."""
    if row["axis"] in STEP_AXES and row.get("t_state"):
        return max(floor_bound, FLOOR_FACTOR * EPS_MACH * row["t_state"] / row["axis_value"])
    return floor_bound


def _line_table(lines) -> dict:
    """(engine, label) -> its :class:`~.matrix.Line` (default: every engine's lines)."""
    return {(ln.engine, ln.label): ln for ln in (study_lines() if lines is None else lines)}


def _groups(rows: list, kind: str) -> dict:
    """The rows of one ``kind`` per (scenario, engine, line): the points of one order fit."""
    groups: dict = {}
    for r in rows:
        if r["kind"] == kind:
            groups.setdefault((r["scenario"], r["engine"], r["line"]), []).append(r)
    return groups


def fit_orders(rows: list, floors: dict, *, lines=None, primary=None) -> list[dict]:
    """One fitted order per line and scenario (on the scenario's primary error; see the module
    docstring), with the theoretical order where the line has one on that scenario, and the
    local orders between neighbouring points (by increasing axis value: how the slope drifts).

    primary: scenario -> its primary metric (default: the plans of :data:`PLANS`)."""
    primary = primary or (lambda sc: PLANS[sc].primary)
    expected = _line_table(lines)
    groups = _groups(rows, "run")
    out = []
    for (sc, engine, label), rs in groups.items():
        if len(rs) < 2:
            continue
        metric = primary(sc)
        floor = floors.get(sc, {}).get(metric, math.nan)
        lo = FLOOR_FACTOR * floor if math.isfinite(floor) else 0.0
        pts = sorted((r["axis_value"], r["errors"][metric]) for r in rs
                     if r["status"] == "SUCCESS" and math.isfinite(r["errors"][metric])
                     and _lower_bound(r, lo) < r["errors"][metric] < ORDER_CAP)
        fit = fit_order([p[0] for p in pts], [p[1] for p in pts]) if pts else fit_order([], [])
        line = expected.get((engine, label))
        theory = line.expected if (line is not None and line.order_scenario == sc) else None
        local = [math.log(b[1] / a[1]) / math.log(b[0] / a[0]) for a, b in zip(pts[:-1], pts[1:])]
        entry = {"engine": engine, "line": label, "scenario": sc, "axis": rs[0]["axis"],
                 "metric": metric, **fit, "expected": theory,
                 "axis_values": [p[0] for p in pts], "errors": [p[1] for p in pts],
                 "local_orders": local}
        if theory is not None:
            entry.update(_verdict(entry, theory))
        out.append(entry)
    return out


def dynamics_orders(rows: list, *, lines=None) -> list[dict]:
    """One fitted order per line and scenario of the ``dynamics`` metric (see the module
    docstring): points of located transitions whose error exceeds FLOOR_FACTOR × their floor
    (the two locations' bisection precisions) and stays below ORDER_CAP, with the line's
    theory (:attr:`~.matrix.Line.expected`) and its verdict."""
    expected = _line_table(lines)
    groups = _groups(rows, "dynamics")
    out = []
    for (sc, engine, label), rs in groups.items():
        pts = sorted((r["axis_value"], r["errors"]["dynamics"]) for r in rs
                     if r["status"] == "SUCCESS" and math.isfinite(r["errors"]["dynamics"])
                     and FLOOR_FACTOR * r["details"].get("floor", math.inf) < r["errors"]["dynamics"]
                     < ORDER_CAP)
        fit = fit_order([p[0] for p in pts], [p[1] for p in pts])
        line = expected.get((engine, label))
        theory = line.expected if line is not None else None
        local = [math.log(b[1] / a[1]) / math.log(b[0] / a[0]) for a, b in zip(pts[:-1], pts[1:])]
        entry = {"engine": engine, "line": label, "scenario": sc, "axis": rs[0]["axis"],
                 "metric": "dynamics", "transition": rs[0]["details"].get("transition"), **fit,
                 "expected": theory, "axis_values": [p[0] for p in pts],
                 "errors": [p[1] for p in pts], "local_orders": local,
                 "located": sum(r["status"] == "SUCCESS" for r in rs), "configurations": len(rs)}
        if theory is not None and len(pts) >= 2:
            entry.update(_verdict(entry, theory))
        out.append(entry)
    return out


def _verdict(o: dict, theory: float) -> dict:
    """Whether a fitted order matches its theory, and, where the fit's 95% interval excludes it,
    what the local orders say (see :func:`fit_orders`).

    ``within_ci95``: |order - theory| <= the 95% interval; ``criterion`` and ``matches``: that,
    except for the compliant walls' k^(-1/2) (axis k), whose acceptance is the issue's
    |order + 1/2| <= :data:`PENALTY_SLOPE_TOL`; ``explanation``: for a fit whose interval
    excludes the theory, whether the local orders drift monotonically toward it as the
    setting is refined (h, rtol, timestep downwards, k upwards): a higher-order term of the
    error the straight-line fit cannot see (its interval is statistical only), the finest
    pair's local order given; otherwise "not explained by the local orders".
    """
    d = o["order"] - theory
    ci = o["order_ci95"]
    within = bool(abs(d) <= ci) if math.isfinite(ci) else None
    out = {"difference": d, "within_ci95": within}
    if o["axis"] == "k" and theory == -0.5:
        out.update(criterion=f"within {PENALTY_SLOPE_TOL} of -0.5",
                   matches=bool(abs(d) <= PENALTY_SLOPE_TOL))
    else:
        out.update(criterion="theory within the 95% interval", matches=within)
    out["explanation"] = None
    local = list(o["local_orders"])
    if within is False and len(local) >= 2:
        fine_first = local if o["axis"] == "k" else local[::-1]  # coarse ... fine
        gaps = [abs(v - theory) for v in fine_first]
        toward = all(b <= a + 1e-12 for a, b in zip(gaps[:-1], gaps[1:]))
        if toward and gaps[-1] < abs(d):
            out["explanation"] = (
                f"pre-asymptotic: the local orders {', '.join(f'{v:.3f}' for v in fine_first)} (coarse to "
                f"fine) approach {theory:g} as the setting is refined, {fine_first[-1]:.3f} for the finest "
                "pair; a higher-order term of the error bends the line, which the fit's interval "
                "(statistical only) does not cover")
        else:
            out["explanation"] = ("not explained by the local orders (" + ", ".join(f"{v:.3f}" for v in fine_first)
                                  + ", coarse to fine)")
    return out


def pareto_front(rows: list, scenario: str, metric: str) -> list[int]:
    """Indices (into ``rows``) of the configurations of ``scenario`` on the cost-``metric``
    Pareto front: completed runs with a finite error that no cheaper one beats, by cost."""
    return _front((r["cpu_per_time_unit"], r["errors"][metric], i) for i, r in enumerate(rows)
                  if r["scenario"] == scenario and r["kind"] == "run" and r["status"] == "SUCCESS"
                  and math.isfinite(r["errors"][metric]) and math.isfinite(r["cpu_per_time_unit"]))


def _front(points) -> list[int]:
    """The indices of (cost, error, index) points that no cheaper point beats, by cost."""
    front, best = [], math.inf
    for _, err, i in sorted(points):
        if err < best:
            front.append(i)
            best = err
    return front


def recommend(rows: list, epsilons=EPSILONS, *, metric: str = "impact_time") -> list[dict]:
    """For each scenario measuring ``metric``, each engine and each ε: the cheapest completed
    configuration (status SUCCESS) with error <= ε, or ``reached: False`` ("cannot") with the
    engine's floor there: its smallest finite error over every configuration, completed or not
    (inf if none reproduced what is measured; ``reason`` says why it cannot)."""
    out = []
    by = {}
    for r in rows:
        if r["kind"] == "run" and not math.isnan(r["errors"].get(metric, math.nan)):
            by.setdefault((r["scenario"], r["engine"]), []).append(r)
    for (sc, engine), rs in by.items():
        finite = [r for r in rs if math.isfinite(r["errors"][metric])]
        done = [r for r in finite if r["status"] == "SUCCESS" and math.isfinite(r["cpu_per_time_unit"])]
        best = min(finite, key=lambda r: r["errors"][metric]) if finite else None
        floor = best["errors"][metric] if best else math.inf
        if not finite:
            reason = "impacts not reproduced"  # by any configuration: missed or spurious ones
        elif not done:
            reason = "runs stop: " + ", ".join(sorted({r["status"] for r in rs}))
        else:
            reason = "floor"
        for eps in epsilons:
            ok = [r for r in done if r["errors"][metric] <= eps]
            entry = {"scenario": sc, "epsilon": float(eps), "engine": engine, "metric": metric,
                     "floor": floor}
            if ok:
                r = min(ok, key=lambda r: r["cpu_per_time_unit"])
                entry.update(reached=True, line=r["line"], settings=r["settings"],
                             cpu_per_time_unit=r["cpu_per_time_unit"], error=r["errors"][metric],
                             param=r.get("param"), value=r.get("value"))
            else:
                entry.update(reached=False, line=None, settings=None, cpu_per_time_unit=None,
                             error=None, reason=reason, best_line=best["line"] if best else None,
                             best_settings=best["settings"] if best else None)
            out.append(entry)
    return out


def study_checks(floors: dict, orders: list, epsilons=EPSILONS) -> dict:
    """What the study's numbers rest on, checked (the summary's ``checks``):

    * ``yardstick_converged``: per scenario, the yardstick's floor (DOPRI5 rtol 1e-12 against
      1e-13) on the impact times and the state is at most a tenth of the smallest ε (else no
      error below it can be measured; an exit code 1 of ``mbxval workprecision``);
    * ``orders``: the lines with a theory, their order, criterion, verdict and explanation
      (:func:`_verdict`); ``mismatches``: those whose criterion fails, findings (explained in
      the README), not failures.
    """
    limit = min(epsilons) / 10.0
    conv = {}
    for sc, fl in floors.items():
        vals = [fl.get(m, math.nan) for m in ("impact_time", "state")]
        conv[sc] = bool(all(v <= limit for v in vals if not math.isnan(v)))
    keys = ("engine", "line", "scenario", "axis", "order", "order_stderr", "order_ci95", "points",
            "expected", "within_ci95", "criterion", "matches", "explanation")
    out = [{k: o.get(k) for k in keys} for o in orders if o.get("expected") is not None]
    return {"yardstick_converged": conv, "yardstick_limit": limit, "orders": out,
            "mismatches": [f"{e['engine']} {e['line']} ({e['scenario']})" for e in out
                           if e["matches"] is False]}


def spectrum_front(rows: list, scenario: str) -> list[int]:
    """:func:`pareto_front` of the spectrum runs of ``scenario`` (error in combined standard errors)."""
    return _front((r["cpu_per_time_unit"], r["errors"]["spectrum"], i) for i, r in enumerate(rows)
                  if r["scenario"] == scenario and r["kind"] == "spectrum"
                  and math.isfinite(r["errors"]["spectrum"]))


def dynamics_front(rows: list, scenario: str) -> list[int]:
    """:func:`pareto_front` of the located transitions of ``scenario`` (cost: CPU seconds of a
    location)."""
    return _front((r["cpu_seconds"], r["errors"]["dynamics"], i) for i, r in enumerate(rows)
                  if r["scenario"] == scenario and r["kind"] == "dynamics" and r["status"] == "SUCCESS"
                  and math.isfinite(r["errors"]["dynamics"]) and math.isfinite(r["cpu_seconds"]))
