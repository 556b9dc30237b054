"""Does an engine find the paper's attractors, with their stability?  (Figs. 5a, 6a; Table 1.)

On a chaotic system two correct engines' trajectories part after the predictability horizon;
what they must share is the attractors.  :func:`attractors` gives, for one engine,

* the basins of Figs. 5a (q1 = 0.75) and 6a (q1 = 0.7885) on an n x n grid of initial states
  (ψ1 = 0, ψ̇ = 0; :func:`~mbxval.comparisons.studies.sweeps.basins.basins`, recurrence early
  stopping), each attractor matched to the reference engine's on the same grid and its basin
  fraction compared within a binomial bound (:mod:`.basin_agreement`);
* Table 1's six columns of seven exponents (:mod:`.spectra`): Floquet exponents with a tangent
  sensitivity for the periodic ones, batch-means error bars for the chaotic ones, the
  difference from the reference engine's and the sum rule Σλ = mean contraction (Eq. 29-35).

Everything runs on the sweep machinery (:mod:`.._execution`: processes or Dask, resumable
stores, progress).  The reference engine's results are computed once per setting and cached
(:func:`reference_attractors`).

Budget.  What an engine gets is planned from its measured cost per forcing period c (a probe
of one impacting period and of one shooting period, :func:`probe_cost`) within ``budget``
single-core seconds per engine (quick 12 s, full 120 s: 12 engines on 2 cores take 1.2 / 12 min, plus the probes and the
reference's own runs).  Estimated costs: a periodic column 67 periods of shooting (4 Newton
steps from the reference's orbit, at most 6, and a second tangent: 13 runs of one period each,
at rtol 1e-12, as probed; quick: one step, 28 periods); the
basins 2 n² P c (P the reference's mean periods per feasible cell at that grid size: 15-20
from 8 x 8 up, 40 at 4 x 4, where fewer cells recognise an attractor found before); a chaotic
column (settle + N)(c_tangent + c) (c_tangent = 12 c for the central perturbations of
``spectra.CHAOTIC_TANGENT``), whose least (``MIN_PERIODS``) is kept aside before the basins
take their share, so that the two parts do not displace each other.  Measured on
2 cores shared with other jobs, under nice (s per impacting period at the engines' defaults,
a quiet and a busy moment): reference 0.0006, siconos-event-driven 0.005-0.017,
exudyn-minimal 0.025-0.047, siconos-moreau-jean 0.041-0.12, exudyn-redundant 0.043-0.081,
pinocchio 0.044-0.083, pybullet 0.055-0.16, drake-discrete 0.16-0.45, exudyn-penalty
0.23-0.34, mujoco 0.72-1.7, drake 1.1-2.3.
What does not fit gets a reason naming the measured cost.  Measured totals (all 12 engines,
2 workers, load average 4-7 on the 2 cores): quick 132 s (the reference's part 16 s), full
913 s (the reference's part 22 s; reports/dynamics/attractors-quick.json, -full.json).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from mbxval.engines import get_engine, make_engine
from mbxval.reference import load_scenario

from ...analysis.lyapunov import Spectrum, compare_spectra
from ...analysis.table1 import PAPER_TABLE1, PERIODIC_COLUMNS
from .._execution import SweepOptions, execute, open_store
from ..continuation.orbits import PERTURBATION_RUNS
from ..sweeps.basins import BasinSettings, basins
from .basin_agreement import compare_basins, compare_with_figure
from .spectra import (
    CHAOTIC_COLUMNS,
    CHAOTIC_TANGENT,
    SHOOT_RTOL,
    ColumnTask,
    column_record,
    tangent_reason,
)

__all__ = ["FIGURES", "Plan", "AttractorsResult", "attractors", "reference_attractors", "plan",
           "probe_cost"]

#: figure -> the scenario whose parameters it is drawn at (the initial states are the grid's)
FIGURES = {"fig5a": "paper-q0750-green", "fig6a": "paper-q07885-green"}
#: per engine, single-core seconds; grid sizes and chaotic averaging periods, most and least
BUDGET = {True: 12.0, False: 120.0}
MAX_RESOLUTION = {True: 8, False: 20}
MIN_RESOLUTION = 4
#: the grid sizes tried, largest first (a smaller grid needs more periods per cell: fewer of
#: its cells recognise an attractor an earlier wave found)
RESOLUTIONS = {True: (8, 6, 4), False: (20, 16, 12, 10, 8, 6, 4)}
MAX_PERIODS = {True: 200, False: 1500}
MIN_PERIODS = 50
SETTLE = 10
#: periods of one periodic column's shooting (see the module docstring), quick and full
SHOOT_PERIODS = {True: 28, False: 67}
#: shooting steps at most: quick, one (the monodromy at the reference's orbit state, the
#: engine's residual there reported); full, six (converged on the engine's own orbit)
NEWTON_STEPS = {True: 1, False: 6}
#: the basins' cell settings: no exponents of non-periodic attractors (the spectra are
#: Table 1's, computed separately), so a non-periodic attractor stays 'non-periodic'
CELL_SETTINGS = BasinSettings(exponent_periods=0)


@dataclass(frozen=True)
class Plan:
    """What one engine runs within its budget; ``reasons``: what it does not, and why."""

    resolution: int | None
    periodic: tuple[str, ...]
    chaotic_periods: int | None
    cost_per_period: float
    shooting_cost_per_period: float
    estimated_seconds: float
    budget_seconds: float
    reasons: dict

    def to_dict(self) -> dict:
        return dataclasses.asdict(self) | {"periodic": list(self.periodic)}


def probe_cost(engine: str, options: dict | None = None) -> tuple[float, float]:
    """Seconds per forcing period of ``engine``, (c, c_shooting): c at its defaults on the
    hyperchaotic attractor of Fig. 5b (4.3 impacts per period; a fifth of a period to warm up,
    one timed), c_shooting a restart at the shooting's settings (DOPRI5 at rtol 1e-12 where
    the engine has it) over one period of the orbit of column 6b (4 impacts), as the
    perturbation tangent runs it."""
    sc = load_scenario(CHAOTIC_COLUMNS["5b/c"])
    eng = make_engine(engine, sc, **(options or {}))
    flow = eng.flow(np.array([0.0, 1.92, 1.93, 0.0, 0.0, 0.0]), 0.0)
    flow.advance(0.2 * sc.period)
    start = time.perf_counter()
    flow.advance(1.2 * sc.period)
    cost = time.perf_counter() - start
    sc = load_scenario(PERIODIC_COLUMNS["6b"])
    tight = make_engine(engine, sc.with_run(integrator="dopri5", rtol=SHOOT_RTOL,
                                            atol=SHOOT_RTOL * 0.1, event_tol=1e-12),
                        **(options or {}))
    tight.advance(sc.x0, 0.0, 0.1 * sc.period)
    start = time.perf_counter()
    tight.advance(sc.x0, 0.0, sc.period)
    return cost, time.perf_counter() - start


def plan(engine: str, cost: float, *, quick: bool, shooting_cost: float | None = None,
         periods_per_cell=20.0, budget: float | None = None,
         reference: dict | None = None) -> Plan:
    """The parts of the study ``engine`` runs at ``cost`` s per period within ``budget``
    (greedy: the periodic columns, then the largest grid of :data:`RESOLUTIONS` that fits 60 %
    of what is left, then the chaotic columns); ``periods_per_cell``: a number or a function
    of the grid size; ``reference``: the reference's column records (which columns impact)."""
    budget = BUDGET[quick] if budget is None else float(budget)
    cls = get_engine(engine)
    reasons, left = {}, budget
    tight = (cost * cls.relative_work({"integrator": "dopri5", "rtol": SHOOT_RTOL},
                                      load_scenario(PERIODIC_COLUMNS["6b"]))
             if shooting_cost is None else float(shooting_cost))
    periodic = []
    for col in sorted(PERIODIC_COLUMNS, key=lambda c: _impacts(reference, c)):
        why = tangent_reason(engine, _impacts(reference, col) > 0)
        est = SHOOT_PERIODS[quick] * tight
        if why is None and est > left:
            why = f"estimated {est:.0f} s (at {tight:.3g} s per period) > the {left:.0f} s left"
        if why:
            reasons[col] = why
            continue
        periodic.append(col)
        left -= est

    def cell_cost(n):  # both figures' feasible cells at the reference's periods per cell
        per = periods_per_cell(n) if callable(periods_per_cell) else float(periods_per_cell)
        return 2 * per * cost
    # runs a period of the chaotic columns' tangent besides the nominal one (CHAOTIC_TANGENT)
    tangent = cost * (1 if "variational" in cls.capabilities.spectra
                      else PERTURBATION_RUNS[CHAOTIC_TANGENT["scheme"]] - 1)
    why = tangent_reason(engine, True)
    least = 2 * (MIN_PERIODS + SETTLE) * (tangent + cost)   # the chaotic columns' least
    room = left - least if why is None and least < left else left
    n = next((m for m in RESOLUTIONS[quick] if m * m * cell_cost(m) <= 0.6 * room), None)
    if n is None:
        m = MIN_RESOLUTION
        reasons["basins"] = (f"a {m}x{m} grid of both figures takes ~{m * m * cell_cost(m):.0f} s "
                             f"({cost:.3g} s per period, {cell_cost(m) / (2 * cost):.0f} periods "
                             f"per cell) > {0.6 * room:.0f} s")
    else:
        left -= n * n * cell_cost(n)
    N = int(left / (2 * (tangent + cost))) - SETTLE
    N = min(MAX_PERIODS[quick], N)
    if why is None and N < MIN_PERIODS:
        why = (f"{MIN_PERIODS} periods of both chaotic columns take "
               f"~{2 * (MIN_PERIODS + SETTLE) * (tangent + cost):.0f} s "
               f"({tangent + cost:.3g} s per period) > the {left:.0f} s left")
    if why:
        reasons.update({c: why for c in CHAOTIC_COLUMNS})
        N = None
    else:
        left -= 2 * (N + SETTLE) * (tangent + cost)
    return Plan(resolution=n, periodic=tuple(periodic), chaotic_periods=N,
                cost_per_period=cost, shooting_cost_per_period=tight,
                estimated_seconds=budget - left, budget_seconds=budget,
                reasons=reasons)


