"""The work-precision study's measurements: one configuration's run, timed, and its errors
against the converged reference (the yardstick).

Everything here runs in a worker process (:func:`run_task` is the sweep's task function):
the engine is built, warmed up on a short run, then timed with ``time.process_time`` (CPU
seconds of the worker process; a run shorter than ``min_cpu`` is repeated in three batches
and the cheapest batch's mean taken);
the errors are computed there too, against the yardstick run (the reference engine's
DOPRI5 at rtol 1e-13, :data:`~mbxval.comparisons.studies.workprecision.matrix.YARDSTICK`), which each worker
computes once per scenario (it is deterministic and costs milliseconds).

Errors (non-dimensional; ``inf`` where a run does not reproduce what is measured, ``nan``
where it does not apply):

* ``state``: max-norm of x(t_s) − x_ref(t_s), angles modulo 2π, at the plan's t_state;
* ``impact_time``: the largest |Δt| over the yardstick's first N impacts, matched with
  :func:`~mbxval.comparisons.analysis.match_impacts`; ``inf`` if one of them is missed or an
  impact the yardstick does not have comes before the N-th;
* ``restitution``: the largest |e_eff − e| over those matched impacts, e_eff = −ḣ⁺/ḣ⁻ of the
  engine's own impact records (the audit's, :func:`mbxval.comparisons.analysis.audit.e_eff`:
  ḣ = ∇h_i(ψ)·ψ̇, Eq. 34, 36);
* ``contact_start``, ``contact_end``: the largest start and end time errors of the
  yardstick's contact phases matched with :func:`~mbxval.comparisons.analysis.match_contacts`
  (``inf`` if one is missed or spurious);
* ``energy`` and ``penetration``: the physics audit (:mod:`mbxval.comparisons.analysis.audit`)
  of a run of its own over [t0, t_s] sampled every ``dt_energy`` (:func:`audit_metrics`):
  its energy-balance residual, max over time of |E(t) − E(t0) − ∫ P dt| over the flight
  pieces between the impact records (:mod:`mbxval.comparisons.analysis.energy`; the impacts'
  own jumps are excluded: the impact law is what ``restitution`` measures), and its largest
  penetration −h_i over the samples and the records' configurations.  Measured for rigid
  walls and smooth flight; a compliant wall's contact energy is in no record and its depth
  needs the audit's dense windows around each contact (``mbxval audit``), so both are ``nan``
  there.  Their quadrature and sampling are part of the yardstick's floor;
* ``statistics`` (hyperchaotic plan): the largest two-sample Kolmogorov-Smirnov distance of
  the six section coordinates against the yardstick's beyond the horizon
  (:func:`~mbxval.comparisons.analysis.compare_statistics`, whose verdict is kept);
* ``spectrum`` (spectrum tasks; compared in the main process): the largest difference of
  an exponent in units of the combined standard errors
  (:func:`~mbxval.comparisons.analysis.compare_spectra`);
* ``dynamics`` (dynamics tasks, :func:`transition_record`; compared in the main process):
  |q1* − q1*_ref|, the distance of the engine's value of the plan's transition (Section 5,
  located by the dynamics study's locator, :func:`~mbxval.comparisons.studies.dynamics.locate`)
  from the reference engine's; its floor is the two locations' bisection precisions.  Its
  cost is the CPU seconds of the whole location (``cpu``), not per time unit.
"""
from __future__ import annotations

import math
import time
from functools import lru_cache

import numpy as np

from mbxval.reference.geometry import state_distance

from ...analysis.audit import restitution_errors

__all__ = ["METRICS", "run_task", "run_errors", "yardstick_run", "spectrum_record",
           "transition_record"]

#: the error metrics of a configuration (the ``metric`` coordinate of the dataset)
METRICS = ("state", "impact_time", "restitution", "contact_start", "contact_end", "energy",
           "penetration", "statistics", "spectrum", "dynamics")

_NAN = math.nan


@lru_cache(maxsize=8)
def _scenario(name: str):
    from mbxval.reference import load_scenario
    return load_scenario(name)


