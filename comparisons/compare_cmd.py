"""Run one scenario on several engines and compare each engine with the reference.

  mbxval compare SCENARIO [--engines a,b,c] [--json] [--out DIR] [--set KEY=VALUE]
                 [--spectra] [--lambda1 L] [--tol KEY=VALUE] [--perturb ENGINE:KEY=VALUE]

The engines run in parallel processes (progress on stderr).  Each engine is
compared with the reference (`--reference`, default "reference") on the
common output grid in non-dimensional time: the state error up to the
predictability horizon (the whole run unless the largest exponent λ1 is
positive; by default λ1 is the reference's finite-time exponent along this
very run, `--lambda1 L` gives it, `--lambda1 none` compares the whole run),
the impact sequences matched by constraint and time, the attractor statistics
beyond the horizon, and with --spectra the Lyapunov spectra (the scenario's
[lyapunov] window) in combined error bars.  The tolerances are those of a check
profile (--profile, default ci: comparisons/profiles/ci.toml, with its overrides for
engines declaring e.g. a penalty wall), changed by --tol; see mbxval.comparisons.compare
for their definitions.

--perturb ENGINE:KEY=VALUE gives that engine a modified scenario (same keys
as --set, e.g. `--perturb pinocchio:wall.restitution=0.9` or
`--perturb exudyn-minimal:nondimensional.e=0.9`): a deliberate fault, to see
the comparison catch it.  The results (summary.json, scenario TOML, one
JSON + NPZ per engine) go to --out, default results/compare/SCENARIO-STAMP/.
Exit status: 0 if every pair passed, 1 if one failed, 2 on bad input.
"""
from __future__ import annotations

import math
import multiprocessing
import multiprocessing.connection as mpc
import os
import sys
import time
import traceback
from dataclasses import dataclass, field

from ._common import add_scenario_argument, dump_json, scenario_from_args
from .compare import PairComparison, Spectrum, Tolerances, as_spectrum, compare_pair

__all__ = ["Job", "run_jobs", "parse_perturbations", "perturb_scenario", "ScenarioOutcome", "Plan",
           "plan_scenario", "run_scenario", "assemble", "save_outcome", "format_pair", "stderr_progress", "tolerances_for", "parse_tolerance_args", "add_arguments", "run"]

#: first key segments that only a physical / only a non-dimensional scenario has
_PHYSICAL_KEYS = {"rods", "gravity", "joint_damping", "forcing", "wall"}
_NONDIM_KEYS = {"nondimensional"}


# ------------------------------------------------------------ perturbations --

def parse_perturbations(specs) -> dict[str, list[str]]:
    """``["ENGINE:KEY=VALUE", ...]`` -> {engine: [KEY=VALUE, ...]} (engine names checked)."""
    from mbxval.engines import ENGINES
    out: dict[str, list[str]] = {}
    for spec in specs or ():
        engine, sep, assignment = str(spec).partition(":")
        if not sep or "=" not in assignment or not engine:
            raise ValueError(f"--perturb {spec!r}: expected ENGINE:KEY=VALUE, "
                             "e.g. pinocchio:wall.restitution=0.9")
        if engine not in ENGINES:
            raise ValueError(f"--perturb {spec!r}: unknown engine {engine!r} "
                             f"(known: {', '.join(ENGINES)})")
        out.setdefault(engine, []).append(assignment.strip())
    return out


def _applies(assignment: str, scenario) -> bool:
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
    use = [a for a in assignments if _applies(a, scenario)]
    skipped = [a for a in assignments if a not in use]
    if skipped and strict:
        kind = "a physical" if scenario.units == "physical" else "a non-dimensional"
        raise ValueError(f"--perturb {skipped[0]}: does not apply to scenario {scenario.name!r}, "
                         f"{kind} model")
    if not use:
        return None
    new = load_scenario(scenario, use)
    same = (new.params == scenario.params and new.run == scenario.run and new.t0 == scenario.t0
            and (new.x0 == scenario.x0).all()
            and (scenario.units != "physical" or new.physical == scenario.physical))
    if same:
        raise ValueError(f"--perturb {', '.join(use)}: changes nothing in scenario {scenario.name!r}")
    return new


# --------------------------------------------------------------------- jobs --

