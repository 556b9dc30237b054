"""One scenario on several engines, each compared with the reference.

:func:`plan_scenario` turns a scenario, the engines and the comparison settings
into :class:`~.jobs.Job` s (one run per engine, spectra where asked, the
reference's finite-time exponent for the predictability horizon) and derives
every pair's tolerances from the two engines' error laws and the calibration
(:func:`mbxval.comparisons.analysis.derivation.derive`); :func:`run_scenario`
first measures what the calibration lacks (:mod:`.calibrate`), runs the jobs
(:func:`~.jobs.run_jobs`) and :func:`assemble` compares every engine with the
reference (:func:`mbxval.comparisons.analysis.compare.compare_pair`) into a
:class:`ScenarioOutcome`.  :func:`perturb_scenario` gives one engine a modified
scenario: a deliberate fault, to see a comparison catch it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..analysis.calibration import Calibration, case_key
from ..analysis.compare import PairComparison, compare_pair
from ..analysis.derivation import DerivedTolerances, Side, Underivable, derive
from ..analysis.expectations import apply_expectation
from ..analysis.lyapunov import Spectrum
from ..analysis.tolerances import Tolerances
from .jobs import Job, run_jobs
from .results_folder import save_run

__all__ = ["perturbation_applies", "perturb_scenario", "ScenarioOutcome", "Plan", "plan_scenario",
           "run_scenario", "assemble", "save_outcome", "format_pair", "derive_pairs", "calibrated",
           "compare", "CHECKS"]

#: first key segments that only a physical / only a non-dimensional scenario has
_PHYSICAL_KEYS = {"rods", "gravity", "joint_damping", "forcing", "wall"}
_NONDIM_KEYS = {"nondimensional"}


def perturbation_applies(assignment: str, scenario) -> bool:
    """Whether a KEY=VALUE change belongs to this scenario's kind of model."""
    head = assignment.split("=", 1)[0].strip().split(".")[0]
    head = "rods" if head.startswith("rods[") else head
    if scenario.units == "physical":
        return head not in _NONDIM_KEYS
    return head not in _PHYSICAL_KEYS


def perturb_scenario(scenario, assignments, *, strict: bool = True):
    """The scenario with ``assignments`` applied, or None if none applies to its kind of model.

    A key of the other kind of model (``wall.*`` on a non-dimensional
    scenario, ``nondimensional.*`` on a physical one) does not apply: an
    error when ``strict``, else skipped.  A perturbation that applies but
    changes nothing (parameters, initial state, run options) is an error.
    """
    from mbxval.reference import load_scenario
    use = [a for a in assignments if perturbation_applies(a, scenario)]
    skipped = [a for a in assignments if a not in use]
    if skipped and strict:
        kind = "a physical" if scenario.units == "physical" else "a non-dimensional"
        raise ValueError(f"perturbation {skipped[0]}: does not apply to scenario {scenario.name!r}, "
                         f"{kind} model")
    if not use:
        return None
    new = load_scenario(scenario, use)
    same = (new.params == scenario.params and new.run == scenario.run and new.t0 == scenario.t0
            and (new.x0 == scenario.x0).all()
            and (scenario.units != "physical" or new.physical == scenario.physical))
    if same:
        raise ValueError(f"perturbation {', '.join(use)}: changes nothing in scenario {scenario.name!r}")
    return new


