"""Runs for the physics audit: the output grid an audit needs, and the audit run itself.

The audit (:mod:`mbxval.comparisons.analysis.audit`) judges a run from its samples; how
densely they must lie depends on the wall:

* **rigid** wall (and no wall): samples at most the engine's step h = 2π/(ω1 N) apart (N the
  engine's ``steps_per_period``) -- an excursion into the wall between two samples outside it is
  then at most A h²/8 deep (the audit reports that bound), and the energy balance's quadrature
  (O(h⁶)) lies far below an integrator's error at its own step;
* **compliant** wall: a contact lasts T_c, far less than any output step of the flight (T_c ~
  1e-3 at the engines' defaults), and a grid that fine over the whole run costs seconds per time
  unit on the error-controlled engines (Drake, exudyn-penalty).  So the run is made twice: a
  first run on the flight grid shows where the contacts are (its impact records), and the
  audited run adds :data:`SAMPLES_PER_CONTACT` samples per T_c in a window [t − 2 T_c,
  t + 4 T_c] around each record t (a record's t is the onset, or for exudyn-penalty the deepest
  point; a contact lasts at most ~1.5 T_c beyond it), and on a fixed-step engine (MuJoCo's
  ``timestep``, drake-discrete's ``time_step``) its own step times there too: a contact
  resolved by a few steps is piecewise linear between its step states, whose deepest is then
  sampled exactly.  T_c is the half-period π/ω of a linear
  wall spring, π δ/v for a contact that reaches depth δ = v/ω at approach speed v: the engine's
  reported deepest penetration (``stats["max_penetration"]``) over the fastest record's |ḣ⁻|.
  The second run is the same trajectory on engines with a fixed step (MuJoCo, drake-discrete:
  their outputs are interpolated) and differs at the integrator's tolerance on the others
  (which step to every output time); the audit counts the samples it found inside each of the
  second run's own contacts and states the resulting bound, so a window that missed its
  contact shows as an unresolved contact, never as a smaller depth.
"""
from __future__ import annotations

import math

import numpy as np

from ..analysis.audit import _rates, audit_result, wall_of

__all__ = ["SAMPLES_PER_CONTACT", "rigid_step", "contact_time_hint", "contact_windows", "audit_run",
           "audit_step", "audit_grid", "audit_job", "audit_records", "audit_sweep"]

#: samples per nominal contact duration T_c in a compliant wall's windows: with n >= 2 samples
#: inside a half-sine contact the sampled depth is within 1 − cos(π/(2(n − 1))) of the peak
#: (analysis.audit); 32 per T_c gives n ~ 32 and 1.3e-3
SAMPLES_PER_CONTACT = 32
#: a window around a record t: [t − BEFORE T_c, t + AFTER T_c]
BEFORE, AFTER = 2.0, 4.0
#: a profile's compliant runs are audited again over at most their first RERUN_SPAN time units
#: (the first impacts of every check, a few per run, which is what a contact model's audit
#: measures: penetration, e_eff and the energy lost per impact): the rerun costs what the run
#: did over that span, and on a chaotic orbit an error-controlled engine's rerun drifts from
#: the run whose contacts placed its windows; `mbxval audit` audits a whole run
RERUN_SPAN = 10.0


def rigid_step(engine) -> float:
    """The engine's nominal step h = 2π/(ω1 N), N its ``steps_per_period`` (non-dimensional)."""
    sc = engine.scenario
    n = engine.options.get("steps_per_period") or sc.run.steps_per_period
    return sc.period / float(n)


def contact_time_hint(result, params) -> float | None:
    """T_c ≈ π δ_max / max |ḣ⁻| (module docstring), or None without records or a reported depth."""
    depth = result.stats.get("max_penetration")
    speeds = [abs(_rates(params, imp)[0]) for imp in result.impacts]
    if not depth or not speeds or max(speeds) <= 0.0:
        return None
    return math.pi * float(depth) / max(speeds)