@dataclass
class Job:
    """One engine run: ``kind`` 'simulate' (-> Result), 'spectrum' or 'lambda1' (-> Spectrum).

    'lambda1' is the finite-time spectrum along the scenario's own run
    (t_transient = t0, t_end = the run's end): the growth rate that sets
    this run's predictability horizon.
    """

    key: str
    engine: str
    scenario_data: dict
    options: dict = field(default_factory=dict)
    kind: str = "simulate"
    spectrum_options: dict = field(default_factory=dict)
    timeout: float | None = None


def spectrum_method(caps) -> str | None:
    """The spectrum method an engine's capabilities allow: 'variational' first, else 'perturbation'."""
    if "variational" in caps.spectra:
        return "variational"
    if "perturbation" in caps.spectra and caps.restart:
        return "perturbation"
    return None


def _spectrum(engine, options: dict) -> Spectrum:
    """An engine's Lyapunov spectrum by the best method its capabilities declare."""
    method = spectrum_method(engine.capabilities)
    if method == "variational":
        return as_spectrum(engine.lyapunov(**options), engine.name, "variational")
    if method == "perturbation":
        from mbxval.comparisons.spectrum import perturbation_spectrum
        return as_spectrum(perturbation_spectrum(engine, **options), engine.name, "perturbation")
    raise NotImplementedError(f"{engine.name}: declares no spectrum method")


def _execute(job: Job) -> dict:
    """Run a job (in a worker process); never raises: failures come back as text."""
    start = time.perf_counter()
    try:
        from mbxval.engines import make_engine
        from mbxval.reference import load_scenario
        sc = load_scenario(job.scenario_data)
        engine = make_engine(job.engine, sc, **job.options)
        if job.kind == "simulate":
            value = engine.simulate()
        else:
            value = _spectrum(engine, job.spectrum_options)
        return {"key": job.key, "ok": True, "value": value, "wall": time.perf_counter() - start}
    except Exception as exc:  # an engine that cannot be built, or fails: reported, not fatal
        detail = traceback.format_exc(limit=3) if not isinstance(exc, (ValueError, RuntimeError,
                                                                       NotImplementedError)) else ""
        return {"key": job.key, "ok": False, "error": f"{type(exc).__name__}: {exc}",
                "detail": detail, "wall": time.perf_counter() - start}


def _worker_main(conn):
    """A worker process: run jobs received on ``conn`` until it closes."""
    while True:
        try:
            job = conn.recv()
        except (EOFError, KeyboardInterrupt):
            return
        if job is None:
            return
        conn.send(_execute(job))


