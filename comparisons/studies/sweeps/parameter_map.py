"""A brute-force map of a two-parameter plane: the attractor at every grid point (issue #23).

For every point (v1, v2) of a ``resolution`` grid over two non-dimensional
parameters (by default the forcing amplitude q1 and frequency ω1, Eq. 8; the
paper's Fig. 4 is the line ω1 = 1 of this plane), the attractor is classified
as a basin cell is (:func:`~mbxval.comparisons.studies.sweeps.basins.basin_cell`,
the rules of :mod:`..sections.classify`): impacts per period, period (in
forcing periods, on the stroboscopic section), kind, and on request the
largest Lyapunov exponent λ1 (Eq. 29-35) at the non-periodic points.

Rows (one value of the second parameter) are chains: the points of a row run
in order of the first parameter *decreasing* (as the paper's transitions are
read off Fig. 4), in tasks of ``block`` points, each task handing the next
the attractor its last point ended on.  Every point starts

* ``start="paper"``: from the scenario's initial state (the paper's initial
  conditions) -- the map then shows the attractor reached from them;
* ``start="neighbour"``: from its row neighbour's final state (continuation,
  as the bifurcation sweep's chains) -- the map then shows the attractor
  followed from the neighbour's, with the hysteresis that implies; the
  first point of a row starts from the scenario's initial state.

Early stopping by recurrence (:mod:`.map_point`): a point knows the attractor
its row neighbour ended on and stops as soon as it has settled on it -- a
periodic one by the bifurcation sweep's test (the tail's own period detection
finds the neighbour's cycle: a periodic orbit is recognised as soon as its
section repeats, a torus near it is not), a non-periodic one by the basins'
recurrence on the net of its section points; otherwise it runs until its own
classification (at most ``cell.max_periods``).  What a point knows depends on
the grid only, never on the order in which workers finish: the map is the
same on any executor, with any block size, and so is a resumed sweep.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mbxval.reference.scenario import Scenario

from ...runs import sweep
from ...runs.sweep import SweepStats
from .._execution import SweepOptions, execute, open_store
from ..sections.classify import kind_from_exponents
from ..sections.recurrence import KnownAttractor, RecurrenceSettings
from ..sections.sections import exponents, make_study_engine
from .basins import BasinSettings
from .bifurcation import _with_param
from .map_point import classify_point

__all__ = ["MapSettings", "ParameterMapResult", "MapTask", "map_block", "parameter_map",
           "point_label", "STARTS", "MAX_POINTS"]

STARTS = ("paper", "neighbour")
#: the largest grid a map takes (a 400 x 400 map is 160 000 points)
MAX_POINTS = 160_000

#: the map's cell budget: checks every 10 periods from 20 on, non-periodic from 80 on (the
#: classification's window of 60 periods plus its longest period, 16), at most 200 periods
MAP_CELL = BasinSettings(min_periods=20, settle_periods=80, max_periods=200, chunk=10,
                         window=60, exponent_periods=0,
                         recognition=RecurrenceSettings(net_points=300))


@dataclass(frozen=True)
class MapSettings:
    """What a map's point runs (forcing periods unless said otherwise).

    start: 'paper' or 'neighbour' (module docstring); cell: the classification
    and its budget (:class:`BasinSettings`; ``cell.recurrence``: recognise the
    neighbour's attractor); exponent_periods: periods of λ1 at each
    non-periodic point, from its final state (0: λ1 not computed, NaN);
    block: points per sweep task (the store's granularity; results do not
    depend on it except through the store's keys); refresh: points in a row
    that may recognise one non-periodic attractor's net before a point runs by
    its own rules again (:mod:`.map_point`).
    """

    start: str = "paper"
    cell: BasinSettings = MAP_CELL
    exponent_periods: int = 0
    block: int = 10
    refresh: int = 8

    def __post_init__(self):
        if self.start not in STARTS:
            raise ValueError(f"start: expected one of {', '.join(STARTS)}, got {self.start!r}")
        if self.exponent_periods < 0:
            raise ValueError(f"exponent_periods: must be at least 0, got {self.exponent_periods}")
        if self.block < 1:
            raise ValueError(f"block: must be at least 1, got {self.block}")
        if self.refresh < 1:
            raise ValueError(f"refresh: must be at least 1, got {self.refresh}")

    def to_dict(self) -> dict:
        return {"start": self.start, "cell": self.cell.cell_settings(),
                "exponent_periods": int(self.exponent_periods), "block": int(self.block),
                "refresh": int(self.refresh)}


@dataclass(frozen=True)
class MapTask:
    """One block of a row (picklable: it travels to the workers): ``values`` (v1, v2) and their
    grid ``index`` (i1, i2), run in that order."""

    scenario: Scenario
    params: tuple[str, str]
    values: tuple[tuple[float, float], ...]
    index: tuple[tuple[int, int], ...]
    engine: str = "reference"
    options: dict = dataclasses.field(default_factory=dict)
    settings: MapSettings = MapSettings()


def _known_to_dict(a: KnownAttractor | None) -> dict | None:
    return None if a is None else {"kind": a.kind, "points": [list(r) for r in a.points],
                                   "impacts_per_period": a.impacts_per_period,
                                   "period": a.period, "residual": a.residual}


def _known_from_dict(d: dict | None) -> KnownAttractor | None:
    if not d:
        return None
    return KnownAttractor(d["kind"], tuple(tuple(float(v) for v in r) for r in d["points"]),
                          float(d["impacts_per_period"]), d.get("period"),
                          float(d.get("residual") or 0.0))


def map_block(task) -> dict:
    """Classify a block's points in order (runs in a worker); ``task`` is ``(MapTask, carry)``.

    carry: None (a row's first block) or the previous block's ``{"x": final state, "known":
    attractor, "age": points it has been recognised for}``.  Returns ``{"points": [...],
    "carry": {...}}``: per point its indices, values, status, kind, period, impacts per
    period, λ1 (None: not computed), periods run and how it was classified
    (:func:`~mbxval.comparisons.studies.sweeps.map_point.classify_point`).
    """
    t, carry = task
    s = t.settings
    carry = carry or {}
    x_paper = tuple(float(v) for v in t.scenario.x0)
    x_prev = tuple(carry.get("x") or x_paper)
    known, age = _known_from_dict(carry.get("known")), int(carry.get("age", 0))
    out = []
    for (v1, v2), (i1, i2) in zip(t.values, t.index):
        sc = _with_param(_with_param(t.scenario, t.params[0], v1), t.params[1], v2)
        x0 = x_prev if s.start == "neighbour" else x_paper
        stale = known is not None and not known.periodic and age >= s.refresh
        pt = classify_point(sc, x0, engine=t.engine, options=t.options, cell=s.cell,
                            known=None if stale else known)
        lam = None
        kind = pt["kind"]
        if pt["status"] == "ok" and kind != "periodic" and s.exponent_periods:
            try:
                ex = exponents(make_study_engine(t.engine, sc, t.options), pt["x_final"],
                               t_end=s.exponent_periods * sc.period)
            except Exception:  # noqa: BLE001 - λ1 is an extra; the classification stands
                ex = None
            if ex:
                lam = float(ex[0])
                kind = kind_from_exponents(ex, s.cell.classify)
        out.append({"i1": i1, "i2": i2, "v1": v1, "v2": v2, "status": pt["status"],
                    "kind": kind, "period": pt["period"],
                    "impacts_per_period": float(pt["impacts_per_period"]), "lambda1": lam,
                    "periods_run": int(pt["periods_run"]), "how": pt["how"],
                    "message": pt["message"]})
        if pt["status"] == "ok":
            x_prev = pt["x_final"]
            recognised = pt["how"] == "recurrence" and not pt["attractor"].periodic
            known, age = pt["attractor"], (age + 1 if recognised else 0)
    return {"points": out, "carry": {"x": list(x_prev), "known": _known_to_dict(known),
                                     "age": age}}


def point_label(kind: str, period, impacts_per_period: float) -> str:
    """The class a point's attractor is shown as: 'P<p>, <n> impacts' per cycle for a periodic
    one, the kind and whether it impacts otherwise (or the status: failed, infeasible)."""
    if kind == "periodic":
        n = round(float(impacts_per_period) * int(period))
        return f"P{int(period)}, {n} impact{'s' if n != 1 else ''}"
    if kind in ("failed", "infeasible"):
        return kind
    return f"{kind}, {'impacting' if impacts_per_period > 0 else 'no impacts'}"


@dataclass(frozen=True)
class ParameterMapResult:
    """A parameter map (:func:`parameter_map`); arrays are indexed [i2][i1] (rows: the second
    parameter); labels number :func:`point_label` classes by first appearance in grid order."""

    scenario: str
    engine: str
    params: tuple[str, str]
    axes: tuple[tuple[float, ...], tuple[float, ...]]
    scenario_values: tuple[float, float]
    impacts_per_period: np.ndarray
    period: np.ndarray
    lambda1: np.ndarray
    kind: np.ndarray
    status: np.ndarray
    periods_run: np.ndarray
    label: np.ndarray
    label_names: tuple[str, ...]
    settings: MapSettings
    sweep: SweepStats
    store: str | None

    @property
    def mean_periods_per_point(self) -> float:
        return float(np.mean(self.periods_run)) if self.periods_run.size else 0.0

    def to_xarray(self):
        """An xarray Dataset, dims (param2, param1), with the settings in its attrs."""
        import xarray as xr
        p1, p2 = self.params
        dims = (p2, p1)
        return xr.Dataset(
            {"impacts_per_period": (dims, self.impacts_per_period),
             "period": (dims, self.period), "lambda1": (dims, self.lambda1),
             "kind": (dims, self.kind.astype(object)), "status": (dims, self.status.astype(object)),
             "periods_run": (dims, self.periods_run), "label": (dims, self.label)},
            coords={p1: np.asarray(self.axes[0], float), p2: np.asarray(self.axes[1], float)},
            attrs={"title": "mbxval parameter map", "scenario": self.scenario,
                   "engine": self.engine, "params": json.dumps(list(self.params)),
                   "scenario_values": json.dumps(list(self.scenario_values)),
                   "start": self.settings.start,
                   "settings": json.dumps(self.settings.to_dict()),
                   "label_names": json.dumps(list(self.label_names)),
                   "mean_periods_per_point": self.mean_periods_per_point,
                   "max_periods_per_point": int(self.settings.cell.max_periods),
                   "sweep": json.dumps(self.sweep.to_dict()),
                   "period_unit": "forcing periods T = 2 pi / omega1 (Eq. 8)",
                   "lambda1_unit": "nats per unit non-dimensional time (NaN: not computed)",
                   "period_fill": "0 where not periodic"})

    def to_netcdf(self, path) -> str:
        """Write :meth:`to_xarray` to ``path`` (deflated; strings as char arrays); the path."""
        ds = self.to_xarray()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        enc = {n: ({"dtype": "S1", "zlib": True, "complevel": 6} if v.dtype.kind in "OU"
                   else {"zlib": True, "complevel": 6}) for n, v in ds.data_vars.items()}
        tmp = path.with_name(path.name + ".tmp")
        ds.to_netcdf(tmp, engine="netcdf4", encoding=enc)
        os.replace(tmp, path)
        return str(path)

    def to_dict(self) -> dict:
        """A JSON summary: axes, label classes and their counts, settings, sweep (no arrays)."""
        counts = {n: int(np.sum(self.label == k)) for k, n in enumerate(self.label_names)}
        return {"scenario": self.scenario, "engine": self.engine, "params": list(self.params),
                "axes": {self.params[0]: list(self.axes[0]), self.params[1]: list(self.axes[1])},
                "scenario_values": list(self.scenario_values), "labels": counts,
                "mean_periods_per_point": self.mean_periods_per_point,
                "settings": self.settings.to_dict(), "sweep": self.sweep.to_dict(),
                "store": self.store}


def _axis(name: str, lo: float, hi: float, n: int) -> np.ndarray:
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ValueError(f"ranges: {name} needs finite lo < hi, got {lo}:{hi}")
    return np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])


def parameter_map(scenario: Scenario, *, params=("q1", "omega1"),
                  ranges=((0.75, 0.7885), (0.9, 1.1)), resolution=(20, 20),
                  engine: str = "reference", options: dict | None = None,
                  settings: MapSettings | None = None,
                  run: SweepOptions | None = None) -> ParameterMapResult:
    """The attractor at every point of a ``resolution`` (n1, n2) grid over two parameters.

    Axes: n equally spaced values over each of ``ranges`` (both ends included; one value: the
    middle); every point is classified as the module docstring says, rows in parallel
    (``run``: workers or a Dask scheduler, store, resume, progress).  The other parameters are
    the scenario's.
    """
    settings = settings or MapSettings()
    run = run or SweepOptions()
    params = tuple(params)
    if len(params) != 2 or params[0] == params[1]:
        raise ValueError(f"params: expected two different parameters, got {params}")
    n1, n2 = (int(r) for r in resolution)
    if min(n1, n2) < 1 or n1 * n2 > MAX_POINTS:
        raise ValueError(f"resolution: need 1 <= n1 * n2 <= {MAX_POINTS}, got {n1}x{n2}")
    ax1 = _axis(params[0], *map(float, ranges[0]), n1)
    ax2 = _axis(params[1], *map(float, ranges[1]), n2)
    for p, a in zip(params, (ax1, ax2)):
        _with_param(scenario, p, float(a[0]))  # the parameter and the scenario's kind, early
    options = dict(options or {})
    b = settings.block
    chains = []
    for i2, v2 in enumerate(ax2):
        order = list(range(n1))[::-1]  # along the first parameter decreasing
        items = []
        for k in range(0, n1, b):
            idx = order[k:k + b]
            items.append((f"row{i2}/{idx[0]}", MapTask(
                scenario=scenario, params=params,
                values=tuple((float(ax1[i]), float(v2)) for i in idx),
                index=tuple((i, i2) for i in idx), engine=engine, options=options,
                settings=settings)))
        chains.append(sweep.ListChain(f"row{i2}", items, carry0=None))
    config = {"study": "parameter-map", "scenario": scenario.data,
              "run": dataclasses.asdict(scenario.run), "params": list(params),
              "axes": [ax1.tolist(), ax2.tolist()], "engine": engine, "options": options,
              "settings": settings.to_dict()}
    store = open_store(run, study="parameter-map", config=config, scenario=scenario.name)
    results, stats = execute(map_block, chains=chains, run=run, store=store,
                             title="map", unit="blocks", total=sum(len(c) for c in chains))
    shape = (n2, n1)
    ipp = np.full(shape, np.nan)
    per = np.zeros(shape, int)
    lam = np.full(shape, np.nan)
    kind = np.full(shape, "", dtype=object)
    status = np.full(shape, "", dtype=object)
    runs = np.zeros(shape, int)
    for rec in results.values():
        for p in rec["points"]:
            at = (p["i2"], p["i1"])
            ipp[at] = p["impacts_per_period"]
            per[at] = p["period"] or 0
            lam[at] = math.nan if p["lambda1"] is None else p["lambda1"]
            kind[at], status[at], runs[at] = p["kind"], p["status"], p["periods_run"]
    names: list[str] = []
    label = np.zeros(shape, int)
    for i2 in range(n2):
        for i1 in range(n1):
            n = point_label(kind[i2, i1], per[i2, i1], ipp[i2, i1])
            if n not in names:
                names.append(n)
            label[i2, i1] = names.index(n)
    return ParameterMapResult(
        scenario=scenario.name, engine=engine, params=params,
        axes=(tuple(ax1.tolist()), tuple(ax2.tolist())),
        scenario_values=tuple(float(getattr(scenario.params, p)) for p in params),
        impacts_per_period=ipp, period=per, lambda1=lam, kind=kind, status=status,
        periods_run=runs, label=label, label_names=tuple(names), settings=settings,
        sweep=stats, store=None if store is None else str(store.path))