@dataclass
class ScenarioOutcome:
    """Everything one scenario's comparison produced (what summary.json and the report show)."""

    scenario: object
    engines: list
    reference: str
    results: dict
    run_errors: dict
    spectra: dict
    spectrum_errors: dict
    pairs: list
    perturbed: dict
    scenarios_run: dict
    lambda1: float | None
    lambda1_source: str
    timings: dict
    crashes: list = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return bool(self.pairs) and not self.crashes and all(p["passed"] for p in self.pair_dicts())

    def pair_dicts(self) -> list[dict]:
        return [p.to_dict() if isinstance(p, PairComparison) else p for p in self.pairs]

    def to_dict(self) -> dict:
        runs = {}
        for name in self.engines:
            if name in self.results:
                r = self.results[name]
                runs[name] = {"status": r.status.name, "message": r.message or r.status.message,
                              "t_final": r.t_final, "samples": int(r.t.size), "impacts": len(r.impacts),
                              "contact_phases": len(r.contacts), "wall_time": r.stats.get("wall_time"),
                              "version": r.provenance.get("version"), "perturbed": self.perturbed.get(name, [])}
            else:
                runs[name] = {"status": "ERROR", "message": self.run_errors.get(name, "did not run"),
                              "perturbed": self.perturbed.get(name, [])}
        spectra = {name: s.to_dict() for name, s in self.spectra.items()}
        spectra.update({name: {"error": e} for name, e in self.spectrum_errors.items()})
        return {"scenario": self.scenario.name, "engines": list(self.engines),
                "reference": self.reference, "time_unit": "non-dimensional (t = alpha1 * tau, Eq. 16)",
                "t0": self.scenario.t0, "t_end": self.scenario.run.t_end, "period": self.scenario.period,
                "lambda1": self.lambda1, "lambda1_source": self.lambda1_source,
                "pairs": self.pair_dicts(), "runs": runs, "spectra": spectra,
                "crashes": list(self.crashes), "timings": self.timings, "passed": self.passed}

    def to_xarray(self):
        """Every pair's checks as an :class:`xarray.Dataset` with dims ``engine`` (the engines
        compared with the reference) and ``check`` (:data:`CHECKS`, with its ``unit``):

        * ``error``, ``tolerance`` (engine, check): what was measured and the tolerance it met
          (nan: not evaluated -- no contact phase in the case, no spectrum asked, the run failed;
          a count's tolerance is 0); ``within``: not over the tolerance; ``evaluated``;
          ``tolerance_kind``: how the tolerance was obtained ('law', 'rule', 'by hand',
          'method', 'unused', or 'count');
        * per engine: ``passed``, ``verdict``, ``horizon`` (the pointwise comparison's end),
          ``t_valid``, ``impacts_matched``, ``reasons`` (one line, '; '-separated);
        * attrs: ``scenario``, ``reference``, ``passed``, ``t0``, ``t_end``, ``period``,
          ``lambda1`` (nan: none), ``lambda1_source``, ``time_unit``.
        """
        import xarray as xr
        pairs = self.pair_dicts()
        num = lambda v: math.nan if v is None else float(v)  # noqa: E731
        err, tol, kind = [], [], []
        for p in pairs:
            errors, tols = _check_values(p)
            derivations = (p.get("derivation") or {}).get("derivations", {})
            err.append([num(errors[c]) for c in CHECKS])
            tol.append([num(tols[c]) for c in CHECKS])
            kind.append([derivations.get(CHECKS[c][0], {}).get("kind", "") if CHECKS[c][0] else "count"
                         for c in CHECKS])
        shape = (len(pairs), len(CHECKS))
        err = np.array(err, float).reshape(shape)
        tol = np.array(tol, float).reshape(shape)
        t_valid = [math.inf if p.get("t_valid") is None else float(p["t_valid"]) for p in pairs]
        ds = xr.Dataset(
            {"error": (("engine", "check"), err),
             "tolerance": (("engine", "check"), tol),
             "within": (("engine", "check"), ~(err > tol)),
             "evaluated": (("engine", "check"), np.isfinite(err)),
             "tolerance_kind": (("engine", "check"), np.array(kind, dtype=object).reshape(shape)),
             "passed": ("engine", np.array([bool(p["passed"]) for p in pairs], bool)),
             "verdict": ("engine", np.array([p.get("verdict") or ("PASS" if p["passed"] else "FAIL")
                                             for p in pairs], dtype=object)),
             "horizon": ("engine", np.array([num(p.get("horizon")) for p in pairs], float)),
             "t_valid": ("engine", np.array(t_valid, float)),
             "impacts_matched": ("engine", np.array([int(p.get("impacts_matched") or 0) for p in pairs], int)),
             "reasons": ("engine", np.array(["; ".join(p.get("reasons", [])) for p in pairs], dtype=object))},
            coords={"engine": [p["engine"] for p in pairs], "check": list(CHECKS),
                    "unit": ("check", [CHECKS[c][1] for c in CHECKS])},
            attrs={"scenario": self.scenario.name, "reference": self.reference, "passed": int(self.passed),
                   "t0": float(self.scenario.t0), "t_end": float(self.scenario.run.t_end),
                   "period": float(self.scenario.period), "lambda1": num(self.lambda1),
                   "lambda1_source": self.lambda1_source,
                   "time_unit": "non-dimensional (t = alpha1 * tau, Eq. 16)"})
        return ds