def _impacts(reference: dict | None, column: str) -> float:
    rec = (reference or {}).get(column) or {}
    return float(rec.get("impacts_per_period", 0.0) or 0.0)


def _store_run(run: SweepOptions, part: str) -> SweepOptions:
    """``run`` with its store template made distinct per part ({hash} of the part's settings)."""
    if run.store is None:
        return run
    s = str(run.store)
    if "{hash}" not in s:
        stem, dot, ext = s.rpartition(".")
        s = f"{stem}-{part}-{{hash}}.{ext}" if dot else f"{s}-{part}-{{hash}}"
    return dataclasses.replace(run, store=s)


def _spectra(engine: str, options: dict, tasks: list[ColumnTask], run: SweepOptions) -> dict:
    config = {"study": "attractors-spectra", "engine": engine, "options": options,
              "tasks": [dataclasses.asdict(t) for t in tasks]}
    run = _store_run(run, "spectra")
    store = open_store(run, study="attractors-spectra", config=config, scenario=engine)
    results, _ = execute(column_record, items=[(t.column, t) for t in tasks], run=run,
                         store=store, title=f"spectra {engine}", unit="columns",
                         total=len(tasks))
    return results


def _basins(engine: str, options: dict, n: int, run: SweepOptions) -> dict:
    return {fig: basins(load_scenario(name), resolution=(n, n), engine=engine, options=options,
                        settings=CELL_SETTINGS, run=_store_run(run, f"basins-{fig}"))
            for fig, name in FIGURES.items()}