def _grid(sc, plan: dict) -> np.ndarray:
    """The timed run's samples: t_state, t_end and, for the statistics, the Poincaré section
    times t0 + k·period beyond statistics_from (few: the output grid changes the trajectory
    and the cost of engines that step to each output time)."""
    t0, t_end = sc.t0, sc.t0 + plan["t_end"]
    times = [t0 + plan["t_state"], t_end]
    if plan.get("statistics_from") is not None:
        k0 = math.ceil(plan["statistics_from"] / sc.period)
        times += list(t0 + sc.period * np.arange(k0, math.floor(plan["t_end"] / sc.period) + 1))
    return np.unique(np.array(times))


@lru_cache(maxsize=8)
def _yardstick_cached(name: str, plan_items: tuple, options_items: tuple):
    from mbxval.engines import make_engine
    plan, options = dict(plan_items), dict(options_items)
    sc = _scenario(name)
    eng = make_engine("reference", sc, **options)
    return eng.run(sc.x0, sc.t0, _grid(sc, plan), sc.t0 + plan["t_end"])


def yardstick_run(name: str, plan: dict, options: dict):
    """The yardstick's run of scenario ``name`` on the plan's grid (cached in this process)."""
    return _yardstick_cached(name, tuple(sorted((k, v) for k, v in plan.items()
                                                if not isinstance(v, (list, tuple)))),
                             tuple(sorted(options.items())))


def _at(res, t: float):
    """The sample of ``res`` at time t (on its grid), or None if the run did not get there."""
    if res.t.size == 0:
        return None
    k = int(np.argmin(np.abs(res.t - t)))
    return res.x[k] if abs(res.t[k] - t) <= 1e-9 * max(1.0, abs(t)) else None


def run_errors(res, ref, sc, plan: dict) -> tuple[dict, dict]:
    """``(errors, details)`` of the run ``res`` against the yardstick run ``ref`` (all but
    ``energy`` and ``penetration``, which need a run of their own: :func:`audit_metrics`)."""
    from ...analysis import match_contacts, match_impacts
    params = sc.params
    t0 = sc.t0
    t_s = t0 + plan["t_state"]
    err = {m: _NAN for m in METRICS}
    det = {}
    xs, xr = _at(res, t_s), _at(ref, t_s)
    err["state"] = float(state_distance(xs, xr)) if xs is not None else math.inf
    n = int(plan.get("n_impacts", 0))
    if n:
        refs = list(ref.impacts[:n])
        if len(refs) < n:
            raise ValueError(f"workprecision: the yardstick has {len(refs)} impacts on "
                             f"{sc.name} up to t = {ref.t_final:g}, the plan asks for {n}")
        window = plan.get("match_window", 0.1)
        t_last = refs[-1].t
        mine = [imp for imp in res.impacts if imp.t <= t_last + window]
        m = match_impacts(refs, mine, window=window, params=params)
        before = [j for j in m.spurious if mine[j].t <= t_last]
        det.update(impacts_matched=m.matched, impacts_missed=len(m.missed), impacts_spurious=len(before))
        dts = np.abs(m.dt)
        det["impact_time_matched"] = float(dts.max()) if dts.size else _NAN
        complete = m.matched == n and not before
        err["impact_time"] = float(dts.max()) if complete else math.inf
        rest = restitution_errors(params, [mine[q] for _, q in m.pairs])
        err["restitution"] = float(rest.max()) if (complete and rest.size) else math.inf
    if plan.get("contacts"):
        cm = match_contacts(ref.contacts, res.contacts, window=plan.get("contact_window", 0.5),
                            t_stop=t0 + plan["t_end"])
        det.update(contacts_matched=len(cm.pairs), contacts_missed=len(cm.missed),
                   contacts_spurious=len(cm.spurious))
        ok = cm.pairs and not cm.missed and not cm.spurious
        err["contact_start"] = float(np.abs(cm.dt_start).max()) if ok else math.inf
        err["contact_end"] = float(np.abs(cm.dt_end).max()) if ok else math.inf
    if plan.get("statistics_from") is not None:
        from ...analysis import Tolerances, compare_statistics
        st = compare_statistics(ref, res, params, t0=t0, period=sc.period,
                                t_from=t0 + plan["statistics_from"], t_to=t0 + plan["t_end"],
                                tol=Tolerances())
        if st.get("evaluated"):
            ks = [v["statistic"] for k, v in st["tests"].items() if k.startswith("ks_")]
            err["statistics"] = float(max(ks))
            det.update(statistics_passed=bool(st["passed"]),
                       statistics_min_p=float(min(v["p"] for v in st["tests"].values())))
        else:
            err["statistics"] = math.inf
            det["statistics_passed"] = False
    return err, det