def contact_windows(result, params, t0: float, t_end: float) -> np.ndarray:
    """Extra output times: :data:`SAMPLES_PER_CONTACT` per T_c around each impact record."""
    tc = contact_time_hint(result, params)
    if tc is None:
        return np.zeros(0)
    step = tc / SAMPLES_PER_CONTACT
    offsets = np.arange(-BEFORE * SAMPLES_PER_CONTACT, AFTER * SAMPLES_PER_CONTACT + 1) * step
    times = [imp.t + offsets for imp in result.impacts]
    fixed = result.stats.get("time_step") or result.stats.get("timestep")
    if fixed:  # a fixed-step engine: its own steps in the windows too (its states there, exactly)
        for imp in result.impacts:
            k = np.arange(math.floor((imp.t - BEFORE * tc - t0) / fixed), math.ceil((imp.t + AFTER * tc - t0) / fixed) + 1)
            times.append(t0 + k * float(fixed))
    times = np.concatenate(times)
    return np.unique(times[(times > t0) & (times < t_end)])


def audit_step(engine, dt_out: float) -> float:
    """The first run's output step: ``dt_out``, at most the engine's step on a rigid wall (and
    without a wall); 0 (only the end) stays 0 on a compliant wall."""
    if wall_of(engine.name, engine.scenario.params) == "compliant":
        return dt_out
    h = rigid_step(engine)
    return h if dt_out <= 0 else min(dt_out, h)


def audit_grid(engine, t0: float, t_end: float, dt_out: float) -> np.ndarray:
    """The first run's grid (:func:`audit_step`)."""
    from mbxval.engines import output_grid
    return output_grid(t0, t_end, audit_step(engine, dt_out))


def audit_run(engine, *, t_end: float | None = None, dt_out: float | None = None, progress=None):
    """Run ``engine`` on its scenario for an audit (module docstring) -> (Result, Audit, plan).

    plan: {"wall", "runs", "grid_step", "contact_time_hint", "window_step", "samples"}.
    """
    sc = engine.scenario
    t0 = sc.t0
    t_end = sc.run.t_end if t_end is None else float(t_end)
    dt_out = sc.run.dt_out if dt_out is None else float(dt_out)
    wall = wall_of(engine.name, sc.params)
    grid = audit_grid(engine, t0, t_end, dt_out)
    res = engine.run(sc.x0, t0, grid, t_end, progress=progress)
    plan = {"wall": wall, "runs": 1, "grid_step": float(np.diff(grid).max()) if grid.size > 1 else 0.0,
            "contact_time_hint": None, "window_step": None}
    if wall == "compliant" and res.impacts:
        plan["contact_time_hint"] = tc = contact_time_hint(res, sc.params)
        extra = contact_windows(res, sc.params, t0, t_end)
        if extra.size:
            plan.update(runs=2, window_step=tc / SAMPLES_PER_CONTACT)
            res = engine.run(sc.x0, t0, np.union1d(grid, extra), t_end, progress=progress)
    plan["samples"] = int(res.t.size)
    return res, audit_result(res, sc, wall=wall, contact_time=plan["contact_time_hint"]), plan