#: the checks of a pair (:func:`~mbxval.comparisons.analysis.compare.compare_pair`, one per reason
#: it can fail for), as :meth:`ScenarioOutcome.to_xarray` lays them out: check -> (the tolerance
#: it is held to, or None for a count that must be 0; the unit of its error)
CHECKS = {
    "state": ("state_tol", "max |dx| up to the horizon (angles wrapped)"),
    "impact_time": ("impact_time_tol", "max |dt| of a matched impact"),
    "impacts_missed": (None, "count"),
    "impacts_spurious": (None, "count"),
    "contact_duration": ("contact_time_tol", "time covered by one engine's contact phases only"),
    "contact_time": ("contact_time_tol", "max start/end error of a matched contact phase"),
    "contact_force": ("contact_force_tol", "wall impulse error relative to the reference's"),
    "contact_phases_missed": (None, "count"),
    "contact_phases_spurious": (None, "count"),
    "spectrum": ("spectrum_sigma", "largest exponent difference in combined error bars (sigma)"),
}


def _check_values(p: dict) -> tuple[dict, dict]:
    """({check: error}, {check: tolerance}) of one pair entry of the JSON (None: not evaluated)."""
    tols = p.get("tolerances") or {}
    phases = p.get("contact_phases")
    ok = tols != {}  # a pair that could not be compared has neither
    c = phases or {}
    errors = {"state": p.get("max_state_error"), "impact_time": p.get("max_impact_time_error"),
              "impacts_missed": p.get("impacts_missed") if ok else None,
              "impacts_spurious": p.get("impacts_spurious") if ok else None,
              "contact_duration": p.get("contact_mismatch") if phases is not None else None,
              "contact_time": c.get("max_time_error"), "contact_force": c.get("max_force_error"),
              "contact_phases_missed": c.get("missed"), "contact_phases_spurious": c.get("spurious"),
              "spectrum": p.get("spectrum_max_sigma")}
    limits = {name: (tols.get(field) if field else 0) if ok else None for name, (field, _) in CHECKS.items()}
    return errors, limits


def _failed_pair(engine: str, reference: str, reason: str) -> dict:
    return {"engine": engine, "reference": reference, "max_state_error": None, "horizon": None,
            "impacts_matched": 0, "impacts_missed": 0, "impacts_spurious": 0,
            "max_impact_time_error": None, "spectrum_max_sigma": None, "passed": False,
            "reasons": [reason]}


