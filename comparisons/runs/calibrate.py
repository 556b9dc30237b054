"""Measuring the error laws: each engine at its law's setting and around it, against the yardstick.

The calibration (:mod:`mbxval.comparisons.analysis.calibration` holds its data and the fit)
is what every derived tolerance rests on.  For one *case* (a scenario with its ``--set``
changes) it measures, in worker processes (:func:`~.jobs.run_jobs`):

* the yardstick: the reference engine converged (:data:`mbxval.engines.reference.CONVERGED`,
  DOPRI5 at rtol 1e-13), with its finite-time Lyapunov exponent along the run (what sets a
  chaotic run's horizon) and the case's ``facts`` at its impacts (the largest effective mass
  1/(∇h_i M⁻¹ ∇h_iᵀ) and free gap acceleration |ḧ_i|, Eq. 34, 36);
* the floor (:func:`floor_record`): the reference at the options the checks run it with,
  against its own arithmetic variants (its contracted build; its initial state moved by one
  ulp), compared as a check compares, as running maxima over time per quantity;
* a point (:func:`point_record`) per engine, law and ladder value (:meth:`ErrorLaw.ladder_values`):
  the engine's run compared with the yardstick by
  :func:`~mbxval.comparisons.analysis.compare.compare_pair`, with the windows a check would
  use (:func:`~mbxval.comparisons.analysis.derivation.windows`) and open accuracy tolerances;
  a chaotic run is compared up to the horizon where its initial discrepancy δ0 has grown
  HORIZON_GROWTH-fold (the check then compares no further than that, ``t_valid``).

:func:`calibrate` runs a list of :class:`Entry` s (from profiles: :func:`entries_of_profile`)
and returns a :class:`~mbxval.comparisons.analysis.calibration.Calibration`;
:func:`missing_entries` is what a calibration lacks, which `mbxval compare` and `check`
measure on the fly before comparing.
"""
from __future__ import annotations

import functools
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..analysis.calibration import QUANTITIES, Calibration, case_key
from ..analysis.expectations import GROWTH_TO
from ..analysis.tolerances import Tolerances

__all__ = ["HORIZON_GROWTH", "CALIBRATION_MATCH_WINDOW", "Entry", "entries_of_profile", "scenario_digest",
           "variant_runs", "arithmetic_spread",
           "entries_of_pairs", "missing_entries", "calibrate", "point_record", "floor_record",
           "case_record"]

#: a chaotic run is calibrated up to where δ0 exp(growth) reaches HORIZON_GROWTH δ0 (the
#: horizon rule of :func:`~mbxval.comparisons.analysis.trajectories.predictability_horizon`
#: with state_tol = HORIZON_GROWTH δ0, at most the linear limit GROWTH_TO)
HORIZON_GROWTH = 1e3
#: impacts and contact phases are paired within this at calibration (wider than any error a law
#: accepts; a larger error is a run that does not reproduce the case)
CALIBRATION_MATCH_WINDOW = 0.1
#: open accuracy tolerances: the calibration measures, it does not judge
_OPEN = {"impact_time_tol": 1.0, "contact_time_tol": 1e3, "contact_force_tol": 1e3}
#: floor curves keep at most this many (t, running max) points
_CURVE_POINTS = 200


@dataclass(frozen=True)
class Entry:
    """One engine at one set of options on one case, to be calibrated (its law's ladder)."""

    case: str
    scenario_data: dict = field(repr=False, compare=False)
    scenario: str
    sets: tuple
    engine: str
    options: tuple  # sorted (name, value) pairs
    lambda1: object = "auto"
    #: the scenario's content (after its sets): a case key names it, the digest makes sure
    digest: str = ""

    @property
    def options_dict(self) -> dict:
        return dict(self.options)


def _freeze(options: dict) -> tuple:
    return tuple(sorted((k, v) for k, v in (options or {}).items()))


def entries_of_pairs(scenario, sets, engines, reference: str, engine_options: dict,
                     lambda1="auto") -> list[Entry]:
    """The entries of one comparison: every engine and the reference with their options."""
    key = case_key(scenario.name, sets)
    digest = scenario_digest(scenario)
    out = []
    for name in dict.fromkeys([reference, *engines]):
        out.append(Entry(case=key, scenario_data=scenario.data, scenario=scenario.name, sets=tuple(sets),
                         engine=name, options=_freeze(engine_options.get(name, {})), lambda1=lambda1,
                         digest=digest))
    return out