class _Worker:
    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.job, self.started = None, 0.0

    def submit(self, job: Job):
        self.job, self.started = job, time.monotonic()
        self.conn.send(job)

    def stop(self, kill: bool = False):
        try:
            if kill:
                self.proc.kill()
            else:
                self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(timeout=None if kill else 5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def run_jobs(jobs: list[Job], *, workers: int | None = None, progress=None) -> dict[str, dict]:
    """Run ``jobs`` and return {key: outcome of :func:`_execute`}.

    workers > 1: in that many worker processes (started with ``spawn``, so
    they begin clean instead of forking a parent that holds engine
    libraries), each job in the first free one; a job running longer than
    its ``timeout`` [s] has its worker killed (and replaced) and comes back as
    a failure.  workers = 1: in this process, one after another, without
    timeouts.  progress(done, total, outcome) is called here as each job ends.
    """
    out: dict[str, dict] = {}
    n = min(len(jobs), workers or os.cpu_count() or 1)
    if n <= 1:
        for job in jobs:
            out[job.key] = _execute(job)
            if progress:
                progress(len(out), len(jobs), out[job.key])
        return out
    ctx = multiprocessing.get_context("spawn")
    pending = list(jobs)
    pool = [_Worker(ctx) for _ in range(n)]

    def finish(res):
        out[res["key"]] = res
        if progress:
            progress(len(out), len(jobs), res)
    try:
        while len(out) < len(jobs):
            for w in pool:
                if w.job is None and pending:
                    w.submit(pending.pop(0))
            busy = [w for w in pool if w.job is not None]
            limits = [w.started + w.job.timeout - time.monotonic() for w in busy if w.job.timeout]
            wait = max(0.0, min(limits)) if limits else None
            ready = mpc.wait([w.conn for w in busy], timeout=wait)
            for i, w in enumerate(pool):
                if w.job is None:
                    continue
                job = w.job
                if w.conn in ready:
                    try:
                        finish(w.conn.recv())
                        w.job = None
                        continue
                    except (EOFError, OSError):
                        reason = f"the worker process died (exit code {w.proc.exitcode})"
                elif job.timeout and time.monotonic() - w.started > job.timeout:
                    reason = f"timed out after {job.timeout:g} s"
                else:
                    continue
                w.stop(kill=True)
                finish({"key": job.key, "ok": False, "error": f"{job.engine}: {reason}", "detail": "",
                        "wall": time.monotonic() - w.started})
                pool[i] = _Worker(ctx)
    finally:
        for w in pool:
            w.stop(kill=w.job is not None)
    return out


# -------------------------------------------------------------- tolerances --

def _matches(caps, when: dict, where: str) -> bool:
    for key, want in when.items():
        if not hasattr(caps, key):
            raise ValueError(f"{where}.when.{key}: not a capability (known: "
                             f"{', '.join(caps.to_dict())})")
        have = getattr(caps, key)
        wants = want if isinstance(want, list) else [want]
        values = have if isinstance(have, tuple) else (have,)
        if not any(w in values for w in wants):
            return False
    return True


def tolerances_for(engine: str, base: Tolerances, overrides: list | None) -> Tolerances:
    """``base`` with every matching override applied, in order.

    overrides: ``[{"when": {capability: value}, "tolerances": {key: value}}]``;
    an override matches when each named capability of the engine (see
    :class:`~mbxval.engines.Capabilities`) equals the value or, for a tuple
    capability such as ``contact`` or ``integrators``, contains it (a list of
    values: any of them).  Tolerances follow what an engine declares (a
    penalty wall has finite contact durations, a second-order integrator has
    larger truncation errors), never its name.
    """
    if not overrides:
        return base
    from mbxval.engines import get_engine
    try:
        caps = get_engine(engine).capabilities
    except ImportError:
        return base
    tol = base
    for k, ov in enumerate(overrides):
        where = f"override[{k}]"
        if _matches(caps, ov.get("when", {}), where):
            tol = tol.updated(ov.get("tolerances"), where=f"{where}.tolerances")
    return tol


def parse_lambda1(text):
    """--lambda1: a number, 'auto' or 'none' (-> float | 'auto' | None)."""
    t = str(text).strip().lower()
    if t in ("auto", "none"):
        return None if t == "none" else "auto"
    try:
        return float(t)
    except ValueError:
        raise ValueError(f"--lambda1: expected a number, auto or none, got {text!r}") from None


def parse_tolerance_args(items) -> dict:
    """``["KEY=VALUE", ...]`` -> {key: float}."""
    out = {}
    for item in items or ():
        key, sep, value = str(item).partition("=")
        if not sep:
            raise ValueError(f"--tol {item!r}: expected KEY=VALUE (keys: {', '.join(Tolerances.keys())})")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--tol {key.strip()}: expected a number, got {value!r}") from None
    return out


# ------------------------------------------------------------------ driver --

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

    @property
    def passed(self) -> bool:
        return bool(self.pairs) and all(p["passed"] for p in self.pair_dicts())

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
                "timings": self.timings, "passed": self.passed}


def _failed_pair(engine: str, reference: str, reason: str) -> dict:
    return {"engine": engine, "reference": reference, "max_state_error": None, "horizon": None,
            "impacts_matched": 0, "impacts_missed": 0, "impacts_spurious": 0,
            "max_impact_time_error": None, "spectrum_max_sigma": None, "passed": False,
            "reasons": [reason]}


@dataclass
class Plan:
    """The jobs of one scenario's comparison and what :meth:`assemble` needs afterwards."""

    scenario: object
    engines: list
    jobs: list
    reference: str
    tolerances: Tolerances
    overrides: list | None
    lambda1: float | None
    perturbed: dict
    scenarios_run: dict
    label: str

    def assemble(self, outcomes: dict, wall: float = float("nan")) -> "ScenarioOutcome":
        return assemble(self.scenario, self.engines, self.jobs, outcomes, reference=self.reference,
                        tolerances=self.tolerances, overrides=self.overrides, lambda1=self.lambda1,
                        perturbed=self.perturbed, scenarios_run=self.scenarios_run, wall=wall)