#: the engine every other is compared with
REFERENCE = "reference"


@functools.lru_cache(maxsize=4)
def _reference_spectra(quick: bool, workers: int | None) -> tuple[dict, dict]:
    run = SweepOptions(workers=workers, progress=False)
    tasks = []
    for col, name in PERIODIC_COLUMNS.items():
        sc = load_scenario(name)
        tasks.append(ColumnTask(col, REFERENCE, {}, x0=tuple(sc.x0),
                                transient=0 if col == "6d" else 300))
    for col, name in CHAOTIC_COLUMNS.items():
        sc = load_scenario(name)
        t0 = sc.lyapunov.t_transient
        x0 = make_engine(REFERENCE, sc).advance(sc.x0, sc.t0, t0)
        tasks.append(ColumnTask(col, REFERENCE, {}, x0=tuple(x0.tolist()), t0=t0,
                                settle=SETTLE, periods=MAX_PERIODS[quick]))
    return _spectra(REFERENCE, {}, tasks, run), {t.column: t for t in tasks}


@functools.lru_cache(maxsize=8)
def _reference_basins(n: int, workers: int | None) -> dict:
    return _basins(REFERENCE, {}, n, SweepOptions(workers=workers, progress=False))


def reference_attractors(quick: bool = False, resolutions: tuple[int, ...] = (),
                         workers: int | None = None) -> dict:
    """The reference engine's spectra (``spectra``: column -> record; ``tasks``: where each
    chaotic column starts) and basin maps (``basins``: n -> figure -> :class:`BasinsResult`)
    at the grid sizes ``resolutions`` and the largest of ``quick``, each computed once per
    process (cached)."""
    spectra, tasks = _reference_spectra(bool(quick), workers)
    ns = sorted({int(n) for n in resolutions} | {MAX_RESOLUTION[bool(quick)]})
    return {"spectra": spectra, "tasks": tasks,
            "basins": {n: _reference_basins(n, workers) for n in ns}}


