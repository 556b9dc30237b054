"""Bifurcation diagrams on the Poincaré section with continuation (paper Fig. 4 a/b/c).

For each seed (a state on an attractor) and each direction, a chain of
parameter values from one end of [lo, hi] to the other; each point starts from
the previous point's final state, runs a transient, samples the section until
its cycle is confirmed (:func:`~mbxval.comparisons.studies.sections.sections.run_section`) and is classified by
the rules of :mod:`..sections.classify`; with ``recurrence``, a point that settles on
the previous point's cycle (same period and impacts, within the
neighbourhood of :mod:`..sections.recurrence`) stops as soon as it has.  Chains run in parallel (:mod:`.._execution`);
transitions and windows are read off the points (:mod:`..sections.transitions`) and,
on request, bisected by continuation (:func:`refine_transitions`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import gaps
from mbxval.reference.params import NONDIM_FIELDS
from mbxval.reference.scenario import Scenario, ScenarioError

from ...runs import sweep
from ...runs.sweep import SweepStats
from .._execution import SweepOptions, execute, open_store
from .._metering import count
from .._records import BifurcationPoint, Seed, Transition, Window, states
from .._store_schemas import validator
from ..sections.classify import ClassifySettings, classify_section, merge_attractors
from ..sections.recurrence import KnownAttractor, RecurrenceSettings, known_attractors
from ..sections.sections import exponents, make_study_engine, run_section
from ..sections.transitions import find_transitions, find_windows, section_jump, signature
from .basins import BasinSettings, CellTask, basin_cell

__all__ = ["BifurcationSettings", "BifurcationResult", "PointTask", "bifurcation_point", "discover_seeds",
           "bifurcation", "refine_transitions"]


@dataclass(frozen=True)
class BifurcationSettings:
    """The numbers of a bifurcation diagram (forcing periods unless said otherwise).

    transient: periods before sampling at each point (the previous point's
    final state is already near the attractor); first_transient: that of a
    chain's first point (from the seed); periods: section points sampled at
    most (fewer once a cycle is confirmed); exponent_periods: periods for the
    two largest exponents of every point (0: none; Fig. 4b); refine: bisect
    every transition to this parameter width (0: no); classify: the
    tolerances of :mod:`..sections.classify`; recurrence: a point stops once settled
    on the previous point's cycle (``recognition.radius``, checked every
    ``recognition.span`` periods from the start; False: the current rules
    alone, the whole transient and two agreeing checks).
    """

    transient: int = 50
    first_transient: int = 500
    periods: int = 100
    exponent_periods: int = 0
    refine: float = 0.0
    classify: ClassifySettings = ClassifySettings()
    recurrence: bool = True
    recognition: RecurrenceSettings = RecurrenceSettings()

    def __post_init__(self):
        for name in ("transient", "first_transient", "exponent_periods"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be at least 0, got {getattr(self, name)}")
        if self.periods < 1:
            raise ValueError(f"periods: must be at least 1, got {self.periods}")
        if not self.refine >= 0:
            raise ValueError(f"refine: must be at least 0, got {self.refine}")


@dataclass(frozen=True)
class BifurcationResult:
    """A bifurcation diagram (:func:`~mbxval.comparisons.studies.sweeps.bifurcation.bifurcation`).

    points: sorted by (branch, value); branch names are ``"s<seed>-<direction>"``;
    refined: the transitions bisected (None unless ``settings.refine`` and
    some transition); store: the results store's path or None.
    """

    param: str
    lo: float
    hi: float
    scenario: str
    engine: str
    seeds: tuple[Seed, ...]
    points: tuple[BifurcationPoint, ...]
    transitions: tuple[Transition, ...]
    windows: tuple[Window, ...]
    settings: BifurcationSettings
    directions: tuple[str, ...]
    sweep: SweepStats
    store: str | None
    config_hash: str
    refined: tuple[Transition, ...] | None = None

    def to_dict(self) -> dict:
        s = self.settings
        d = {"param": self.param, "range": [self.lo, self.hi], "scenario": self.scenario,
             "engine": self.engine, "seeds": [x.to_dict() for x in self.seeds],
             "points": [p.to_dict() for p in self.points],
             "transitions": [t.to_dict() for t in self.transitions],
             "windows": [w.to_dict() for w in self.windows],
             "settings": {"transient": s.transient, "first_transient": s.first_transient,
                          "periods": s.periods, "exponent_periods": s.exponent_periods,
                          "branches": len(self.seeds), "directions": list(self.directions),
                          "classify": s.classify.to_dict(),
                          "recurrence": (s.recognition.to_dict() if s.recurrence else False),
                          "exponent_unit": "nats per unit time"},
             "sweep": self.sweep.to_dict(), "store": self.store, "config_hash": self.config_hash}
        if self.refined is not None:
            d["refined"] = [t.to_dict() for t in self.refined]
        return d


@dataclass(frozen=True)
class PointTask:
    """One point of a continuation chain (picklable: it travels to the workers);
    ``recognition``: how it recognises the previous point's cycle (None: it does not)."""

    scenario: Scenario
    engine: str
    options: dict
    param: str
    value: float
    branch: str
    index: int
    transient: int
    periods: int
    exponent_periods: int
    classify: ClassifySettings
    recognition: RecurrenceSettings | None = None


