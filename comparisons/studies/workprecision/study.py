"""The engine-choice study: work-precision of every engine, integrator and contact model against
a converged reference (``mbxval workprecision``).

:func:`workprecision` runs the configuration matrix of :mod:`.matrix` (one
table, :func:`.matrix.study_lines`) on the sweep machinery (local processes or Dask, a resumable JSON-lines
store, a progress bar); each task (:func:`.errors.run_task`) builds the
engine, times its run in CPU seconds and measures its errors against the yardstick, the
reference engine's DOPRI5 at rtol 1e-13.  The yardstick is shown converged by one more run a
decade looser (rtol 1e-12): their difference is its error floor, reported per scenario and
metric.  From the records (:mod:`.fits`): the fitted convergence orders
(:func:`fit_orders`, with their standard errors, 95% intervals and verdicts against theory),
the Pareto fronts (:func:`pareto_front`), the recommendations (:func:`recommend`: per ε and
engine the cheapest configuration reaching an impact-time error ε, or "cannot" with its
floor) and the checks (:func:`study_checks`); and

* :class:`WorkPrecisionResult`: ``to_dict()`` (the JSON summary), ``to_dataset()`` (an
  xarray Dataset, one ``config`` dimension with the configuration's settings as
  coordinates, errors over a ``metric`` dimension), :meth:`~WorkPrecisionResult.write`.

Cost: CPU seconds per unit of simulated (non-dimensional) time, ``time.process_time`` of
the worker around the run itself (not the engine's construction), after a warm-up run.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._execution import SweepOptions, execute
from .errors import METRICS, run_task
from .fits import (
    EPSILONS,
    PENALTY_SLOPE_TOL,
    dynamics_front,
    dynamics_orders,
    fit_order,
    fit_orders,
    pareto_front,
    recommend,
    spectrum_front,
    study_checks,
)
from .matrix import CHECK, KINDS, PLANS, YARDSTICK, Configuration, configurations, study_lines

__all__ = ["WorkPrecisionSettings", "WorkPrecisionResult", "workprecision", "plan_tasks",
           "fit_orders", "fit_order", "pareto_front", "recommend", "estimate_time", "EPSILONS",
           "QUICK_BUDGET", "FULL_BUDGET", "assemble", "study_checks", "PENALTY_SLOPE_TOL"]

#: wall-clock budgets (seconds): --quick and the full study (on 2 cores)
QUICK_BUDGET, FULL_BUDGET = 180.0, 1800.0
#: periods of the period map one transition's location integrates, for the time estimate (the
#: dynamics study's cells: 5-10 continuation points and the bisection, each a Newton shooting
#: with a 13-run central perturbation tangent; reports/dynamics/README.md)
LOCATION_PERIODS = 600


@dataclass(frozen=True)
class WorkPrecisionSettings:
    """What the study runs and how it measures (everything a record depends on).

    quick: the ``quick`` values of every line and no hyperchaotic scenario; engines,
    scenarios: only these (None: all available / all of the plan); epsilons: of the
    recommendation table; min_cpu, max_repeats: a run is repeated until its CPU time
    reaches min_cpu seconds (at most max_repeats times) and the mean taken;
    wall_clock_limit: of every run (seconds; a run that reaches it is a result with status
    TIME_LIMIT); match_window, contact_window: of the impact and contact-phase matching;
    lines, plans: the configuration table and the scenarios' plans (None: every engine's lines, :func:`study_lines`,
    :data:`PLANS` of :mod:`.matrix`; the tests pass small ones); kinds: only configurations of
    these kinds (:data:`.matrix.KINDS`; None: all); dynamics_budget: seconds of one
    transition's location (a dynamics configuration past it is an error naming the budget);
    dynamics_tol: the precision each transition is located to (far below the engines'
    errors, so that their convergence is measured above the locations' floor).
    """

    quick: bool = False
    engines: tuple | None = None
    scenarios: tuple | None = None
    epsilons: tuple = EPSILONS
    min_cpu: float = 0.1
    max_repeats: int = 200
    wall_clock_limit: float = 120.0
    match_window: float = 0.1
    contact_window: float = 0.5
    lines: tuple | None = None
    plans: dict | None = None
    kinds: tuple | None = None
    dynamics_budget: float = 900.0
    dynamics_tol: float = 1e-10

    @property
    def line_table(self) -> tuple:
        return study_lines() if self.lines is None else tuple(self.lines)

    @property
    def plan_table(self) -> dict:
        return PLANS if self.plans is None else dict(self.plans)

    def __post_init__(self):
        for name in ("min_cpu", "wall_clock_limit", "match_window", "contact_window",
                     "dynamics_budget", "dynamics_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        if not (isinstance(self.max_repeats, int) and self.max_repeats >= 1):
            raise ValueError(f"max_repeats: must be an integer >= 1, got {self.max_repeats!r}")
        if not self.epsilons or any(not (e > 0) for e in self.epsilons):
            raise ValueError(f"epsilons: must be positive numbers, got {self.epsilons!r}")
        if self.kinds is not None:
            bad = [k for k in self.kinds if k not in KINDS]
            if bad or not self.kinds:
                raise ValueError(f"kinds: {bad[0] if bad else 'none'!r} is not a kind of "
                                 f"configuration (known: {', '.join(KINDS)})")
        if self.scenarios is not None:
            unknown = [s for s in self.scenarios if s not in self.plan_table]
            if unknown:
                raise ValueError(f"scenarios: {unknown[0]!r} is not in the study (known: "
                                 f"{', '.join(self.plan_table)})")

    @property
    def budget(self) -> float:
        return QUICK_BUDGET if self.quick else FULL_BUDGET

    def measurement(self) -> dict:
        """What every record depends on (the store's settings; not which configurations run)."""
        return {"yardstick": YARDSTICK, "check": CHECK, "plans": {k: p.to_dict() for k, p in self.plan_table.items()},
                "min_cpu": self.min_cpu, "max_repeats": self.max_repeats,
                "wall_clock_limit": self.wall_clock_limit, "match_window": self.match_window,
                "contact_window": self.contact_window, "dynamics_budget": self.dynamics_budget,
                "dynamics_tol": self.dynamics_tol}

    def to_dict(self) -> dict:
        return {"quick": self.quick, "engines": self.engines, "scenarios": self.scenarios,
                "kinds": self.kinds, "epsilons": list(self.epsilons), **self.measurement()}

    def primary(self, scenario: str) -> str:
        """The scenario's primary error (of its orders and Pareto front)."""
        return self.plan_table[scenario].primary


def _plan(settings: WorkPrecisionSettings, scenario: str) -> dict:
    return {**settings.plan_table[scenario].to_dict(), "match_window": settings.match_window,
            "contact_window": settings.contact_window}


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:8]


def _task(settings, kind, scenario, engine, options) -> dict:
    return {"kind": kind, "scenario": scenario, "engine": engine,
            "options": {**options, "wall_clock_limit": settings.wall_clock_limit},
            "plan": _plan(settings, scenario), "yardstick": YARDSTICK, "min_cpu": settings.min_cpu,
            "max_repeats": settings.max_repeats, "budget": settings.dynamics_budget,
            "locate_tol": settings.dynamics_tol}


def _selected(settings) -> list[Configuration]:
    from mbxval.engines import available_engines
    engines = settings.engines if settings.engines is not None else tuple(available_engines())
    return configurations(quick=settings.quick, engines=engines, scenarios=settings.scenarios,
                          lines=settings.line_table, plans=settings.plan_table, kinds=settings.kinds)


def plan_tasks(settings: WorkPrecisionSettings) -> tuple[list, list]:
    """``(configs, items)``: the configurations run and the sweep's ``(key, task)`` items,
    the yardstick's floor runs (``floor|SCENARIO``), spectra and transitions (``yardstick|...``)
    first.  The yardstick of a transition is the reference engine at its default options, as
    in the dynamics study: the value every engine's difference there is taken from."""
    configs = _selected(settings)
    scenarios = list(dict.fromkeys(c.scenario for c in configs))
    items = []
    for sc in scenarios:
        items.append((f"floor|{sc}", _task(settings, "run", sc, "reference", CHECK)))
        if any(c.kind == "spectrum" and c.scenario == sc for c in configs):
            items.append((f"yardstick|spectrum|{sc}", _task(settings, "spectrum", sc, "reference", YARDSTICK)))
            items.append((f"floor|spectrum|{sc}", _task(settings, "spectrum", sc, "reference", CHECK)))
        if any(c.kind == "dynamics" and c.scenario == sc for c in configs):
            items.append((f"yardstick|dynamics|{sc}", _task(settings, "dynamics", sc, "reference", {})))
    for c in configs:
        items.append((f"{c.key}|{_digest(c.options)}", _task(settings, c.kind, c.scenario, c.line.engine,
                                                              c.options)))
    return configs, items


# ------------------------------------------------------------------ estimate --

def _unavailable(settings) -> dict:
    """{engine: why} of the registered engines the study did not run because their library is
    unavailable here (all of them, or of ``settings.engines``): never dropped silently."""
    from mbxval.engines import ENGINES, unavailable_reason
    names = settings.engines if settings.engines is not None else tuple(ENGINES)
    return {e: why for e in names for why in [unavailable_reason(e)] if why}


def _work(engine: str, options: dict, scenario) -> float:
    """Work per time unit of ``options`` relative to the engine's defaults: the engine's own
    step-count model (:meth:`mbxval.engines.Engine.relative_work`)."""
    from mbxval.engines import get_engine
    return get_engine(engine).relative_work(options, scenario)


def estimate_time(settings: WorkPrecisionSettings, *, workers: int) -> dict:
    """The study's estimated wall time on ``workers`` processes, from short timed runs here.

    For each engine and scenario the cheapest configuration of the set (by :func:`_work`)
    runs over the plan's probe span (at most 5 s of wall time); every
    configuration is then estimated as that cost × its relative work × its span, twice for
    rigid-wall engines (the energy balance's run), plus the engine's construction and warm-up
    (as measured in the probe).
    Returns {"seconds", "cpu_seconds", "workers", "probes": {engine|scenario: s per unit}}.
    """
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    configs = _selected(settings)
    plans = settings.plan_table
    probes, total = {}, 0.0
    scen = {}
    for c in configs:
        sc = scen.setdefault(c.scenario, load_scenario(c.scenario))
        key = f"{c.line.engine}|{c.scenario}"
        w = _work(c.line.engine, c.options, sc)
        if key not in probes or w < probes[key][1]:
            probes[key] = (c, w)
    cost, overhead = {}, {}
    for key, (c, w) in probes.items():
        sc = scen[c.scenario]
        span = min(plans[c.scenario].probe, plans[c.scenario].t_end)
        t0 = time.process_time()
        eng = make_engine(c.line.engine, sc, **{**c.options, "wall_clock_limit": 5.0})
        eng.run(sc.x0, sc.t0, [sc.t0 + 0.01], sc.t0 + 0.01)
        t1 = time.process_time()
        res = eng.run(sc.x0, sc.t0, [sc.t0 + span], sc.t0 + span)
        cost[key] = (time.process_time() - t1) / max(res.t_final - sc.t0, 1e-9) / w
        overhead[c.line.engine] = min(overhead.get(c.line.engine, math.inf), t1 - t0)
    from mbxval.engines import get_engine
    for c in configs:
        sc = scen[c.scenario]
        plan = plans[c.scenario]
        run = cost[f"{c.line.engine}|{c.scenario}"] * _work(c.line.engine, c.options, sc) * plan.t_end
        if c.kind == "spectrum":
            t_tr, periods = plan.spectrum
            run = cost[f"{c.line.engine}|{c.scenario}"] * _work(c.line.engine, c.options, sc) * (
                t_tr + 7 * periods * sc.period)
        if c.kind == "dynamics":   # a location: ~600 period maps (measured in the dynamics study)
            run = cost[f"{c.line.engine}|{c.scenario}"] * _work(c.line.engine, c.options, sc) * (
                LOCATION_PERIODS * sc.period)
            total += min(run, settings.dynamics_budget) + overhead[c.line.engine]
            continue
        rigid = "rigid" in get_engine(c.line.engine).capabilities.contact
        run = min(run, settings.wall_clock_limit) * (2.0 if rigid and c.kind == "run" else 1.0)
        total += max(run, settings.min_cpu) + overhead[c.line.engine]
    return {"seconds": total / max(1, workers), "cpu_seconds": total, "workers": workers,
            "configurations": len(configs), "probes": {k: v for k, v in cost.items()}}


# -------------------------------------------------------------- assembling --

def _num(v) -> float:
    if v is None:
        return math.nan
    if isinstance(v, str):
        return float(v)
    return float(v)


def _row(c: Configuration, record: dict, period: float) -> dict:
    line = c.line
    settings = {k: v for k, v in c.options.items() if k != "wall_clock_limit"}
    return {"kind": c.kind, "scenario": c.scenario, "engine": line.engine, "line": line.label,
            "integrator": c.options.get("integrator", _default_integrator(line.engine)),
            "param": line.param, "value": float(c.value), "axis": line.axis_name,
            "axis_value": line.axis_value(c.value, period), "settings": settings,
            "status": record.get("status", "error"), "message": record.get("message", ""),
            "cpu_per_time_unit": _num(record.get("cpu_per_time_unit")),
            "cpu_seconds": _num(record.get("cpu")), "wall_seconds": _num(record.get("wall")),
            "build_cpu_seconds": _num(record.get("build_cpu")), "repeats": record.get("repeats", 0),
            "errors": {m: _num(record.get("errors", {}).get(m)) for m in METRICS},
            "details": record.get("details", {}), "note": line.note}


def _default_integrator(engine: str) -> str:
    """The integrator a run of ``engine`` uses without an ``integrator`` option ("": the scenario's)."""
    from mbxval.engines import get_engine
    return get_engine(engine).default_integrator


def _spectrum_sigma(ref: dict, rec: dict) -> float:
    from ...analysis import Spectrum, compare_spectra
    if "exponents" not in ref or "exponents" not in rec:
        return math.nan
    a = Spectrum.from_dict({"exponents": ref["exponents"], "stderr": ref["stderr"]})
    b = Spectrum.from_dict({"exponents": [_num(v) for v in rec["exponents"]],
                            "stderr": [_num(v) for v in rec["stderr"]]})
    return float(compare_spectra(a, b)["max_sigma"])


def _transition_error(ref: dict, rec: dict) -> tuple[float, dict]:
    """|value − the yardstick's value| of a dynamics record, with its floor (the two bisection
    precisions: below it the difference is the locators', not the engine's)."""
    v, r = rec.get("value"), ref.get("value")
    det = {"transition": rec.get("transition"), "value": v, "precision": rec.get("precision"),
           "method": rec.get("method"), "yardstick_value": r}
    if v is None or r is None:
        return math.nan, det
    det["floor"] = _num(rec.get("precision")) + _num(ref.get("precision"))
    return abs(float(v) - float(r)), det


def assemble(configs: list, records: dict, settings: WorkPrecisionSettings) -> tuple[list, dict]:
    """``(rows, floors)`` from the sweep's records (``{key: record}``)."""
    from mbxval.reference import load_scenario
    periods = {s: load_scenario(s).period for s in dict.fromkeys(c.scenario for c in configs)}
    plans = settings.plan_table
    floors = {}
    for sc in periods:
        rec = records.get(f"floor|{sc}", {})
        floors[sc] = {m: _num(rec.get("errors", {}).get(m)) for m in METRICS}
        floors[sc]["cpu_per_time_unit"] = _num(rec.get("cpu_per_time_unit"))
        yd = records.get(f"yardstick|dynamics|{sc}")
        if yd:
            floors[sc]["dynamics"] = _num(yd.get("precision"))
            floors[sc]["dynamics_yardstick"] = {"transition": yd.get("transition"),
                                                "value": yd.get("value"),
                                                "precision": yd.get("precision"),
                                                "status": yd.get("status"),
                                                "message": yd.get("message")}
        ys, fl = records.get(f"yardstick|spectrum|{sc}"), records.get(f"floor|spectrum|{sc}")
        if ys and fl:
            floors[sc]["spectrum"] = _spectrum_sigma(ys, fl)
            floors[sc]["spectrum_yardstick"] = {"exponents": ys.get("exponents"), "stderr": ys.get("stderr")}
    rows = []
    for c in configs:
        rec = records[f"{c.key}|{_digest(c.options)}"]
        row = _row(c, rec, periods[c.scenario])
        row["t_state"] = plans[c.scenario].t_state
        if c.kind == "spectrum":
            ys = records.get(f"yardstick|spectrum|{c.scenario}", {})
            row["errors"]["spectrum"] = _spectrum_sigma(ys, rec)
            row["details"] = {"exponents": rec.get("exponents"), "stderr": rec.get("stderr"),
                              "method": rec.get("method")}
        if c.kind == "dynamics":
            row["errors"]["dynamics"], row["details"] = _transition_error(
                records.get(f"yardstick|dynamics|{c.scenario}", {}), rec)
        rows.append(row)
    return rows, floors


# ------------------------------------------------------------------ result --

@dataclass
class WorkPrecisionResult:
    """The study's outcome: one row per configuration, the yardstick's floors, fitted orders,
    Pareto fronts and recommendations (see the module docstring)."""

    rows: list
    floors: dict
    orders: list
    recommendations: list
    fronts: dict
    settings: WorkPrecisionSettings
    stats: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        confs = []
        for i, r in enumerate(self.rows):
            confs.append({**r, "index": i,
                          "pareto": any(i in f for f in self.fronts.get(r["scenario"], {}).values())})
        return {"study": "workprecision", "settings": self.settings.to_dict(), "configurations": confs,
                "floors": self.floors, "orders": self.orders, "recommendations": self.recommendations,
                "pareto": self.fronts, "checks": study_checks(self.floors, self.orders, self.settings.epsilons),
                "stats": self.stats, "engines_unavailable": _unavailable(self.settings),
                "netcdf": self.files.get("netcdf"), "summary": self.files.get("summary"),
                "figures": self.files.get("figures", [])}

    def to_dataset(self):
        """An xarray Dataset: dims ``config`` and ``metric``; the settings as coordinates."""
        return _dataset(self)

    def write(self, out, *, figures=(), command: str | None = None) -> dict:
        """``OUT/workprecision.nc``, ``OUT/summary.json`` and ``OUT/README.md`` (the tables and how
        they were made); ``figures``: the diagrams' files, drawn by the caller from
        :meth:`to_dict` (:func:`mbxval.comparisons.report.workprecision_figures`), listed in the
        summary.  Returns the summary written."""
        from ...runs.results_folder import provenance, write_json
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        nc = out / "workprecision.nc"
        self.files["netcdf"] = str(nc)
        self.files["summary"] = str(out / "summary.json")
        ds = self.to_dataset()
        tmp = nc.with_name(nc.name + ".tmp")
        ds.to_netcdf(tmp, engine="netcdf4", encoding=_encoding(ds))
        os.replace(tmp, nc)
        self.files["figures"] = [str(f) for f in figures]
        summary = self.to_dict()
        summary["provenance"] = provenance(timings={"total": self.stats.get("wall_time", math.nan)})
        if command:
            summary["provenance"]["command"] = command
        write_json(out / "summary.json", summary)
        from .text import workprecision_markdown
        (out / "README.md").write_text(workprecision_markdown(summary), encoding="utf-8")
        return summary


def _encoding(ds) -> dict:
    """NetCDF encoding: numbers deflated, strings as deflated char arrays (a third of the size of
    HDF5 variable-length strings; read back as str)."""
    enc = {}
    for name, var in ds.variables.items():
        if name in ds.dims and var.dtype.kind in "iu":
            continue
        if var.dtype.kind in "OU":
            enc[name] = {"dtype": "S1", "zlib": True, "complevel": 6}
        elif var.dtype.kind in "fiub":
            enc[name] = {"zlib": True, "complevel": 6}
    return enc


_SETTING_COORDS = ("steps_per_period", "rtol", "atol", "h0", "hmax", "stiffness", "timestep",
                   "contact_time", "steps_per_contact", "accuracy", "time_step")


def _dataset(res: WorkPrecisionResult):
    import xarray as xr
    rows = res.rows
    n = len(rows)
    coords = {"config": np.arange(n), "metric": list(METRICS)}
    for name in ("kind", "scenario", "engine", "line", "integrator", "axis", "status"):
        coords[name] = ("config", np.array([str(r[name]) for r in rows], dtype=object))
    coords["axis_value"] = ("config", np.array([r["axis_value"] for r in rows], float))
    for name in _SETTING_COORDS:
        coords[name] = ("config", np.array([float(r["settings"].get(name, math.nan)) for r in rows], float))
    err = np.array([[r["errors"][m] for m in METRICS] for r in rows], float).reshape(n, len(METRICS))
    pareto = np.zeros((n, len(METRICS)), bool)
    for fr in res.fronts.values():
        for metric, idx in fr.items():
            pareto[idx, METRICS.index(metric)] = True
    scen = list(res.floors)
    floor = np.array([[res.floors[s].get(m, math.nan) for m in METRICS] for s in scen], float)
    ds = xr.Dataset(
        {"error": (("config", "metric"), err),
         "pareto": (("config", "metric"), pareto),
         "cpu_per_time_unit": ("config", np.array([r["cpu_per_time_unit"] for r in rows], float)),
         "cpu_seconds": ("config", np.array([r["cpu_seconds"] for r in rows], float)),
         "wall_seconds": ("config", np.array([r["wall_seconds"] for r in rows], float)),
         "impacts_matched": ("config", np.array([r["details"].get("impacts_matched", -1) for r in rows], int)),
         "floor": (("floor_scenario", "metric"), floor.reshape(len(scen), len(METRICS)))},
        coords={**coords, "floor_scenario": np.array(scen, dtype=object)},
        attrs={"title": "mbxval work-precision study",
               "cost": "CPU seconds (time.process_time of the worker) per unit of non-dimensional time",
               "errors": "non-dimensional, against the reference engine's DOPRI5 at rtol 1e-13 "
                         "(inf: not reproduced, nan: not applicable)",
               "settings": json.dumps(res.settings.to_dict(), default=str),
               "orders": json.dumps(res.orders, default=str)})
    return ds


def workprecision(settings: WorkPrecisionSettings | None = None, *,
                  run: SweepOptions | None = None) -> WorkPrecisionResult:
    """Run the study (see the module docstring) and return its :class:`WorkPrecisionResult`."""
    from .._execution import open_store
    settings = settings or WorkPrecisionSettings()
    run = run or SweepOptions()
    configs, items = plan_tasks(settings)
    if not configs:
        raise ValueError("workprecision: no configuration to run (check the engines and scenarios)")
    store = open_store(run, study="workprecision", config=settings.measurement(),
                       scenario="quick" if settings.quick else "full")
    t0 = time.perf_counter()
    records, stats = execute(run_task, items=items, run=run, store=store, title="workprecision",
                             unit="runs", total=len(items))
    rows, floors = assemble(configs, records, settings)
    orders = fit_orders(rows, floors, lines=settings.line_table, primary=settings.primary)
    orders += dynamics_orders(rows, lines=settings.line_table)
    fronts = {}
    for sc in floors:
        fronts[sc] = {m: f for m in METRICS if m not in ("spectrum", "dynamics")
                      and (f := pareto_front(rows, sc, m))}
        if any(r["kind"] == "spectrum" and r["scenario"] == sc for r in rows):
            fronts[sc]["spectrum"] = spectrum_front(rows, sc)
        if any(r["kind"] == "dynamics" and r["scenario"] == sc for r in rows):
            fronts[sc]["dynamics"] = dynamics_front(rows, sc)
    recs = recommend(rows, settings.epsilons)
    st = stats.to_dict()
    st["wall_time"] = time.perf_counter() - t0
    return WorkPrecisionResult(rows=rows, floors=floors, orders=orders, recommendations=recs,
                               fronts=fronts, settings=settings, stats=st)