@dataclass(frozen=True)
class AttractorsResult:
    """One engine's attractors (:func:`attractors`): ``basins`` figure -> comparison dict,
    ``spectra`` one dict per Table 1 column, ``plan`` what ran, ``status`` 'ok' (all of it),
    'partial', 'skipped' (nothing fits the budget or has a usable tangent) or 'failed',
    ``reasons`` part -> why it was not computed."""

    engine: str
    quick: bool
    basins: dict
    spectra: tuple
    plan: Plan
    status: str
    reasons: dict
    wall_time: float

    def to_dict(self) -> dict:
        return {"engine": self.engine, "quick": self.quick, "basins": self.basins,
                "spectra": list(self.spectra), "plan": self.plan.to_dict(),
                "status": self.status, "reasons": self.reasons, "wall_time": self.wall_time}

    def summary(self) -> dict:
        """The numbers a reader compares, per engine (a compact :meth:`to_dict`): the plan and
        its measured cost, per figure the fractions, the reference's and the agreement, per
        column the exponents, error bars, differences from the reference and the sum rule."""
        from .dataset import summarize
        return summarize(self.to_dict())

    def to_xarray(self):
        """The result as an :class:`xarray.Dataset` (NetCDF-writable): the spectra by
        (column, exponent), the basin fractions by (figure, attractor); the full
        :meth:`to_dict` in the attribute ``result_json``."""
        from .dataset import to_dataset
        return to_dataset(self.to_dict())


def _column_entry(col: str, rec: dict | None, ref: dict, why: str | None) -> dict:
    q1, label, printed = PAPER_TABLE1[col]
    out = {"column": col, "q1": q1, "attractor": label, "paper_bits": list(printed),
           "reference": ref.get("exponents"), "reference_error": ref.get("error")}
    if why or rec is None:
        return out | {"status": "not computed", "reason": why or "not planned"}
    if rec.get("status") != "ok":
        return out | {"status": "failed", "reason": rec.get("message", "")}
    lam, err = np.array(rec["exponents"], float), np.array(rec["error"], float)
    out |= {k: rec[k] for k in ("exponents", "error", "error_kind", "method", "residual",
                                 "impacts_per_period", "sum_check", "wall_time") if k in rec}
    out["status"] = "ok"
    if ref.get("status") == "ok":
        a = Spectrum.from_dict({"exponents": ref["exponents"], "stderr": ref["error"]})
        b = Spectrum.from_dict({"exponents": lam, "stderr": err})
        cmp = compare_spectra(a, b, floor=1e-6)
        out |= {"difference": cmp["difference"], "sigma": cmp["sigma"],
                "max_sigma": cmp["max_sigma"]}
    return out