@dataclass
class Plan:
    """The jobs of one scenario's comparison and what :meth:`assemble` needs afterwards; the
    pairs' tolerances are derived (:meth:`derive`) once the calibration holds their laws."""

    scenario: object
    engines: list
    jobs: list
    reference: str
    lambda1: float | None
    perturbed: dict
    scenarios_run: dict
    label: str
    expect: dict = field(default_factory=dict)
    sets: tuple = ()
    tolerances: Tolerances = field(default_factory=Tolerances)
    by_hand: dict = field(default_factory=dict)
    engine_options: dict = field(default_factory=dict)
    lambda1_mode: object = "auto"
    derived: dict | None = None

    def entries(self) -> list:
        """The calibration entries the derivation needs (:mod:`.calibrate`)."""
        from .calibrate import entries_of_pairs
        return entries_of_pairs(self.scenario, self.sets, [e for e in self.engines if e != self.reference],
                                self.reference, self.engine_options,
                                lambda1="none" if self.lambda1_mode is None else self.lambda1_mode)

    def derive(self, calibration: Calibration) -> Plan:
        """Derive every pair's tolerances from ``calibration`` (which must hold their laws)."""
        self.derived = derive_pairs(self.scenario, self.engines, reference=self.reference, sets=self.sets,
                                    calibration=calibration, tolerances=self.tolerances,
                                    by_hand=self.by_hand, engine_options=self.engine_options)
        return self

    def assemble(self, outcomes: dict, wall: float = float("nan")) -> ScenarioOutcome:
        if self.derived is None:
            raise RuntimeError(f"plan {self.label}: assembled before its tolerances were derived")
        return assemble(self.scenario, self.engines, self.jobs, outcomes, expect=self.expect,
                        reference=self.reference, derived=self.derived, lambda1=self.lambda1,
                        perturbed=self.perturbed, scenarios_run=self.scenarios_run, wall=wall)


def _sides(scenario, engines, engine_options: dict) -> dict:
    """Every engine built here (cheap: no run) for its error law and contact duration; a bad
    option is bad input before any work."""
    from mbxval.engines import make_engine
    return {name: Side.of(make_engine(name, scenario, **engine_options.get(name, {}))) for name in engines}


def derive_pairs(scenario, engines, *, reference: str = "reference", sets=(), calibration: Calibration,
                 tolerances: Tolerances | None = None, by_hand: dict | None = None,
                 engine_options: dict | None = None) -> dict:
    """{engine: :class:`~mbxval.comparisons.analysis.derivation.DerivedTolerances`} of every engine
    against ``reference`` on ``scenario`` with its ``sets`` (the one derivation every command uses)."""
    engines = [reference] + [e for e in dict.fromkeys(engines) if e != reference]
    sides = _sides(scenario, engines, engine_options or {})
    case = case_key(scenario.name, sets)
    out = {}
    for name in engines:
        if name != reference:
            try:
                out[name] = derive(case, sides[name], sides[reference], calibration, base=tolerances,
                                   by_hand=by_hand)
            except Underivable as exc:  # the pair fails with the reason; the others are judged
                out[name] = exc
    return out


def calibrated(calibration: Calibration | None, entries, *, workers=None, progress=True,
               timeout=None) -> Calibration:
    """``calibration`` (default: the committed one) with what ``entries`` need and it lacks measured
    now (:func:`.calibrate.calibrate`; a notice on stderr says what)."""
    import sys

    from ..analysis.calibration import load_calibration
    from .calibrate import calibrate, missing_entries
    cal = calibration if calibration is not None else load_calibration()
    missing = missing_entries(entries, cal)
    if missing:
        names = sorted({f"{e.engine} on {e.case}" for e in missing})
        if progress:
            print(f"mbxval: calibrating {len(names)} error law(s) the calibration {cal.path} lacks: "
                  + "; ".join(names[:4]) + (" ..." if len(names) > 4 else ""), file=sys.stderr)
        local = Calibration(data={"format": cal.data.get("format", 1), "cases": {}}, path="(measured now)")
        for e in missing:
            known = cal.cases.get(e.case)
            if known is not None and known.get("digest") == e.digest and e.case not in local.cases:
                # the same scenario: keep the committed facts and floor of the case
                local.cases[e.case] = {k: v for k, v in known.items() if k != "engines"}
        calibrate(missing, workers=workers, progress=progress, timeout=timeout, calibration=local)
        stale = {e.case for e in missing if cal.cases.get(e.case, {}).get("digest") not in (None, e.digest)}
        merged = Calibration(data={**cal.data, "cases": {k: dict(v) for k, v in cal.cases.items()
                                                         if k not in stale}},
                             path=f"{cal.path} + measured now")
        merged.merge(local)
        cal = merged
    return cal