def _reference(record: dict | None) -> KnownAttractor | None:
    """The cycle a periodic point's record ends on (its last ``period`` section points)."""
    if (not record or record.get("status") != "ok" or record.get("kind") != "periodic"
            or not record.get("period")):
        return None
    p, sec = int(record["period"]), record.get("section") or ()
    if len(sec) < p or record.get("impacts_per_period") is None:
        return None
    return KnownAttractor("periodic", states(sec[-p:]), float(record["impacts_per_period"]), p,
                          float(record.get("residual") or 0.0))


@dataclass
class _Continuation(sweep.ListChain):
    """A continuation chain whose tasks also get the previous point's cycle:
    ``(payload, carry, reference)`` (:func:`_reference`)."""

    def first(self):
        self._i = 0
        return self._ref_item(self.carry0, None)

    def next(self, record):
        self._i += 1
        return self._ref_item(record.get("carry"), _reference(record))

    def _ref_item(self, carry, ref):
        item = self._item(carry)
        return None if item is None else (item[0], (*item[1], ref))


def _with_param(scenario: Scenario, param: str, value: float) -> Scenario:
    if param not in NONDIM_FIELDS:
        raise ValueError(f"param {param!r}: not a non-dimensional parameter "
                         f"(one of {', '.join(NONDIM_FIELDS)})")
    if scenario.units != "nondimensional":
        raise ScenarioError(f"param {param}: scenario {scenario.name!r} is physical; sweeps "
                            "change non-dimensional parameters, use a [nondimensional] scenario")
    return scenario.with_params(**{param: float(value)})


def bifurcation_point(task: tuple[PointTask, list]) -> BifurcationPoint:
    """One point of a continuation chain (runs in a worker).

    task: ``(point, carry)`` or ``(point, carry, reference)``; carry is the
    start state (6,): the seed or the previous point's final state, on the
    section phase; reference: the previous point's cycle
    (:class:`~mbxval.comparisons.studies.sections.recurrence.KnownAttractor`, or None), which a point with
    ``point.recognition`` stops on once settled on it
    (:func:`~mbxval.comparisons.studies.sections.sections.run_section`).  The record's ``carry`` is this point's
    final state (its start state if it failed).
    """
    pt, carry, ref = (*task, None) if len(task) == 2 else task
    sc = _with_param(pt.scenario, pt.param, pt.value)
    eng = make_study_engine(pt.engine, sc, pt.options)
    x_start = np.asarray(carry, float)
    base = {"value": pt.value, "branch": pt.branch, "index": pt.index}

    def failed(message):  # a point that never ran: no classification
        return BifurcationPoint(**base, status="failed", message=message, kind="failed",
                                carry=tuple(x_start.tolist()))

    if sc.params.has_wall and np.any(gaps(sc.params, x_start) < -1e-12):
        return failed(f"the start state penetrates the wall at {pt.param} = {pt.value:g} (Eq. 36)")
    try:
        run = run_section(eng, x_start, transient_periods=pt.transient, periods=pt.periods,
                          settings=pt.classify, reference=ref, recurrence=pt.recognition)
    except Exception as exc:  # an engine error ends nothing but this point
        return failed(f"{type(exc).__name__}: {exc}")
    count("flow", pt.transient + run.periods, run.wall_time)
    exps, error = None, None
    if pt.exponent_periods and run.ok:
        try:
            exps = exponents(eng, run.x_final, t0=0.0, t_end=pt.exponent_periods * sc.period)
        except Exception as exc:  # exponents are an extra; the section stands
            error = f"{type(exc).__name__}: {exc}"
    cls = classify_section(run.section, exps, pt.classify)
    return BifurcationPoint(
        **base, status="ok" if run.ok else "failed", message=run.message,
        section=states(np.round(run.section, 12)), impacts_per_period=run.impacts_per_period,
        exponents=exps, kind=cls.kind if run.ok else "failed", period=cls.period, how=cls.how,
        residual=cls.residual, carry=tuple((run.x_final if run.ok else x_start).tolist()),
        wall_time=run.wall_time, exponents_error=error, recognised=run.recognised)