def audit_metrics(eng, sc, plan: dict) -> dict:
    """``energy`` and ``penetration`` of ``eng`` over [t0, t0 + t_state]: the audit of a run of
    its own sampled every ``dt_energy`` (untimed); nan where that run fails or stops short."""
    from mbxval.engines import output_grid

    from ...analysis.audit import audit_result
    t0, t_s = sc.t0, sc.t0 + plan["t_state"]
    try:
        res = eng.run(sc.x0, t0, output_grid(t0, t_s, plan["dt_energy"]), t_s)
    except Exception:  # noqa: BLE001 - the timed run's status says why
        return {"energy": _NAN, "penetration": _NAN}
    if res.t.size == 0 or res.t[-1] < t_s - 1e-9:
        return {"energy": _NAN, "penetration": _NAN}
    audit = audit_result(res, sc)
    return {"energy": audit.balance.max, "penetration": audit.penetration.max if sc.params.has_wall else _NAN}


def _timed(run, min_cpu: float, max_repeats: int, batches: int = 3):
    """(result, CPU seconds per run, wall seconds per run, runs) of ``run()``.

    A run shorter than ``min_cpu`` is repeated in ``batches`` batches of at least
    min_cpu / batches CPU seconds each (at most max_repeats runs in all) and the cheapest
    batch's mean taken: interference from other processes (caches, clock) only adds time.
    """
    c0, w0 = time.process_time(), time.perf_counter()
    res = run()
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    if cpu >= min_cpu or max_repeats <= 1:
        return res, cpu, wall, 1
    per_batch = max(1, (max_repeats - 1) // batches)
    best, total = (cpu, wall), 1
    for _ in range(batches):
        n, c_sum, w_sum = 0, 0.0, 0.0
        while n < per_batch and c_sum < min_cpu / batches:
            c0, w0 = time.process_time(), time.perf_counter()
            run()
            c_sum += time.process_time() - c0
            w_sum += time.perf_counter() - w0
            n += 1
        total += n
        if c_sum / n < best[0]:
            best = (c_sum / n, w_sum / n)
    return res, best[0], best[1], total


def _build(engine: str, sc, options: dict):
    from mbxval.engines import make_engine
    c0 = time.process_time()
    eng = make_engine(engine, sc, **options)
    return eng, time.process_time() - c0


def _failed(kind: str, exc: BaseException, **extra) -> dict:
    return {"status": kind, "message": f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:500],
            "errors": {m: _NAN for m in METRICS}, "details": {}, **extra}


def spectrum_record(task: dict) -> dict:
    """A spectrum task: the engine's Lyapunov spectrum over the plan's window, timed."""
    from ...analysis import lyapunov_spectrum
    sc = _scenario(task["scenario"])
    t_tr, periods = task["plan"]["spectrum"]
    t_transient = sc.t0 + float(t_tr)
    t_end = t_transient + int(periods) * sc.period
    try:
        eng, build = _build(task["engine"], sc, task["options"])
        c0, w0 = time.process_time(), time.perf_counter()
        spec = lyapunov_spectrum(eng, t_transient=t_transient, t_end=t_end, history_points=0)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    except Exception as exc:  # noqa: BLE001 - a configuration that does not run is a result
        return _failed("error", exc)
    return {"status": "SUCCESS", "message": "", "cpu": cpu, "wall": wall, "build_cpu": build,
            "time_units": t_end - sc.t0, "cpu_per_time_unit": cpu / (t_end - sc.t0),
            "repeats": 1, "exponents": spec.exponents.tolist(), "stderr": spec.stderr.tolist(),
            "method": spec.method, "errors": {m: _NAN for m in METRICS}, "details": {}}