def attractors(engine: str, *, options: dict | None = None, quick: bool = False,
               run: SweepOptions | None = None, budget: float | None = None,
               reference: dict | None = None) -> AttractorsResult:
    """Basins (Figs. 5a, 6a) and Table 1's spectra of ``engine``, compared with the reference.

    options: the engine's options; quick: the quick study's sizes (8x8 grids at most, 200
    averaging periods) instead of the full one's (20x20, 1500); run: parallelism, store,
    resume, progress (None: :class:`SweepOptions` defaults); budget: single-core seconds
    for this engine (default: quick 12, full 120); reference: :func:`reference_attractors`'
    result to reuse (default: computed, cached).
    """
    start = time.perf_counter()
    run = run or SweepOptions()
    options = dict(options or {})
    ref = reference or reference_attractors(quick, workers=run.workers)
    ref_cols = ref["spectra"]
    n_max = MAX_RESOLUTION[quick]

    def per_cell(n):  # the reference's mean periods per feasible cell, times the feasible share
        maps = ref["basins"].get(n) or _reference_basins(n, run.workers)
        return max(float(np.mean([b.mean_periods_per_cell * (1.0 - b.infeasible_fraction)
                                  for b in maps.values()])), 10.0)
    try:
        cost, shooting = probe_cost(engine, options)
    except Exception as exc:
        msg = f"the cost probe failed: {type(exc).__name__}: {exc}"
        p = Plan(None, (), None, math.nan, math.nan, 0.0,
                 BUDGET[quick] if budget is None else budget, {"all": msg})
        return AttractorsResult(engine, quick, {}, (), p, "failed", {"all": msg},
                                time.perf_counter() - start)
    p = plan(engine, cost, quick=quick, shooting_cost=shooting, periods_per_cell=per_cell,
             budget=budget, reference=ref_cols)
    if engine == REFERENCE:  # the reference gets the most the study asks
        p = dataclasses.replace(p, resolution=n_max, periodic=tuple(PERIODIC_COLUMNS),
                                chaotic_periods=MAX_PERIODS[quick], reasons={})
    tasks = []
    for col in p.periodic:
        r = ref_cols.get(col, {})
        if r.get("status") == "ok":
            tasks.append(ColumnTask(col, engine, options, x0=tuple(r["x"]),
                                    newton_steps=NEWTON_STEPS[quick]))
    if p.chaotic_periods:
        for col in CHAOTIC_COLUMNS:
            t = ref["tasks"][col]
            tasks.append(dataclasses.replace(t, engine=engine, options=options,
                                             periods=p.chaotic_periods))
    own = engine == REFERENCE and not options  # the reference's own results, reused
    got = ref_cols if own else _spectra(engine, options, tasks, run) if tasks else {}
    spectra = tuple(_column_entry(col, got.get(col), ref_cols.get(col, {}), p.reasons.get(col))
                    for col in PAPER_TABLE1)
    basin_out = {}
    if p.resolution:
        n = p.resolution
        ref_maps = ref["basins"].get(n) or _reference_basins(n, run.workers)
        maps = ref_maps if own else _basins(engine, options, n, run)
        for fig, res in maps.items():
            cmp = compare_basins(res, ref_maps[fig])
            basin_out[fig] = {"resolution": [n, n], **cmp,
                              "figure": compare_with_figure(res, fig),
                              "mean_periods_per_cell": res.mean_periods_per_cell,
                              "cell_seconds": res.sweep.wall_time * max(res.sweep.workers, 1)
                              / max(res.sweep.ran, 1)}
    reasons = dict(p.reasons)
    reasons.update({s["column"]: s["reason"] for s in spectra if s["status"] == "failed"})
    done = [s for s in spectra if s["status"] == "ok"]
    failed = any(s["status"] == "failed" for s in spectra)
    status = ("ok" if not reasons else "partial" if done or basin_out
              else "failed" if failed else "skipped")
    return AttractorsResult(engine, quick, basin_out, spectra, p, status, reasons,
                            time.perf_counter() - start)