def plan_scenario(scenario, engines, *, reference: str = "reference", calibration: Calibration | None = None,
                  sets=(), tolerances: Tolerances | None = None, by_hand: dict | None = None,
                  perturb: dict | None = None, strict_perturb: bool = True, spectra=False,
                  spectrum_options: dict | None = None, spectrum_perturbation: dict | None = None,
                  lambda1: float | str | None = "auto",
                  engine_options: dict | None = None, timeout: float | None = None,
                  label: str | None = None, expect: dict | None = None) -> Plan:
    """The jobs comparing ``engines`` with ``reference`` on ``scenario`` (see :func:`run_scenario`);
    with ``calibration`` (which must hold their laws on the case) every pair's tolerances are
    derived too, else later by :meth:`Plan.derive`."""
    tolerances = tolerances or Tolerances()
    engines = [reference] + [e for e in dict.fromkeys(engines) if e != reference]
    label = label or scenario.name
    perturb = perturb or {}
    engine_options = engine_options or {}
    sc_for, perturbed = {}, {}
    for name in engines:
        new = perturb_scenario(scenario, perturb[name], strict=strict_perturb) if name in perturb else None
        sc_for[name] = new or scenario
        if new is not None:
            perturbed[name] = [a for a in perturb[name] if perturbation_applies(a, scenario)]
    from mbxval.engines import get_engine, spectrum_method

    def method(name):
        try:
            return spectrum_method(get_engine(name).capabilities)
        except ImportError:
            return None
    sp_opts = {"t_transient": scenario.lyapunov.t_transient, "t_end": scenario.lyapunov.t_end,
               **(spectrum_options or {})}
    with_spectra = set(engines) if spectra is True else set(spectra or ())
    unknown = sorted(with_spectra - set(engines))
    if unknown:
        raise ValueError(f"spectra: {unknown[0]!r} is not one of the engines compared ({', '.join(engines)})")
    jobs = []
    for name in engines:
        jobs.append(Job(f"{label}|simulate|{name}", name, sc_for[name].data, engine_options.get(name, {}),
                        timeout=timeout))
        if name in with_spectra:
            opts = {**sp_opts, **((spectrum_perturbation or {}) if method(name) == "perturbation" else {})}
            jobs.append(Job(f"{label}|spectrum|{name}", name, sc_for[name].data, engine_options.get(name, {}),
                            kind="spectrum", spectrum_options=opts, timeout=timeout))
    lambda1_mode = lambda1
    if lambda1 == "auto":
        if method(reference) is not None:
            jobs.append(Job(f"{label}|lambda1|{reference}", reference, sc_for[reference].data,
                            engine_options.get(reference, {}), kind="lambda1", timeout=timeout,
                            spectrum_options={"t_transient": scenario.t0, "t_end": scenario.run.t_end}))
        lambda1 = None
    elif lambda1 is not None and not isinstance(lambda1, (int, float)):
        raise ValueError(f"lambda1: expected a number, 'auto' or none, got {lambda1!r}")
    plan = Plan(scenario=scenario, engines=engines, jobs=jobs, reference=reference, lambda1=lambda1,
                perturbed=perturbed, scenarios_run=sc_for, label=label, expect=dict(expect or {}),
                sets=tuple(sets), tolerances=tolerances, by_hand=dict(by_hand or {}),
                engine_options=engine_options, lambda1_mode=lambda1_mode)
    return plan.derive(calibration) if calibration is not None else plan