#: the period maps' rtol of a dynamics task: their error (~1e-13 per period) far below the
#: study's dynamics_tol (1e-10), so that a transition's error is the engine setting's
DYNAMICS_RTOL = 1e-12


@lru_cache(maxsize=4)
def _transition_orbit(key: str) -> dict:
    from ..dynamics import reference_orbit, transition_spec
    return reference_orbit(transition_spec(key))


def transition_record(task: dict) -> dict:
    """A dynamics task: the plan's transition located on the engine at the task's options to
    the task's ``locate_tol``, by the dynamics study's cell
    (:func:`~mbxval.comparisons.studies.dynamics.locate`, with the other settings of its
    :class:`~mbxval.comparisons.studies.dynamics.DynamicsSettings`; a compliant wall from its
    predicted value), timed in CPU seconds."""
    from ..dynamics import DynamicsSettings, engine_plan, locate
    key = task["plan"]["transition"]
    s = DynamicsSettings(rtol=DYNAMICS_RTOL)
    options = {k: v for k, v in task["options"].items() if k != "wall_clock_limit"}
    plan = engine_plan(task["engine"])
    cell = {"engine": task["engine"], "transition": key, "method": plan["method"],
            "options": options, "orbit": _transition_orbit(key), "budget": task["budget"],
            "orbit_settings": {"rtol": s.rtol, "tangent_eps": s.tangent_eps,
                               "tangent_scheme": "central"},
            "locate_tol": task.get("locate_tol", s.locate_tol), "predict": plan["compliant"],
            "sweep": {"points": s.sweep_points, "tol": s.sweep_tol}}
    c0 = time.process_time()
    rec = locate(cell)
    cpu = time.process_time() - c0
    ok = rec["status"] == "ok"
    return {"status": "SUCCESS" if ok else "error", "message": "" if ok else rec.get("message", ""),
            "cpu": cpu, "wall": rec["wall_time"], "build_cpu": 0.0, "repeats": 1,
            "time_units": _NAN, "cpu_per_time_unit": _NAN, "transition": key,
            "value": rec["value"], "precision": rec["precision"], "method": rec["method"],
            "errors": {m: _NAN for m in METRICS}, "details": {}}


def run_task(task: dict) -> dict:
    """The sweep's task function: one configuration (or floor, or spectrum) -> its record.

    task: {"kind": "run" | "spectrum" | "dynamics", "scenario", "engine", "options", "plan"
    (Plan.to_dict() plus match windows), "yardstick" (options), "min_cpu", "max_repeats",
    "budget" (of a dynamics task, seconds)}.
    """
    if task["kind"] == "spectrum":
        return spectrum_record(task)
    if task["kind"] == "dynamics":
        return transition_record(task)
    from mbxval.engines import get_engine
    sc = _scenario(task["scenario"])
    plan = task["plan"]
    grid = _grid(sc, plan)
    t0, t_end = sc.t0, sc.t0 + plan["t_end"]
    try:
        eng, build = _build(task["engine"], sc, task["options"])
        warm = min(0.05 * sc.period, 0.5 * plan["t_end"])
        eng.run(sc.x0, t0, [t0 + warm], t0 + warm)
        res, cpu, wall, n = _timed(lambda: eng.run(sc.x0, t0, grid, t_end), task["min_cpu"],
                                   task["max_repeats"])
    except Exception as exc:  # noqa: BLE001 - a configuration that does not run is a result
        return _failed("error", exc)
    ref = yardstick_run(task["scenario"], plan, task["yardstick"])
    err, det = run_errors(res, ref, sc, plan)
    rigid = "rigid" in get_engine(task["engine"]).capabilities.contact
    if rigid or not sc.params.has_wall:
        err.update(audit_metrics(eng, sc, plan))
    span = max(res.t_final - t0, 1e-12)
    det.update(impacts=len(res.impacts), contact_phases=len(res.contacts))
    return {"status": res.status.name, "message": res.message[:500], "cpu": cpu, "wall": wall,
            "build_cpu": build, "repeats": n, "time_units": span, "t_final": res.t_final,
            "cpu_per_time_unit": cpu / span, "errors": err, "details": det}