def plan_scenario(scenario, engines, *, reference: str = "reference",
                  tolerances: Tolerances | None = None, overrides: list | None = None,
                  perturb: dict | None = None, strict_perturb: bool = True, spectra=False,
                  spectrum_options: dict | None = None, spectrum_perturbation: dict | None = None,
                  lambda1: float | str | None = "auto",
                  engine_options: dict | None = None, timeout: float | None = None,
                  label: str | None = None) -> Plan:
    """The jobs comparing ``engines`` with ``reference`` on ``scenario`` (see :func:`run_scenario`)."""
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
            perturbed[name] = [a for a in perturb[name] if _applies(a, scenario)]
    from mbxval.engines import get_engine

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
    if lambda1 == "auto":
        if method(reference) is not None:
            jobs.append(Job(f"{label}|lambda1|{reference}", reference, sc_for[reference].data,
                            engine_options.get(reference, {}), kind="lambda1", timeout=timeout,
                            spectrum_options={"t_transient": scenario.t0, "t_end": scenario.run.t_end}))
        lambda1 = None
    elif lambda1 is not None and not isinstance(lambda1, (int, float)):
        raise ValueError(f"lambda1: expected a number, 'auto' or none, got {lambda1!r}")
    return Plan(scenario=scenario, engines=engines, jobs=jobs, reference=reference, tolerances=tolerances,
                overrides=overrides, lambda1=lambda1, perturbed=perturbed, scenarios_run=sc_for, label=label)


def run_scenario(scenario, engines, *, workers: int | None = None, progress=True,
                 **kwargs) -> "ScenarioOutcome":
    """Run ``scenario`` on ``engines`` (the reference first) and compare each with the reference.

    Keyword arguments of :func:`plan_scenario`: reference; tolerances;
    overrides (capability-matched tolerance changes, :func:`tolerances_for`);
    perturb ({engine: [KEY=VALUE, ...]} scenario changes for that engine
    only, :func:`perturb_scenario`); spectra (True or a list of engines: also
    compute those engines' Lyapunov spectra, by the method their capabilities
    allow (:func:`spectrum_method`), with ``spectrum_options`` -- default the
    scenario's [lyapunov] times -- updated by ``spectrum_perturbation`` for
    engines using the (seven times dearer) perturbation method); lambda1 (a
    number, None for no horizon, or "auto": the reference's finite-time
    exponent along the run); engine_options ({engine: options}); timeout
    (wall-clock limit [s] per engine run, in worker processes); label.
    workers: processes (1: this process); progress: lines on stderr.
    """
    plan = plan_scenario(scenario, engines, **kwargs)
    start = time.perf_counter()
    outcomes = run_jobs(plan.jobs, workers=workers,
                        progress=stderr_progress(plan.label) if progress else None)
    return plan.assemble(outcomes, wall=time.perf_counter() - start)


def stderr_progress(label: str):
    """A progress callback writing one line per finished job to stderr."""
    def report(done, total, res):
        where, kind, engine = res["key"].split("|")
        what = {"simulate": "run", "spectrum": "spectrum", "lambda1": "finite-time λ1"}[kind]
        if res["ok"]:
            value = res["value"]
            detail = (f"{len(value.impacts)} impacts, status {value.status.name}"
                      if kind == "simulate" else f"λ1 = {value.exponents[0]:.4g}")
        else:
            detail = f"FAILED: {res['error']}"
        tag = label if where == label else f"{label} {where}"
        print(f"[{tag}] {done}/{total} {engine} {what}: {detail} ({res['wall']:.1f} s)",
              file=sys.stderr, flush=True)
    return report


def assemble(scenario, engines, jobs, outcomes, *, reference, tolerances, overrides,
             lambda1, perturbed, scenarios_run, wall) -> ScenarioOutcome:
    """Turn finished jobs into a :class:`ScenarioOutcome` (the comparisons run here)."""
    results, run_errors, spectra, spectrum_errors, timings = {}, {}, {}, {}, {"total": wall}
    finite_time = {}
    for job in jobs:
        res = outcomes[job.key]
        timings[f"{job.kind} {job.engine}"] = res["wall"]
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
        tol = tolerances_for(name, tolerances, overrides)
        sp = (spectra.get(reference), spectra.get(name)) if any_spectra else None
        pair = compare_pair(ref, results[name], scenario, tol, lambda1=lambda1, lambda1_source=source,
                            growth=growth, spectra=sp)
        if any_spectra and pair.spectrum is None:
            missing = {k: v for k, v in spectrum_errors.items() if k in (reference, name)}
            # an engine without any spectrum method is not a failure of the comparison
            if any("declares no spectrum method" not in v for v in missing.values()):
                pair.reasons.append("spectrum failed: " + "; ".join(f"{k}: {v}" for k, v in missing.items()))
                pair.passed = False
        pairs.append(pair)
    if not pairs:
        if ref is None:
            pairs.append(_failed_pair(reference, reference, f"reference failed: {run_errors.get(reference)}"))
        elif not ref.status.ok:
            pairs.append(_failed_pair(reference, reference, f"reference run ended early: {ref.message}"))
    return ScenarioOutcome(scenario=scenario, engines=engines, reference=reference, results=results,
                           run_errors=run_errors, spectra=spectra, spectrum_errors=spectrum_errors,
                           pairs=pairs, perturbed=perturbed, scenarios_run=scenarios_run,
                           lambda1=lambda1, lambda1_source=source, timings=timings)