def run_scenario(scenario, engines, *, workers: int | None = None, progress=True,
                 calibration: Calibration | None = None, sets=(), **kwargs) -> ScenarioOutcome:
    """Run ``scenario`` on ``engines`` (the reference first) and compare each with the reference.

    calibration: the error laws' constants (default: the committed calibration; what it lacks
    for these engines on this case is measured first, :func:`calibrated`); sets: the
    ``--set`` changes ``scenario`` was made with (part of the case's key).
    Keyword arguments of :func:`plan_scenario`: reference; tolerances (the method's
    parameters; the accuracy tolerances are derived); by_hand ({tolerance: (value, why)});
    perturb ({engine: [KEY=VALUE, ...]} scenario changes for that engine
    only, :func:`perturb_scenario`); spectra (True or a list of engines: also
    compute those engines' Lyapunov spectra, by the method their capabilities
    allow (:func:`spectrum_method`), with ``spectrum_options`` -- default the
    scenario's [lyapunov] times -- updated by ``spectrum_perturbation`` for
    engines using the (seven times dearer) perturbation method); lambda1 (a
    number, None for no horizon, or "auto": the reference's finite-time
    exponent along the run); engine_options ({engine: options}); timeout
    (wall-clock limit [s] per engine run, in worker processes); label.
    workers: processes (1: this process); progress: a progress bar on stderr.
    """
    for assignments in (kwargs.get("perturb") or {}).values():  # bad input before any work
        perturb_scenario(scenario, assignments, strict=kwargs.get("strict_perturb", True))
    plan = plan_scenario(scenario, engines, sets=sets, **kwargs)
    plan.derive(calibrated(calibration, plan.entries(), workers=workers, progress=progress,
                           timeout=kwargs.get("timeout")))
    start = time.perf_counter()
    outcomes = run_jobs(plan.jobs, workers=workers, progress=progress or None,
                        desc=f"compare {plan.label}")
    return plan.assemble(outcomes, wall=time.perf_counter() - start)


def compare(scenario, engines=None, reference: str = "reference", options: dict | None = None, *,
            sets=(), profile: str = "ci", spectra=False, lambda1="auto", tolerances: dict | None = None,
            perturb: dict | None = None, calibration: Calibration | None = None, workers: int | None = None,
            progress=True, timeout: float | None = None) -> ScenarioOutcome:
    """``mbxval compare`` as a function: ``engines`` against ``reference`` on ``scenario`` at derived
    tolerances -> :class:`ScenarioOutcome` (``.passed``, ``.pairs``, ``.results``, ``.to_xarray()``).

    scenario: a :class:`~mbxval.reference.Scenario`, a built-in name or a TOML path, with ``sets``
    (``--set`` strings, ``["run.t_end=10"]``) applied.  A scenario edited before (``load_scenario(name,
    sets)``) is recognised by its content in the calibration (its case's sets are then found);
    an uncalibrated one is calibrated first, which takes a few extra runs per engine.
    engines: names, or built engines (:func:`mbxval.engines.make_engine`: their options are used);
    default every engine available here.  options: {engine: {key: value}} on top of ``profile``'s
    (default ``ci``: also the comparison method's parameters and the timeout per run).
    tolerances: {key: value} set by hand instead of derived (``--tol``).  spectra, lambda1,
    perturb, timeout: as :func:`run_scenario` (``--spectra``, ``--lambda1``, ...); calibration:
    default the committed one.  workers: processes, default one per core (started by spawn: a
    script, unlike a notebook, needs the ``if __name__ == "__main__":`` guard); 1: in this
    process.  progress: progress bars, and a notice of what is calibrated first, on stderr.
    """
    from mbxval.engines import Engine, available_engines
    from mbxval.reference import Scenario, load_scenario

    from ..analysis.calibration import load_calibration
    from .calibrate import scenario_digest
    from .profiles import load_profile
    sets = [sets] if isinstance(sets, str) else list(sets)
    if isinstance(scenario, Scenario):
        _require_consistent(scenario)
    scenario = load_scenario(scenario, sets)
    prof = load_profile(profile)
    calibration = calibration if calibration is not None else load_calibration()
    if not sets:  # an edited scenario: the calibrated case with the same content, if any
        digest = scenario_digest(scenario)
        sets = next((list(case.get("set", [])) for case in calibration.cases.values()
                     if case.get("scenario") == scenario.name and case.get("digest") == digest), [])
    merged = {e: dict(o) for e, o in prof.options.items()}
    names = []
    for e in (available_engines() if engines is None else [engines] if isinstance(engines, str | Engine)
              else engines):
        if isinstance(e, Engine):
            merged.setdefault(e.name, {}).update(e.options)
            e = e.name
        names.append(e)
    for e, o in (options or {}).items():
        merged.setdefault(e, {}).update(o)
    by_hand = {k: (float(v), "set by hand (compare(tolerances=...))") for k, v in (tolerances or {}).items()}
    prof.tolerances.updated({k: v for k, (v, _) in by_hand.items()}, where="tolerances")
    return run_scenario(scenario, names, reference=reference,
                        calibration=calibration, sets=sets, tolerances=prof.tolerances, by_hand=by_hand,
                        engine_options=merged, perturb=perturb, spectra=spectra, lambda1=lambda1,
                        workers=workers, progress=progress, timeout=timeout or prof.timeout)