def _point_record(task) -> dict:
    """The sweep's task function: :func:`bifurcation_point` as a JSON-able record."""
    return bifurcation_point(task).to_dict()


def discover_seeds(scenario: Scenario, branches: int, *, engine: str = "reference",
                   options: dict | None = None, settings: BasinSettings | None = None,
                   tries: int | None = None) -> list[Seed]:
    """Seeds on ``branches`` distinct attractors of the scenario, for the continuation.

    The scenario's own x0 first, then deterministic pseudo-random initial
    states of the basin family (ψ1 = 0, ψ2, ψ3 uniform in (-π, π), at rest;
    NumPy generator seeded with 1000 + k), each classified as a basin cell
    (:func:`~mbxval.comparisons.studies.sweeps.basins.basin_cell` with ``settings``) until ``branches``
    different attractors (:func:`~mbxval.comparisons.studies.sections.classify.merge_attractors`) are found or
    ``tries`` (default 10 per branch) states are used up; with
    ``settings.recurrence`` a state is recognised as an attractor found
    before it.  Each seed's state is the final state of the first cell of its
    attractor (one run by its own classification), on the section phase.
    """
    settings = settings or BasinSettings()
    tries = 10 * branches if tries is None else tries
    candidates = [np.asarray(scenario.x0, float)]
    k = 0
    while len(candidates) < tries + 1:
        rng = np.random.default_rng(1000 + k)
        k += 1
        x = np.zeros(6)
        x[1:3] = rng.uniform(-math.pi, math.pi, 2)
        if not scenario.params.has_wall or np.all(gaps(scenario.params, x) >= 0):
            candidates.append(x)
    cells, starts, failures = [], [], []
    for x in candidates:
        known = (known_attractors(cells, settings.classify, settings.recognition)
                 if settings.recurrence else ())
        cell = basin_cell(CellTask(scenario=scenario, x0=tuple(x.tolist()), engine=engine,
                                   options=dict(options or {}), settings=settings, known=known))
        if cell.status != "ok":
            failures.append(cell.message or cell.status)
            continue
        cells.append(cell)
        starts.append(x)
        if len(merge_attractors(cells, settings.classify)[1]) >= branches:
            break
    if not cells:
        raise ValueError(f"branches: no seed state could be classified on engine {engine} "
                         f"(first failure: {failures[0] if failures else 'none'})")
    _, groups = merge_attractors(cells, settings.classify)
    out = []
    for a in groups[:branches]:
        c = cells[a.example_cell]
        out.append(Seed(state=c.x_final, origin=tuple(starts[a.example_cell].tolist()),
                        kind=c.kind, period=c.period, impacts_per_period=c.impacts_per_period))
    return out


def _check_seed(i: int, s: np.ndarray, scenario: Scenario) -> None:
    if s.shape != (6,) or not np.all(np.isfinite(s)):
        raise ValueError(f"seeds[{i}]: expected 6 finite numbers, got {s.tolist()}")
    if scenario.params.has_wall and np.any(gaps(scenario.params, s) < 0):
        raise ValueError(f"seeds[{i}]: the state penetrates the wall (Eq. 36)")


