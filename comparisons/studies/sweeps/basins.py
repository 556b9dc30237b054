"""Basins of attraction on a grid of initial states (paper Figs. 5a, 6a).

Each cell is one initial state, integrated until its attractor is identified
(:func:`basin_cell`, the rules of :mod:`..sections.classify`) or, with
``recurrence``, until it is recognised as one the sweep already knows
(:mod:`..sections.recurrence`); cells run in parallel (:mod:`.._execution`) and are
merged into attractors in grid order (:func:`~mbxval.comparisons.studies.sections.classify.merge_attractors`).
An initial state that penetrates the wall (some h_i < 0, Eq. 36) is labelled
:data:`~mbxval.comparisons.studies._records.INFEASIBLE` and not run; a run that fails is
:data:`~mbxval.comparisons.studies._records.FAILED`.

With recurrence the cells run in waves (:func:`~mbxval.comparisons.studies.sections.recurrence.seed_waves`):
a coarse sub-grid first, under the current rules alone, then finer ones, each
wave's tasks carrying the attractors of all the waves before it
(:func:`~mbxval.comparisons.studies.sections.recurrence.known_attractors`).  What a cell knows thus depends on
the grid only, never on the order in which workers finish: the labels are
the same on any executor, and so is a resumed sweep.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import gaps
from mbxval.reference.scenario import Scenario

from ...runs import sweep
from ...runs.sweep import SweepStats
from .._execution import SweepOptions, execute, open_store
from .._records import FAILED, INFEASIBLE, Attractor, BasinCell, as_lists, states
from ..sections.classify import (
    ClassifySettings,
    confirm_period,
    kind_from_exponents,
    merge_attractors,
    settled_nonperiodic,
)
from ..sections.recurrence import (
    KnownAttractor,
    Recogniser,
    RecurrenceSettings,
    known_attractors,
    point_net,
    seed_waves,
)
from ..sections.sections import STATE_NAMES, exponents, make_study_engine

__all__ = ["BasinSettings", "BasinsResult", "CellTask", "basin_cell", "basins"]


@dataclass(frozen=True)
class BasinSettings:
    """How long a cell runs and how it is classified (forcing periods).

    Every ``chunk`` periods from ``min_periods`` on the section's tail is
    checked; a cell stops once periodic (two checks in a row agree), from
    ``settle_periods`` on (at most ``max_periods``: larger values are cut to
    it) once settled non-periodic, and at ``max_periods`` anyway; ``window``:
    the periods over which a non-periodic cell's impact rate is measured;
    ``exponent_periods``: periods for the largest exponents of each
    non-periodic attractor (0: none); ``classify``: the tolerances;
    ``recurrence``: recognise attractors known from earlier cells (as
    ``recognition`` says, :mod:`..sections.recurrence`; False: the current rules alone,
    every cell run until its own classification).
    """

    min_periods: int = 40
    settle_periods: int = 120
    max_periods: int = 400
    chunk: int = 20
    window: int = 100
    exponent_periods: int = 200
    classify: ClassifySettings = ClassifySettings()
    recurrence: bool = True
    recognition: RecurrenceSettings = RecurrenceSettings()

    def __post_init__(self):
        object.__setattr__(self, "settle_periods", min(self.settle_periods, self.max_periods))
        if not 1 <= self.min_periods <= self.max_periods:
            raise ValueError(f"min_periods, max_periods: need 1 <= min_periods <= max_periods, "
                             f"got {self.min_periods}, {self.max_periods}")
        if self.settle_periods < self.min_periods:
            raise ValueError(f"settle_periods: must be at least min_periods ({self.min_periods}), "
                             f"got {self.settle_periods}")
        if self.chunk < 1:
            raise ValueError(f"chunk: must be at least 1, got {self.chunk}")
        if self.window < 8:
            raise ValueError(f"window: must be at least 8 periods, got {self.window}")
        if self.exponent_periods < 0:
            raise ValueError(f"exponent_periods: must be at least 0, got {self.exponent_periods}")

    def cell_settings(self) -> dict:
        """The settings a cell's classification depends on (a store's validity, the result's);
        ``recurrence`` only when on (a store of the current rules stays valid)."""
        d = {"min_periods": int(self.min_periods), "settle_periods": int(self.settle_periods),
             "max_periods": int(self.max_periods), "chunk": int(self.chunk),
             "window": int(self.window), "classify": self.classify.to_dict()}
        if self.recurrence:
            d["recurrence"] = self.recognition.to_dict()
        return d


@dataclass(frozen=True)
class BasinsResult:
    """Basins of attraction (:func:`~mbxval.comparisons.studies.sweeps.basins.basins`).

    labels[i][j]: attractor id of the cell grid[0] = axes[0][i], grid[1] =
    axes[1][j]; INFEASIBLE = -1, FAILED = -2.
    """

    scenario: str
    engine: str
    q1: float
    grid: tuple[str, str]
    axes: tuple[tuple[float, ...], tuple[float, ...]]
    labels: tuple[tuple[int, ...], ...]
    attractors: tuple[Attractor, ...]
    infeasible_fraction: float
    failed: int
    mean_periods_per_cell: float
    base_state: tuple[float, ...]
    settings: BasinSettings
    sweep: SweepStats
    store: str | None

    def to_dict(self) -> dict:
        g0, g1 = self.grid
        return {"scenario": self.scenario, "engine": self.engine, "q1": self.q1,
                "grid": list(self.grid), "axes": {g0: list(self.axes[0]), g1: list(self.axes[1])},
                "index": f"labels[i][j] is the cell {g0}[i], {g1}[j]",
                "labels": as_lists(self.labels),
                "label_codes": {"infeasible": INFEASIBLE, "failed": FAILED},
                "attractors": [a.to_dict() for a in self.attractors],
                "infeasible_fraction": self.infeasible_fraction, "failed": self.failed,
                "mean_periods_per_cell": self.mean_periods_per_cell,
                "base_state": list(self.base_state), "settings": self.settings.cell_settings(),
                "sweep": self.sweep.to_dict(), "store": self.store}


@dataclass(frozen=True)
class CellTask:
    """One basin cell to classify (picklable: it travels to the workers); ``known``: the
    attractors it may recognise (used when ``settings.recurrence``)."""

    scenario: Scenario
    x0: tuple[float, ...]
    engine: str = "reference"
    options: dict = dataclasses.field(default_factory=dict)
    settings: BasinSettings = BasinSettings()
    known: tuple[KnownAttractor, ...] = ()


def basin_cell(task: CellTask) -> BasinCell:
    """Classify one initial state (runs in a worker), stopping as soon as it is classified.

    Every ``chunk`` periods from ``min_periods`` on the section's tail is
    checked: periodic (:func:`~mbxval.comparisons.studies.sections.classify.detect_period`, twice in a row) stops
    the run; from ``settle_periods`` on, a tail that shows no sign of
    converging (:func:`~mbxval.comparisons.studies.sections.classify.settled_nonperiodic`) stops it as
    non-periodic; at ``max_periods`` it is non-periodic anyway.  With
    ``settings.recurrence`` and ``task.known``, every section point is also
    watched (:class:`~mbxval.comparisons.studies.sections.recurrence.Recogniser`): a run recognised as a known
    attractor stops at once, as that attractor (``how = "recurrence"``); the
    checks of the current rules happen at the same periods as without.
    """
    sc = task.scenario
    x0 = np.asarray(task.x0, float)
    if sc.params.has_wall and np.any(gaps(sc.params, x0) < 0):
        return BasinCell(status="infeasible", kind="infeasible", feasible=False)
    eng = make_study_engine(task.engine, sc, task.options)
    st = task.settings
    s = st.classify
    T = sc.period
    chunk, max_p, min_p = st.chunk, st.max_periods, st.min_periods
    settle, window = st.settle_periods, st.window
    sec = [x0]
    impact_t: list[float] = []
    x, k = x0, 0
    start = time.perf_counter()
    tail_len = max(window, s.window, s.fit_points * s.max_period) + s.max_period + 1
    flow = eng.flow(x0, 0.0)
    prev = None
    rec = Recogniser(task.known, st.recognition) if st.recurrence and task.known else None

    def rate(w):
        return sum(1 for t in impact_t if t > (k - w) * T) / w

    def failed(message):
        return BasinCell(status="failed", kind="failed", message=message, periods_run=k)

    while k < max_p:
        nxt = min(chunk * (k // chunk + 1), max_p)  # the current rules' next check
        if rec:
            nxt = min(nxt, k + rec.wanted())
        k0, m = k, nxt - k
        try:
            res = flow.advance(nxt * T, t_out=T * np.arange(k + 1, nxt + 1))
        except Exception as exc:  # an engine error ends nothing but this cell
            return failed(f"{type(exc).__name__}: {exc}")
        if not res.status.ok:
            return failed(res.message or res.status.message)
        sec.extend(res.x)
        new_t = [i.t for i in res.impacts] + [c.t_start for c in res.contacts]
        impact_t.extend(new_t)
        x, k = np.asarray(res.x[-1], float), nxt
        del sec[:-tail_len]
        if rec:
            per = [0] * m  # impacts of the period that ends at each new point
            for t in new_t:
                per[min(max(math.ceil(t / T) - k0 - 1, 0), m - 1)] += 1
            for i, xi in enumerate(res.x):
                a = rec.feed(xi, int(per[i]))
                if a is not None:
                    att = rec.known[a]
                    return BasinCell(
                        status="ok", kind=att.kind, period=att.period, how="recurrence",
                        residual=att.residual if att.periodic else None,
                        impacts_per_period=att.impacts_per_period,
                        cycle=rec.cycle_at(m - 1 - i), periods_run=k,
                        x_final=tuple(x.tolist()), wall_time=time.perf_counter() - start)
        if k < min_p or (k % chunk and k < max_p):
            continue
        tail = np.array(sec)
        prev, confirmed, (p, how, resid, cyc) = confirm_period(tail, prev, s)
        if confirmed:
            reps = max(s.repeats, 1)
            return BasinCell(status="ok", kind="periodic", period=p, how=how, residual=resid,
                             impacts_per_period=rate(reps * p), cycle=states(cyc),
                             periods_run=k, x_final=tuple(x.tolist()),
                             wall_time=time.perf_counter() - start)
        if p is None and k >= settle and k >= window and settled_nonperiodic(tail, s):
            break
    net = None
    if st.recurrence:  # what later cells recognise this attractor by
        r = st.recognition
        net = states(point_net(np.array(sec[-min(window, k):]), r.radius / 2, r.net_points))
    return BasinCell(status="ok", kind="non-periodic", impacts_per_period=rate(min(window, k)),
                     periods_run=k, x_final=tuple(x.tolist()),
                     wall_time=time.perf_counter() - start, points=net)


def _cell_record(task: CellTask) -> dict:
    """The sweep's task function: :func:`basin_cell` as a JSON-able record."""
    return basin_cell(task).to_dict()