def _require_consistent(scenario) -> None:
    """The engines run in worker processes from the scenario's TOML data: a scenario whose data
    no longer says what it holds (fields replaced behind it) would run another problem there.
    Equal up to the rounding of a time or rate written in the file's units (seconds for a
    physical scenario) and read back: 4 ulp."""
    import dataclasses

    import numpy as np

    from mbxval.reference import load_scenario
    again = load_scenario(scenario.data)
    ulps = 4 * np.finfo(float).eps

    def close(a, b) -> bool:
        a, b = dataclasses.astuple(a), dataclasses.astuple(b)
        return all(x == y if not isinstance(x, float) else abs(x - y) <= ulps * max(abs(x), abs(y))
                   for x, y in zip(a, b))
    same = (again.params == scenario.params and close(again.run, scenario.run)
            and close(again.lyapunov, scenario.lyapunov)
            and abs(again.t0 - scenario.t0) <= ulps * max(1.0, abs(scenario.t0))
            and bool(np.allclose(again.x0, scenario.x0, rtol=ulps, atol=0.0)))
    if not same:
        raise ValueError(f"scenario {scenario.name!r}: its fields differ from its data (edited with "
                         "with_run or with_initial?); edit it with load_scenario(scenario, ['run.t_end=...', "
                         "'initial.psi=[...]']) so that every engine runs the same problem")