def bifurcation(scenario: Scenario, *, param: str = "q1", lo: float, hi: float, points: int,
                branches: int = 1, seeds=(), directions=("down", "up"),
                engine: str = "reference", options: dict | None = None,
                settings: BifurcationSettings | None = None,
                run: SweepOptions | None = None) -> BifurcationResult:
    """A Poincaré-section bifurcation diagram in ``param`` over [lo, hi] with continuation (Fig. 4).

    Seeds: the given ``seeds`` (states (6,)), completed to ``branches`` by
    :func:`discover_seeds` (the scenario's x0, then states on further distinct
    attractors at the scenario's own parameter value).  For each seed and each
    of ``directions`` ('down', 'up'), a chain of ``points`` equally spaced
    values; each point starts from the previous point's final state (on the
    section phase) and runs as ``settings`` say (:class:`BifurcationSettings`).
    ``run``: parallelism, store (every finished point is stored at once),
    resume (reuses a store made with the same settings), progress.  Branch
    names are ``"s<seed>-<direction>"``, e.g. ``"s0-down"``.  None stands for the
    defaults (``BifurcationSettings()``, ``SweepOptions()``).
    """
    settings = settings or BifurcationSettings()
    run = run or SweepOptions()
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ValueError(f"lo, hi: need finite lo < hi, got {lo}, {hi}")
    if points < 2:
        raise ValueError(f"points: need at least 2, got {points}")
    if branches < 1:
        raise ValueError(f"branches: need at least 1, got {branches}")
    _with_param(scenario, param, lo)  # validates param and scenario kind early
    for d in directions:
        if d not in ("up", "down"):
            raise ValueError(f"directions: expected up and/or down, got {d!r}")
    given = [np.asarray(x, float) for x in seeds]
    for i, s in enumerate(given):
        _check_seed(i, s, scenario)
    seed_info = [Seed(state=tuple(s.tolist())) for s in given]
    classify = settings.classify
    if len(seed_info) < branches:
        seed_info += discover_seeds(scenario, branches - len(seed_info), engine=engine,
                                    options=options,
                                    settings=BasinSettings(classify=classify,
                                                           recurrence=settings.recurrence,
                                                           recognition=settings.recognition))
    seed_states = [np.asarray(si.state, float) for si in seed_info]
    for i, s in enumerate(seed_states):
        _check_seed(i, s, scenario)
    options = dict(options or {})
    template = PointTask(scenario=scenario, engine=engine, options=options, param=param,
                         value=math.nan, branch="", index=0, transient=0,
                         periods=int(settings.periods),
                         exponent_periods=int(settings.exponent_periods), classify=classify,
                         recognition=settings.recognition if settings.recurrence else None)
    values = np.linspace(lo, hi, points)
    chains = []
    for si, seed in enumerate(seed_states):
        for d in directions:
            name = f"s{si}-{d}"
            items = [(f"{name}/{k}", dataclasses.replace(
                template, value=float(v), branch=name, index=k,
                transient=int(settings.first_transient if k == 0 else settings.transient)))
                for k, v in enumerate(values[::-1] if d == "down" else values)]
            chains.append(_Continuation(name, items, carry0=seed.tolist()))
    config = {"study": "bifurcation", "scenario": scenario.data,
              "run": dataclasses.asdict(scenario.run), "param": param, "lo": lo,
              "hi": hi, "points": points, "seeds": [s.tolist() for s in seed_states],
              "directions": list(directions), "engine": engine, "options": options,
              "transient": settings.transient, "first_transient": settings.first_transient,
              "periods": settings.periods, "exponent_periods": settings.exponent_periods,
              "classify": classify.to_dict()}
    if settings.recurrence:  # only when on: a store of the current rules stays valid
        config["recurrence"] = settings.recognition.to_dict()
    store = open_store(run, study="bifurcation", config=config, scenario=scenario.name)
    store_name = str(store.path) if store is not None else None
    results, stats = execute(_point_record, chains=chains, run=run, store=store,
                             title="bifurcation", unit="points",
                             total=sum(len(c) for c in chains))
    pts = sorted((BifurcationPoint.from_dict(r) for r in results.values()),
                 key=lambda p: (p.branch, p.value))
    result = BifurcationResult(
        param=param, lo=lo, hi=hi, scenario=scenario.name, engine=engine,
        seeds=tuple(seed_info), points=tuple(pts),
        transitions=tuple(find_transitions(pts, classify)), windows=tuple(find_windows(pts)),
        settings=settings, directions=tuple(directions), sweep=stats, store=store_name,
        config_hash=sweep.config_hash(config))
    if settings.refine and result.transitions:
        refined = refine_transitions(result, scenario, tol=settings.refine, options=options,
                                     run=run)
        result = dataclasses.replace(result, refined=tuple(refined))
    return result