def _waves(items: list, shape: tuple[int, int], settings: BasinSettings):
    """The stages of a basins sweep: one (every cell) without recurrence, else the waves of
    :func:`~mbxval.comparisons.studies.sections.recurrence.seed_waves`, each cell knowing what the waves before found."""
    waves = (seed_waves(shape, settings.recognition.seed_stride) if settings.recurrence
             else [list(range(len(items)))])
    pending = iter(waves)

    def next_stage(results: dict):
        wave = next(pending, None)
        if wave is None:
            return None
        known = ()
        if settings.recurrence and results:
            done = [BasinCell.from_dict(results[k]) if k in results else None for k, _ in items]
            known = known_attractors(done, settings.classify, settings.recognition)
        return sweep.independent((items[i][0], dataclasses.replace(items[i][1], known=known))
                                 for i in wave)
    return next_stage


def basins(scenario: Scenario, *, grid=("psi2", "psi3"), resolution=(50, 50),
           ranges=((-math.pi, math.pi), (-math.pi, math.pi)), base=None,
           engine: str = "reference", options: dict | None = None,
           settings: BasinSettings | None = None,
           run: SweepOptions | None = None) -> BasinsResult:
    """Basins of attraction on a grid of initial states (Figs. 5a, 6a).

    The initial states are ``base`` (default the paper's: ψ1 = 0, ψ̇ = 0, all
    zero) with the two ``grid`` components set to the cell centres of
    ``resolution`` cells (an int or a pair) over ``ranges`` (the paper's
    (-π, π)); t0 = 0.  Each cell is classified by :func:`basin_cell`, cells are
    merged into attractors by :func:`~mbxval.comparisons.studies.sections.classify.merge_attractors`, and each
    non-periodic attractor gets its largest exponents over
    ``settings.exponent_periods`` periods from its example's final state, when
    the engine can compute them ("largest exponent when needed"); fractions
    are of the feasible cells.  ``run``: parallelism, store, resume, progress.
    None stands for the defaults (``BasinSettings()``, ``SweepOptions()``).
    """
    settings = settings or BasinSettings()
    run = run or SweepOptions()
    grid = tuple(grid)
    if len(grid) != 2 or grid[0] == grid[1] or any(g not in STATE_NAMES for g in grid):
        raise ValueError(f"grid: expected two different state components out of "
                         f"{', '.join(STATE_NAMES)}, got {','.join(grid)}")
    res = tuple(int(r) for r in (resolution if np.ndim(resolution) else (resolution,) * 2))
    if len(res) != 2 or min(res) < 1:
        raise ValueError(f"resolution: expected a positive size, got {resolution}")
    base = np.zeros(6) if base is None else np.asarray(base, float)
    if base.shape != (6,):
        raise ValueError(f"base: expected 6 numbers, got {base.tolist()}")
    axes = []
    for (a, b), n in zip(ranges, res):
        if not b > a:
            raise ValueError(f"ranges: need lo < hi, got {a}:{b}")
        axes.append(a + (np.arange(n) + 0.5) * (b - a) / n)
    gi = [STATE_NAMES.index(g) for g in grid]
    options = dict(options or {})
    items, initial = [], []
    for i, u in enumerate(axes[0]):
        for j, v in enumerate(axes[1]):
            x = base.copy()
            x[gi[0]], x[gi[1]] = u, v
            initial.append(x)
            items.append((f"{i},{j}", CellTask(scenario=scenario, x0=tuple(x.tolist()),
                                               engine=engine, options=options,
                                               settings=settings)))
    config = {"study": "basins", "scenario": scenario.data, "params": scenario.params.as_dict(),
              "run": dataclasses.asdict(scenario.run), "grid": list(grid),
              "resolution": list(res), "ranges": [list(r) for r in ranges],
              "base": base.tolist(), "engine": engine, "options": options,
              **settings.cell_settings()}
    store = open_store(run, study="basins", config=config, scenario=scenario.name)
    store_name = str(store.path) if store is not None else None
    results, stats = execute(_cell_record, stages=_waves(items, res, settings), run=run,
                             store=store, title="basins", unit="cells", total=len(items))
    cells = [BasinCell.from_dict(results[k]) for k, _ in items]
    ids, groups = merge_attractors(cells, settings.classify)
    n_feasible = sum(1 for c in cells if c.feasible)
    attractors = []
    for a in groups:
        exps, error = None, None
        # exponents from the first cell of the attractor that ran its own classification
        # (a recognised one stopped as soon as it was near the attractor)
        own = next((i for i, c in enumerate(cells) if ids[i] == a.id and c.how != "recurrence"),
                   a.example_cell)
        x_own = cells[own].x_final
        if a.kind != "periodic" and settings.exponent_periods and x_own is not None:
            done = cells[own].periods_run
            try:
                eng = make_study_engine(engine, scenario, options)
                exps = exponents(eng, x_own, t0=done * scenario.period,
                                 t_end=(done + settings.exponent_periods) * scenario.period)
            except Exception as exc:  # the labels stand without the exponent
                exps, error = None, f"{type(exc).__name__}: {exc}"
        kind = a.kind
        if a.kind != "periodic" and exps:  # named from its exponents
            kind = kind_from_exponents(exps, settings.classify)
        attractors.append(Attractor(
            id=a.id, kind=kind, impacts_per_period=a.impacts_per_period, period=a.period,
            fraction=a.cells / n_feasible if n_feasible else 0.0, cells=a.cells,
            example_initial_state=tuple(initial[a.example_cell].tolist()), cycle=a.cycle,
            exponents=exps, exponents_error=error))
    periods_run = [c.periods_run for c in cells if c.feasible]
    return BasinsResult(
        scenario=scenario.name, engine=engine, q1=scenario.params.q1, grid=grid,
        axes=(tuple(axes[0].tolist()), tuple(axes[1].tolist())),
        labels=tuple(tuple(r) for r in np.array(ids, dtype=int).reshape(res).tolist()),
        attractors=tuple(attractors), infeasible_fraction=1.0 - n_feasible / len(cells),
        failed=sum(1 for c in cells if c.kind == "failed"),
        mean_periods_per_cell=float(np.mean(periods_run)) if periods_run else 0.0,
        base_state=tuple(base.tolist()), settings=settings, sweep=stats, store=store_name)