def assemble(scenario, engines, jobs, outcomes, *, expect=None, reference, derived: dict,
             lambda1, perturbed, scenarios_run, wall) -> ScenarioOutcome:
    """Turn finished jobs into a :class:`ScenarioOutcome` (the comparisons run here)."""
    results, run_errors, spectra, spectrum_errors, timings = {}, {}, {}, {}, {"total": wall}
    finite_time, crashes = {}, []
    for job in jobs:
        res = outcomes[job.key]
        timings[f"{job.kind} {job.engine}"] = res["wall"]
        if not res["ok"] and res.get("kind") == "crash":
            crashes.append({"engine": job.engine, "job": job.kind, "error": res["error"],
                            "detail": res.get("detail", "")})
        target = {"simulate": (results, run_errors), "spectrum": (spectra, spectrum_errors),
                  "lambda1": (finite_time, finite_time)}[job.kind]
        if res["ok"]:
            target[0][job.engine] = res["value"]
        else:
            target[1][job.engine] = res["error"]
    source = "given" if lambda1 is not None else "unknown"
    growth = None
    if lambda1 is None and isinstance(finite_time.get(reference), Spectrum):
        lambda1 = float(finite_time[reference].exponents[0])
        growth = finite_time[reference].growth
        source = "finite-time exponent of the reference over the run"
    elif lambda1 is None and reference in spectra:
        lambda1, source = float(spectra[reference].exponents[0]), "reference spectrum"
    elif lambda1 is None and reference in finite_time:
        source = f"unknown (finite-time exponent failed: {finite_time[reference]})"
    if lambda1 is not None and not math.isfinite(lambda1):
        lambda1, source = None, f"unknown (the reference's exponent is {lambda1})"
    pairs = []
    ref = results.get(reference)
    any_spectra = any(j.kind == "spectrum" for j in jobs)
    for name in engines:
        if name == reference:
            continue
        if ref is None:
            pairs.append(_failed_pair(name, reference, f"reference failed: {run_errors.get(reference)}"))
            continue
        if name not in results:
            pairs.append(_failed_pair(name, reference, f"{name} failed: {run_errors.get(name)}"))
            continue
        d: DerivedTolerances = derived[name]
        if isinstance(d, Exception):
            pairs.append(_failed_pair(name, reference, f"tolerances not derived: {d}"))
            continue
        sp = (spectra.get(reference), spectra.get(name)) if any_spectra else None
        pair = compare_pair(ref, results[name], scenario, d.tolerances, lambda1=lambda1, lambda1_source=source,
                            growth=growth, spectra=sp, t_valid=d.t_valid)
        pair.derivation = d
        if not pair.passed and d.unreproduced:
            pair.reasons[:0] = list(d.unreproduced.values())
        if any_spectra and pair.spectrum is None:
            missing = {k: v for k, v in spectrum_errors.items() if k in (reference, name)}
            # an engine without any spectrum method is not a failure of the comparison
            if any("declares no spectrum method" not in v for v in missing.values()):
                pair.reasons.append("spectrum failed: " + "; ".join(f"{k}: {v}" for k, v in missing.items()))
                pair.passed = False
        apply_expectation(pair, (expect or {}).get(name))
        pairs.append(pair)
    if not pairs:
        if ref is None:
            pairs.append(_failed_pair(reference, reference, f"reference failed: {run_errors.get(reference)}"))
        elif not ref.status.ok:
            pairs.append(_failed_pair(reference, reference, f"reference run ended early: {ref.message}"))
    return ScenarioOutcome(scenario=scenario, engines=engines, reference=reference, results=results,
                           run_errors=run_errors, spectra=spectra, spectrum_errors=spectrum_errors,
                           pairs=pairs, perturbed=perturbed, scenarios_run=scenarios_run,
                           lambda1=lambda1, lambda1_source=source, timings=timings, crashes=crashes)


def save_outcome(folder, outcome: ScenarioOutcome, summary: dict, *, prefix: str = "") -> None:
    """The scenario(s) as run, one JSON + NPZ per engine, and ``summary.json`` into ``folder``."""
    scen = {f"{prefix}scenario": outcome.scenario}
    for name, sc in outcome.scenarios_run.items():
        if sc is not outcome.scenario:
            scen[f"{prefix}scenario.{name}"] = sc
    save_run(folder, summary, scenarios=scen,
             results={f"{prefix}{name}": r for name, r in outcome.results.items()})


def format_pair(p: dict, name: str | None = None, width: int = 17) -> str:
    """One human-readable line for a pair entry of the JSON (``name``: label, default the engine)."""
    def num(v, fmt=".2e"):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)
    head = p.get("verdict") or ("PASS" if p["passed"] else "FAIL")
    head = {"KNOWN LIMITATION": "KNOWN", "EXPECTED DIVERGENCE": "DIVERGES"}.get(head, head)
    parts = [f"{head:<4}  {name or p['engine']:<{width}}", f"max|Δx| {num(p['max_state_error'])}"]
    if p.get("horizon") is not None and p.get("chaotic"):
        parts.append(f"horizon t={p['horizon']:.4g}")
    parts.append(f"impacts {p['impacts_matched']} matched, {p['impacts_missed']} missed, "
                 f"{p['impacts_spurious']} spurious, max|Δt| {num(p['max_impact_time_error'])}")
    if p.get("spectrum_max_sigma") is not None:
        parts.append(f"spectrum {p['spectrum_max_sigma']:.2f}σ")
    line = "  ".join(parts)
    finding = p.get("finding")
    if finding:
        measured = finding.get("measured")
        rate = f" (measured {measured['rate']:.3g} ± {measured['rate_stderr']:.2g} per unit time)" if measured else ""
        line += f"\n      as stated: {finding['reason']}{rate}"
    if not p["passed"]:
        line += "\n      " + "\n      ".join(p.get("reasons", []))
    return line