@dataclass
class _Bisect(sweep.Chain):
    """Bisects one transition bracket [a, b] by continuation from a's final state.

    A midpoint is on a's side when it keeps a's signature and, for a
    transition flagged as a jump, does not jump from a (:func:`~mbxval.comparisons.studies.sections.transitions.section_jump`).
    """

    name: str
    a: float
    b: float
    rec_a: BifurcationPoint
    task: PointTask
    tol: float
    jump: bool = False

    def _task(self):
        mid = 0.5 * (self.a + self.b)
        if abs(self.b - self.a) <= self.tol or not min(self.a, self.b) < mid < max(self.a, self.b):
            return None  # at the width asked for, or at the resolution of a double
        pt = dataclasses.replace(self.task, value=float(mid), branch=self.name, index=0)
        return (f"refine/{self.name}/{mid:.12g}",
                (pt, list(self.rec_a.carry), _reference(self.rec_a.to_dict())))

    def first(self):
        return self._task()

    def next(self, record):
        rec = BifurcationPoint.from_dict(record)
        same = rec.ok and signature(rec) == signature(self.rec_a)
        if same and self.jump:
            same = not section_jump(self.rec_a, rec, self.task.classify)[0]
        if same:
            self.a, self.rec_a = rec.value, rec
        else:
            self.b = rec.value
        return self._task()


def refine_transitions(result: BifurcationResult, scenario: Scenario, *, tol: float,
                       options: dict | None = None,
                       run: SweepOptions | None = None) -> list[Transition]:
    """Bisect every transition of a :func:`bifurcation` result to width ``tol``.

    Each bracket [a, b] of a branch is halved by continuation from the last
    state known to be on a's attractor (points run as ``result.settings``
    say, on ``scenario`` with the engine ``options`` of the diagram): the
    midpoint keeps a's signature (and, for a jump, does not jump from a) or
    not.  Brackets are refined in parallel; with a store, the bisection
    points go to ``<store>-refine.jsonl`` (resumable too).  Returns the
    transitions with ``value`` the refined midpoint and ``between`` the
    final bracket.
    """
    run = run or SweepOptions()
    pts = {(p.branch, p.value): p for p in result.points}
    s = result.settings
    task = PointTask(scenario=scenario, engine=result.engine, options=dict(options or {}),
                     param=result.param, value=math.nan, branch="", index=0,
                     transient=int(s.transient), periods=int(s.periods),
                     exponent_periods=int(s.exponent_periods), classify=s.classify,
                     recognition=s.recognition if s.recurrence else None)
    chains = [_Bisect(name=f"{tr.branch}#{n}", a=tr.between[0], b=tr.between[1],
                      rec_a=pts[(tr.branch, tr.between[0])], task=task, tol=tol, jump=tr.jump)
              for n, tr in enumerate(result.transitions)]
    store = None
    if result.store:
        p = str(result.store)
        cfg = {"refine_of": result.config_hash, "tol": tol, "transient": s.transient}
        store = sweep.Store(p[:-6] + "-refine.jsonl" if p.endswith(".jsonl") else p + ".refine",
                            study="bifurcation-refine", config=cfg, resume=run.resume,
                            overwrite=run.overwrite, validate=validator("bifurcation-refine"))
    execute(_point_record, chains=chains, run=run, store=store, title="refine",
            unit="bisections", total=None)
    return [dataclasses.replace(tr, value=0.5 * (c.a + c.b), between=tuple(sorted([c.a, c.b])))
            for c, tr in zip(chains, result.transitions)]