def save_outcome(folder, outcome: ScenarioOutcome, summary: dict, *, prefix: str = "") -> None:
    """The scenario(s) as run, one JSON + NPZ per engine, and ``summary.json`` into ``folder``."""
    from .store import save_run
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
    head = "PASS" if p["passed"] else "FAIL"
    parts = [f"{head}  {name or p['engine']:<{width}}", f"max|Δx| {num(p['max_state_error'])}"]
    if p.get("horizon") is not None and p.get("chaotic"):
        parts.append(f"horizon t={p['horizon']:.4g}")
    parts.append(f"impacts {p['impacts_matched']} matched, {p['impacts_missed']} missed, "
                 f"{p['impacts_spurious']} spurious, max|Δt| {num(p['max_impact_time_error'])}")
    if p.get("spectrum_max_sigma") is not None:
        parts.append(f"spectrum {p['spectrum_max_sigma']:.2f}σ")
    line = "  ".join(parts)
    if not p["passed"]:
        line += "\n      " + "\n      ".join(p.get("reasons", []))
    return line


# --------------------------------------------------------------------- CLI --

def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engines", help="comma-separated engine names (default: every registered "
                                          "engine, see `mbxval engines`)")
    parser.add_argument("--reference", default="reference", help="the engine compared against "
                                                                 "(default: reference)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--out", help="results folder (default: results/compare/SCENARIO-STAMP)")
    parser.add_argument("--spectra", action="store_true",
                        help="also compare Lyapunov spectra (the scenario's [lyapunov] times)")
    parser.add_argument("--lambda1", default="auto", metavar="L|auto|none",
                        help="largest Lyapunov exponent for the predictability horizon (default auto: "
                             "the reference's finite-time exponent along the run; none: no horizon)")
    parser.add_argument("--profile", default="ci",
                        help="take the tolerances and capability overrides of this check profile "
                             "(default: ci; see `mbxval check --help`)")
    parser.add_argument("--tol", action="append", default=[], metavar="KEY=VALUE",
                        help=f"a tolerance, on top of the profile's ({', '.join(Tolerances.keys())})")
    parser.add_argument("--perturb", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="give ENGINE a modified scenario, e.g. pinocchio:wall.restitution=0.9")
    parser.add_argument("--workers", type=int, help="parallel processes (default: CPU count)")
    parser.add_argument("--timeout", type=float, help="wall-clock limit per engine run [s] "
                                                      "(default: none; needs --workers > 1)")


def run(args) -> int:
    from mbxval.engines import ENGINES

    from .store import new_run_dir, provenance
    scenario = scenario_from_args(args)
    engines = [e.strip() for e in args.engines.split(",") if e.strip()] if args.engines else list(ENGINES)
    for e in engines + [args.reference]:
        if e not in ENGINES:
            raise ValueError(f"--engines: unknown engine {e!r} (known: {', '.join(ENGINES)})")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: must be at least 1, got {args.workers}")
    from .check import load_profile
    profile = load_profile(args.profile)
    tol = profile.tolerances.updated(parse_tolerance_args(args.tol), where="--tol")
    lambda1 = parse_lambda1(args.lambda1)
    perturb = parse_perturbations(args.perturb)
    outcome = run_scenario(scenario, engines, reference=args.reference, tolerances=tol,
                           overrides=profile.overrides, perturb=perturb,
                           spectra=args.spectra, lambda1=lambda1, timeout=args.timeout,
                           workers=args.workers)
    summary = outcome.to_dict()
    summary["provenance"] = provenance(timings=outcome.timings)
    folder = new_run_dir("compare", scenario.name, args.out)
    save_outcome(folder, outcome, summary)
    summary["results_folder"] = str(folder)
    if args.json:
        dump_json(summary)
    else:
        print(f"scenario {scenario.name}: {len(engines)} engines against {args.reference}")
        for p in summary["pairs"]:
            print(format_pair(p))
        print(f"{'PASSED' if summary['passed'] else 'FAILED'}  (results in {folder})")
    return 0 if summary["passed"] else 1