def run_job(job) -> dict:
    """An audit job in a worker process (:attr:`.jobs.Job.target`): the engine built from the
    job, then :func:`audit_job` with the job's payload."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    engine = make_engine(job.engine, load_scenario(job.scenario_data), **job.options)
    return audit_job(engine, job.payload)


#: the worker-side function of this module's jobs
_TARGET = f"{__name__}:run_job"


def audit_job(engine, spec: dict) -> dict:
    """A job's audit (kind 'audit' of :mod:`.jobs`, in a worker process): ``spec`` {"extra":
    output times, "contact_time": T_c, "t_end"} reruns the scenario's grid up to t_end plus those
    times (the windows of a first run made elsewhere); {} makes both runs (:func:`audit_run`).
    Returns {"audit": Audit, "plan": dict}."""
    sc = engine.scenario
    if "extra" not in spec:
        _, audit, plan = audit_run(engine)
        return {"audit": audit, "plan": plan}
    from mbxval.engines import output_grid
    t_end = float(spec.get("t_end", sc.run.t_end))
    grid = np.union1d(output_grid(sc.t0, t_end, sc.run.dt_out), np.asarray(spec["extra"], float))
    res = engine.run(sc.x0, sc.t0, grid[grid <= t_end], t_end)
    tc = spec.get("contact_time")
    plan = {"wall": "compliant", "runs": 2, "grid_step": sc.run.dt_out, "contact_time_hint": tc,
            "window_step": tc / SAMPLES_PER_CONTACT if tc else None, "samples": int(res.t.size)}
    return {"audit": audit_result(res, sc, wall="compliant", contact_time=tc), "plan": plan}


def audit_records(records, *, workers: int | None = None, progress: bool = True) -> dict:
    """The audit of every engine run of a profile's records ({"check": CheckSpec, "outcome":
    ScenarioOutcome}, :func:`.check.run_profile`) -> {check name: {engine: {"audit", "source",
    "error"}}}.

    A rigid wall's run (and a run without a wall) is audited as it is, on its own samples (the
    audit states what they could miss); a compliant wall's contacts are shorter than any
    output step, so it is run again, over at most its first :data:`RERUN_SPAN` time units,
    with dense windows around the contacts its run found (:func:`contact_windows`; jobs in
    worker processes, the check's options and timeout).
    """
    from .jobs import Job, run_jobs
    out, jobs = {}, []
    for rec in records:
        c, o = rec["check"], rec["outcome"]
        row = out.setdefault(c.name, {})
        for name, res in o.results.items():
            sc = o.scenarios_run.get(name, o.scenario)
            try:
                wall = wall_of(name, sc.params)
            except (ValueError, ImportError) as exc:
                row[name] = {"audit": None, "source": None, "error": f"{type(exc).__name__}: {exc}"}
                continue
            if wall != "compliant":
                row[name] = {"audit": audit_result(res, sc, wall=wall), "source": "the run's samples",
                             "error": None}
                continue
            t_end = min(sc.run.t_end, sc.t0 + RERUN_SPAN)
            extra = contact_windows(res, sc.params, sc.t0, t_end)
            if not extra.size:  # no contact: nothing the samples could miss
                row[name] = {"audit": audit_result(res, sc, wall=wall), "source": "the run's samples",
                             "error": None}
                continue
            spec = {"extra": extra.tolist(), "contact_time": contact_time_hint(res, sc.params), "t0": sc.t0,
                    "t_end": t_end}
            jobs.append(Job(f"{c.name}|audit|{name}", name, sc.data, (c.options or {}).get(name, {}),
                            kind="audit", timeout=c.timeout, target=_TARGET, payload=spec))
    done = run_jobs(jobs, workers=workers, progress=progress or None, desc="audit: compliant walls") if jobs else {}
    for job in jobs:
        check = job.key.split("|", 1)[0]
        r = done[job.key]
        span = job.payload["t_end"] - job.payload["t0"]
        out[check][job.engine] = ({"audit": r["value"]["audit"], "plan": r["value"]["plan"], "wall": r["wall"],
                                   "source": f"rerun over t0 + {span:.4g} with dense windows around its contacts",
                                   "error": None}
                                  if r["ok"] else {"audit": None, "source": None, "error": r["error"]})
    return out


def audit_sweep(scenario, lines, *, workers: int | None = None, progress: bool = True,
                timeout: float | None = None) -> list[dict]:
    """Audits of engines over one option each (``mbxval audit --sweep`` as jobs in worker
    processes): ``lines`` [(engine, option, values)] on ``scenario`` -> one row per value,
    {"engine", "option", "value", "audit" (its summary, or None), "error"}, in order."""
    from .jobs import Job, run_jobs
    jobs = [Job(f"sweep|{engine}|{key}|{v!r}", engine, scenario.data, {key: v}, kind="audit", timeout=timeout,
                target=_TARGET)
            for engine, key, values in lines for v in values]
    done = run_jobs(jobs, workers=workers, progress=progress or None, desc="audit: compliant walls against stiffness")
    rows = []
    for job in jobs:
        (key, v), = job.options.items()
        r = done[job.key]
        rows.append({"engine": job.engine, "option": key, "value": v,
                     "audit": r["value"]["audit"].summary() if r["ok"] else None,
                     "error": None if r["ok"] else r["error"]})
    return rows