def scenario_digest(scenario) -> str:
    """A short hash of the scenario's content (what a calibrated case was measured on)."""
    import hashlib
    return hashlib.sha256(json.dumps(scenario.data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def entries_of_profile(profile) -> list[Entry]:
    """The entries of every check of a :class:`~.profiles.Profile` (engines that import here)."""
    from mbxval.engines import unavailable_reason
    from mbxval.reference import load_scenario
    out = []
    for c in profile.checks:
        sc = load_scenario(c.scenario, c.overrides)
        engines = [e for e in c.engines if unavailable_reason(e) is None]
        lam = c.lambda1 if c.lambda1 is not None else "none"
        out += entries_of_pairs(sc, c.overrides, engines, c.reference, c.options, lambda1=lam)
    return list(dict.fromkeys(out))


def _law(entry: Entry):
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario(entry.scenario_data)
    return make_engine(entry.engine, sc, **entry.options_dict).error_law()


def missing_entries(entries, calibration: Calibration) -> list[Entry]:
    """The entries whose law (or case) ``calibration`` lacks, or whose setting it has no point at."""
    out = []
    for e in entries:
        law = _law(e)
        known = calibration.cases.get(e.case, {}).get("digest")
        if known is not None and known != e.digest:  # another scenario under the same name
            out.append(e)
            continue
        if not calibration.has(e.case, e.engine, law.line):
            out.append(e)
            continue
        values = [float(p["value"]) for p in calibration.line(e.case, e.engine, law.line)["points"]]
        if not any(math.isclose(v, law.value, rel_tol=1e-9) for v in values):
            out.append(e)
    return out


# ------------------------------------------------------------------ in a worker --

@functools.lru_cache(maxsize=32)
def _yardstick(data_json: str, lambda1: str):
    """(scenario, yardstick result, lambda1, growth, facts) of a case (cached per process)."""
    from mbxval.engines import make_engine
    from mbxval.engines.reference import CONVERGED
    from mbxval.reference import load_scenario

    from ..analysis.lyapunov import lyapunov_spectrum
    sc = load_scenario(json.loads(data_json))
    eng = make_engine("reference", sc, **CONVERGED)
    res = eng.simulate()
    lam, growth = None, None
    if lambda1 == "auto":
        spec = lyapunov_spectrum(eng, t_transient=sc.t0, t_end=sc.run.t_end)
        lam, growth = float(spec.exponents[0]), spec.growth
    elif lambda1 not in ("none", None):
        lam = float(lambda1)
    return sc, res, lam, growth, _facts(sc, res)


def _facts(sc, res) -> dict:
    """The largest effective mass and free gap acceleration at the yardstick's impacts."""
    from mbxval.reference.model import model
    m_star, acc = [], []
    if sc.params.has_wall and res.impacts:
        m, p = model(), sc.params.vector()
        for imp in res.impacts:
            x = np.r_[imp.psi, imp.dpsi_minus]
            M = np.array(m.mass_matrix(x, p))
            G = np.array(m.gaps(x, p)[2])
            i = imp.constraint - 1
            m_star.append(1.0 / float(G[i] @ np.linalg.solve(M, G[i])))
            acc.append(abs(float(np.array(m.gap_acceleration(x, imp.t, p)).ravel()[i])))
    return {"effective_mass": max(m_star, default=1.0), "gap_acceleration": max(acc, default=1.0),
            "impacts": len(res.impacts), "contact_phases": len(res.contacts)}


def _open_tolerances(sides, facts) -> Tolerances:
    from ..analysis.derivation import windows
    base = Tolerances()
    w, _ = windows(sides, facts, 0.0, 0.0, base)
    w["match_window"] = CALIBRATION_MATCH_WINDOW
    return base.updated({**_OPEN, **w, "state_tol": 1.0}, where="calibration")


def _compare(ref, res, sc, tol, lam, growth):
    """compare_pair up to the horizon of a HORIZON_GROWTH-fold growth of δ0 (see module doc)."""
    from ..analysis.compare import compare_pair
    first = compare_pair(ref, res, sc, tol, lambda1=lam, growth=growth)
    if lam is None or first.horizon >= first.t_end:
        return first
    state_tol = min(GROWTH_TO, HORIZON_GROWTH * max(first.delta0, tol.delta_floor))
    return compare_pair(ref, res, sc, tol.updated({"state_tol": state_tol}), lambda1=lam, growth=growth)


def _errors(pair) -> dict:
    c = pair.contacts
    contact = max(pair.contact_mismatch, c.max_time_error) if c is not None else math.nan
    force = c.max_force_error if c is not None else math.nan
    imp = pair.impacts.max_time_error if pair.impacts.matched else math.nan
    return {"state": float(pair.max_state_error), "impact_time": float(imp),
            "contact_time": float(contact), "contact_force": float(force)}


def _reproduced(pair) -> tuple[bool, list]:
    """Whether a run reproduces the case's events (no missed/spurious impacts or phases, ran to
    the end): else its errors measure another orbit, not the law."""
    why = []
    if pair.status[1] != "SUCCESS":
        why.append(f"run ended early ({pair.status[1]})")
    if pair.impacts.missed or pair.impacts.spurious:
        why.append(f"{len(pair.impacts.missed)} missed, {len(pair.impacts.spurious)} spurious impacts")
    c = pair.contacts
    if c is not None and (c.missed or c.spurious):
        why.append(f"{len(c.missed)} missed, {len(c.spurious)} spurious contact phases")
    return not why, why


#: the worker-side function of this module's jobs (:attr:`.jobs.Job.target`)
_TARGET = f"{__name__}:run_job"


def run_job(job) -> dict:
    """A calibration job in a worker process: its ``kind`` says which record it makes."""
    p = job.payload
    if job.kind == "calibrate-point":
        return point_record(p["entry"], p["value"])
    if job.kind == "calibrate-floor":
        return floor_record(p["entry"])
    if job.kind == "calibrate-case":
        return case_record(p["entry"])
    raise ValueError(f"calibration job {job.key}: unknown kind {job.kind!r}")


def point_record(entry: Entry, value: float) -> dict:
    """One calibration point: ``entry``'s engine with its law's setting at ``value``."""
    from mbxval.engines import make_engine
    from mbxval.engines.reference import CONVERGED
    from mbxval.reference import load_scenario

    from ..analysis.derivation import Side
    sc0, ref, lam, growth, facts = _yardstick(json.dumps(entry.scenario_data, sort_keys=True),
                                              str(entry.lambda1))
    sc = load_scenario(entry.scenario_data)
    law = make_engine(entry.engine, sc, **entry.options_dict).error_law()
    options = {**entry.options_dict, **law.options_at(value)}
    start = time.perf_counter()
    eng = make_engine(entry.engine, sc, **options)
    res = eng.simulate()
    wall = time.perf_counter() - start
    yard = Side.of(make_engine("reference", sc, **CONVERGED))
    tol = _open_tolerances((Side.of(eng), yard), facts)
    pair = _compare(ref, res, sc, tol, lam, growth)
    ok, why = _reproduced(pair)
    errors = _errors(pair)
    if ok and errors["state"] >= GROWTH_TO:
        ok, why = False, [f"state error {errors['state']:.3g} past the linear limit {GROWTH_TO:g}: "
                          "the run has left the case's orbit"]
    return {"value": law.value_of(options), "options": {k: v for k, v in options.items()
                                                        if isinstance(v, (int, float, str, bool))},
            "ok": ok, "why": why, "status": res.status.name, "errors": errors,
            "t_valid": float(pair.horizon), "t_end": float(pair.t_end), "delta0": float(pair.delta0),
            "wall": wall}


def _curve(times, values) -> dict:
    """Running maximum of ``values`` at ``times`` (sorted), thinned to at most _CURVE_POINTS."""
    order = np.argsort(times)
    t = np.asarray(times, float)[order]
    v = np.maximum.accumulate(np.nan_to_num(np.asarray(values, float)[order], nan=0.0)) if len(t) else t
    if len(t) > _CURVE_POINTS:  # keep where the maximum rises, then the evenly spaced rest
        rise = np.r_[True, np.diff(v) > 0]
        idx = np.unique(np.r_[np.nonzero(rise)[0][-_CURVE_POINTS // 2:],
                              np.linspace(0, len(t) - 1, _CURVE_POINTS // 2).astype(int)])
        t, v = t[idx], v[idx]
    return {"t": [float(a) for a in t], "max": [float(b) for b in v]}


def _spread(a, b, sc, tol) -> dict:
    """Running maxima over time of every quantity's difference between two runs."""
    from ..analysis.compare import compare_pair
    pair = compare_pair(a, b, sc, tol, lambda1=None)
    err = pair.error
    keep = ~err.excluded
    out = {"state": _curve(err.t[keep], err.err[keep])}
    m = pair.impacts
    out["impact_time"] = _curve([a.impacts[p].t for p, _ in m.pairs], np.abs(m.dt))
    c = pair.contacts
    if c is not None and c.pairs:
        ends = [a.contacts[p].t_end for p, _ in c.pairs]
        out["contact_time"] = _curve(ends + [pair.t_end], list(np.maximum(np.abs(c.dt_start), np.abs(c.dt_end)))
                                     + [pair.contact_mismatch])
        f = np.nan_to_num(c.force_error, nan=0.0)
        out["contact_force"] = _curve(ends, f)
    return out


def variant_runs(scenario, options: dict | None = None, *, t_end: float | None = None,
                 dt_out: float | None = None):
    """The reference's run at ``options`` and its runs under every arithmetic variant
    (:data:`mbxval.engines.reference.ARITHMETIC_VARIANTS`): ``(nominal, {name: result})``."""
    from mbxval.engines import make_engine
    from mbxval.engines.reference import ARITHMETIC_VARIANTS
    options = dict(options or {})
    base = make_engine("reference", scenario, **options)
    nominal = base.simulate(t_end=t_end, dt_out=dt_out)
    out = {}
    for name, extra, shift, event_factor in ARITHMETIC_VARIANTS:
        x0 = np.asarray(scenario.x0, float)
        if shift:
            x0 = x0 + shift * np.spacing(np.maximum(np.abs(x0), 1.0))
        opts = {**options, **extra}
        if event_factor != 1.0:
            opts["event_tol"] = event_factor * base.integrator_options.event_tol
        out[name] = make_engine("reference", scenario, **opts).simulate(x0=x0, t_end=t_end, dt_out=dt_out)
    return nominal, out


def arithmetic_spread(scenario, options: dict | None = None, *, t_end: float | None = None,
                      dt_out: float | None = None) -> dict:
    """The largest difference between the reference's run at ``options`` and its arithmetic
    variants: {"x": samples, "x_final", "t_final", "impacts": impact times (paired in order, same
    constraints), "contacts": phase start and end times, "forces"} -- a run's arithmetic floor
    in one number per quantity (what a test of agreement beyond the integrators' errors adds)."""
    nominal, runs = variant_runs(scenario, options, t_end=t_end, dt_out=dt_out)
    out = {"x": 0.0, "x_final": 0.0, "t_final": 0.0, "impacts": 0.0, "contacts": 0.0, "forces": 0.0}
    for r in runs.values():
        n = min(r.t.size, nominal.t.size)
        out["x"] = max(out["x"], float(np.abs(r.x[:n] - nominal.x[:n]).max(initial=0.0)))
        out["x_final"] = max(out["x_final"], float(np.abs(r.x_final - nominal.x_final).max()))
        out["t_final"] = max(out["t_final"], abs(r.t_final - nominal.t_final))
        if [i.constraint for i in r.impacts] == [i.constraint for i in nominal.impacts]:
            dt = [abs(a.t - b.t) for a, b in zip(r.impacts, nominal.impacts)]
            out["impacts"] = max(out["impacts"], max(dt, default=0.0))
        else:
            out["impacts"] = math.inf  # the variants meet other impact sequences: no floor
        for a, b in zip(r.contacts, nominal.contacts):
            out["contacts"] = max(out["contacts"], abs(a.t_start - b.t_start), abs(a.t_end - b.t_end))
            if len(a.force) == len(b.force) and len(a.force):
                scale = max(abs(v) for v in b.force) or 1.0
                out["forces"] = max(out["forces"], max(abs(u - v) for u, v in zip(a.force, b.force)) / scale)
    return out


def floor_record(entry: Entry) -> dict:
    """The case's arithmetic floor: the reference at ``entry``'s options against its variants, as
    running maxima over time of every quantity as a check compares it."""
    from mbxval.engines import make_engine
    from mbxval.engines.reference import ARITHMETIC_VARIANTS
    from mbxval.reference import load_scenario

    from ..analysis.derivation import Side
    sc = load_scenario(entry.scenario_data)
    _, _, _, _, facts = _yardstick(json.dumps(entry.scenario_data, sort_keys=True), str(entry.lambda1))
    nominal, runs = variant_runs(sc, entry.options_dict)
    tol = _open_tolerances((Side.of(make_engine("reference", sc, **entry.options_dict)),), facts)
    curves = {name: _spread(nominal, other, sc, tol) for name, other in runs.items()}
    merged = {}
    for q in QUANTITIES:
        ts = sorted({t for c in curves.values() if q in c for t in c[q]["t"]})
        if not ts:
            continue
        vals = [max(_at(c[q], t) for c in curves.values() if q in c) for t in ts]
        merged[q] = _curve(ts, vals)
    merged["source"] = ("the reference (" + (", ".join(f"{k}={v}" for k, v in entry.options) or "its options")
                        + ") against its " + ", ".join(v[0] for v in ARITHMETIC_VARIANTS)
                        + ": the largest difference so far, per quantity")
    return merged


def _at(curve: dict, t: float) -> float:
    ts, vs = curve["t"], curve["max"]
    k = int(np.searchsorted(ts, t + 1e-12, side="right")) - 1
    return float(vs[k]) if k >= 0 else 0.0


def case_record(entry: Entry) -> dict:
    """The case's yardstick facts (and its lambda1 mode)."""
    sc, ref, lam, growth, facts = _yardstick(json.dumps(entry.scenario_data, sort_keys=True),
                                             str(entry.lambda1))
    return {"facts": facts, "lambda1": lam, "lambda1_mode": str(entry.lambda1),
            "t_end": float(sc.run.t_end), "t0": float(sc.t0)}


# ---------------------------------------------------------------- orchestration --

def calibrate(entries, *, workers: int | None = None, progress=True, timeout: float | None = None,
              calibration: Calibration | None = None) -> Calibration:
    """Measure ``entries`` (their laws' ladders, their cases' facts and floors) into
    ``calibration`` (default: a new one) and return it."""
    from .jobs import Job, run_jobs
    cal = calibration if calibration is not None else Calibration()
    entries = list(dict.fromkeys(entries))
    jobs, meta = [], {}
    cases = {}
    for e in entries:
        cases.setdefault(e.case, e)
    for key, e in cases.items():
        if "facts" not in cal.cases.get(key, {}):
            k = f"case|{key}"
            jobs.append(Job(k, "reference", e.scenario_data, kind="calibrate-case", target=_TARGET,
                            payload={"entry": e}, timeout=timeout))
            meta[k] = ("case", e, None, None)
    floors_done = set()
    for e in entries:
        if e.engine == "reference" and (e.case, e.options) not in floors_done \
                and "floor" not in cal.cases.get(e.case, {}):
            floors_done.add((e.case, e.options))
            k = f"floor|{e.case}|{e.options}"
            jobs.append(Job(k, "reference", e.scenario_data, kind="calibrate-floor", target=_TARGET,
                            payload={"entry": e}, timeout=timeout))
            meta[k] = ("floor", e, None, None)
        law = _law(e)
        for v in law.ladder_values():
            k = f"point|{e.case}|{e.engine}|{law.line}|{v:.9g}|{e.options}"
            jobs.append(Job(k, e.engine, e.scenario_data, kind="calibrate-point", target=_TARGET,
                            payload={"entry": e, "value": v}, timeout=timeout))
            meta[k] = ("point", e, law, v)
    if not jobs:
        return cal
    # the longest runs first (a pool finishes sooner), a case's jobs together (each worker
    # computes a case's yardstick once)
    span = {k: (-float(e.scenario_data.get("run", {}).get("t_end", 0.0)), e.case) for k, (_, e, _, _) in meta.items()}
    jobs.sort(key=lambda j: span[j.key])
    out = run_jobs(jobs, workers=workers, progress=progress, desc="calibrate")
    failures = []
    for k, (kind, e, law, v) in meta.items():
        res = out[k]
        case = cal.cases.setdefault(e.case, {"scenario": e.scenario, "set": list(e.sets), "digest": e.digest})
        if not res["ok"]:
            if kind == "point":  # a setting the engine cannot run is a failed point, not a crash
                line = case.setdefault("engines", {}).setdefault(e.engine, {}).setdefault(
                    law.line, {"setting": law.setting, "order": law.order, "option": law.option,
                               "theory": law.theory, "points": []})
                line["points"].append({"value": law.value_of(law.options_at(v)), "ok": False, "why": [res["error"]],
                                       "status": "ERROR", "errors": {}, "options": {}})
                continue
            failures.append(f"{k}: {res['error']}")
            continue
        value = res["value"]
        if kind == "case":
            case.update(value)
        elif kind == "floor":
            case["floor"] = value
            case["reference_options"] = dict(e.options)
        else:
            line = case.setdefault("engines", {}).setdefault(e.engine, {}).setdefault(
                law.line, {"setting": law.setting, "order": law.order, "option": law.option,
                           "theory": law.theory, "points": []})
            line["points"] = [p for p in line["points"] if not (
                math.isfinite(p.get("value", math.nan)) and math.isclose(p["value"], value["value"], rel_tol=1e-9))]
            line["points"].append(value)
            line["points"].sort(key=lambda p: p.get("value", math.nan))
    if failures:
        from mbxval.reference.results import EngineError
        raise EngineError("calibration failed: " + "; ".join(failures[:3]))
    return cal
