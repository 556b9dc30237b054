"""The dynamics study (``mbxval dynamics``): Section 5's transitions on every engine, as a matrix.

For q1 ∈ [0.75, 0.7885] (Section 5, Fig. 4a/4c) each engine locates the transitions of
:data:`~.transitions.TRANSITIONS` by continuation or by sweep (:func:`.transitions.engine_plan`),
a compliant wall at each of its stiffnesses with the fitted order of convergence to the rigid
value; every cell of the engine × transition matrix holds a value or the stated reason why not.
The attractors' part (basin fractions of Figs. 5a/6a, Table 1's spectra) is
:func:`.attractors.attractors`, called once per engine when ``include_attractors``.

The cells run on the sweep machinery (:func:`~mbxval.comparisons.studies._execution.execute`:
local processes or Dask, a resumable store, progress), each within its time budget, and the
budget buys the cells that can finish.  A continuation cell projects its own time as it runs
(:class:`.transitions.OverBudget`): the work left -- the periods of maps and tangent maps the
reference's own location of the transition through its perturbation tangent integrated
(:func:`_perturbation_work`) -- at the cell's measured seconds per period, and stops as 'over
budget', with the projection, as soon as it exceeds the budget; before it runs, that work at
one probed period map of the engine (:func:`_flow_rates`) past twice the budget, and it is not
run.  A sweep engine's cost per period is probed first (:func:`.attractors.probe_cost`), and a
sweep cell whose estimate (:func:`_estimate`: that cost × :func:`.transitions.cell_periods`)
exceeds the budget is not run; a cell not run says 'over budget' with the estimate.  A sweep
engine's differences are taken from the reference's own sweep of the same window
(:attr:`DynamicsResult.sweep_reference_values`), not from its continuation values: the sweep's
bias is the method's, not the engine's.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

from mbxval.engines import make_engine
from mbxval.reference import load_scenario

from .._execution import SweepOptions, execute, open_store
from ..continuation.orbits import PERTURBATION_RUNS, OrbitSettings, PeriodMaps, period_map
from .transitions import (
    QUICK,
    TRANSITIONS,
    cell_periods,
    convergence_order,
    engine_plan,
    locate,
    reference_orbit,
    transition_spec,
)

__all__ = ["DynamicsSettings", "DynamicsResult", "dynamics", "QUICK_SETTINGS"]

#: the rigid engine every difference is taken from
RIGID = "reference"
#: what ``--quick`` changes in :class:`DynamicsSettings`: period maps at rtol 1e-10 for its two
#: period-1 transitions, which it locates there as at 1e-12 (the four perturbation-tangent
#: engines within 6.6e-10 of the reference, ``reports/dynamics``); not the period-5 and -7
#: orbits, whose 5 or 7 periods compound a map's error: Siconos event-driven misses the
#: period-7 Neimark-Sacker point at 1e-10 and locates it within 4e-8 at 1e-12
QUICK_SETTINGS = {"rtol": 1e-10}


@dataclass(frozen=True)
class DynamicsSettings:
    """The numbers of the study.  budget: seconds per cell (engine × transition × stiffness),
    past which the cell's status is 'time budget exceeded' (a cell projected or estimated
    beyond it stops or is not run: 'over budget', with the projection); locate_tol: of every
    located transition; rtol: of every period map (DOPRI5 or the engine's default integrator);
    tangent_eps: the perturbation tangent's step; sweep_points, sweep_tol: the sweep's grid
    over a window and its bisection width.

    The defaults follow from what the study checks, the rigid engines' agreement to 1e-6
    (issue #21): each transition located to a tenth of that, on period maps at rtol 1e-12,
    where the perturbation tangent's step ε = 1e-5 is derived (``OrbitSettings``: its error
    ~4e-8 on blue).  ``--quick``'s two period-1 transitions run at :data:`QUICK_SETTINGS`."""

    budget: float = 120.0
    locate_tol: float = 1e-7
    rtol: float = 1e-12
    tangent_eps: float = 1e-5
    sweep_points: int = 12
    sweep_tol: float = 1e-6

    def __post_init__(self):
        for name in ("budget", "locate_tol", "rtol", "tangent_eps", "sweep_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        if int(self.sweep_points) < 2:
            raise ValueError(f"sweep_points: need at least 2, got {self.sweep_points!r}")


@dataclass(frozen=True)
class DynamicsResult:
    """What :func:`dynamics` found.  records: one per cell run (engine, transition, the
    compliant setting's value, method, status, value, precision, multipliers, wall time);
    plans: how each engine was studied; reference_values: the rigid reference's values located by
    continuation (this run), from which every difference of a continuation engine is taken;
    sweep_reference_values: the reference's values found by the same sweep (same classifier,
    grid and bisection), from which a sweep engine's differences are taken: what a sweep sees is
    the end of an attractor, late or early by the slow convergence near the transition, so only
    the same method on the reference separates an engine's error from the method's bias
    (``sweep_bias``: sweep minus continuation on the reference); orders: (engine, transition) -> the fitted
    order against contact time; left_out: what ``quick`` (or a missing part) leaves out;
    reference_perturbation: transition -> the reference's location through its perturbation
    tangent (the perturbation tangent's own error, and the work in periods a perturbation
    engine's cell is estimated by)."""

    engines: tuple[str, ...]
    transitions: tuple[str, ...]
    quick: bool
    plans: dict
    records: tuple[dict, ...]
    reference_values: dict
    contact_times: dict
    orders: dict
    left_out: tuple[str, ...]
    settings: dict
    wall_time: float
    attractors: dict = field(default_factory=dict)
    sweep_reference_values: dict = field(default_factory=dict)
    reference_perturbation: dict = field(default_factory=dict)

    def _records(self, engine: str, transition: str) -> list[dict]:
        """The cells run for the matrix's (engine, transition): the engine's own method's (the
        reference's sweep cells are the sweep engines' origin, not its row)."""
        method = self.plans[engine]["method"]
        return [r for r in self.records if r["engine"] == engine and r["transition"] == transition
                and r.get("method", method) == method]

    def origin(self, engine: str, transition: str) -> float | None:
        """The reference's value an engine's difference is taken from: by the engine's method."""
        if self.plans[engine]["method"] == "sweep":
            return self.sweep_reference_values.get(transition)
        return self.reference_values.get(transition)

    def cell(self, engine: str, transition: str) -> dict:
        """The matrix's cell: value (a compliant wall's at its stiffest setting), difference from
        the reference's value, method, order with its band, or the reason there is none."""
        spec = transition_spec(transition)
        recs = self._records(engine, transition)
        ref = self.origin(engine, transition)
        out = {"orbit": spec.orbit, "kind": spec.kind, "method": self.plans[engine]["method"],
               "reference_value": ref, "value": None, "difference": None, "reason": ""}
        if self.plans[engine]["method"] == "sweep":
            out["reference_continuation_value"] = self.reference_values.get(transition)
        if not recs:
            out["reason"] = ("not run in --quick (the full study locates it)" if self.quick
                             else "not run")
            return out
        order = self.plans[engine]["values"]   # from soft to stiff: the stiffest last
        recs.sort(key=lambda r: order.index(r["setting_value"]) if r.get("setting_value") in order
                  else -1)
        best = recs[-1]
        out["value"], out["status"] = best["value"], best["status"]
        out["precision"], out["multipliers"] = best.get("precision"), best.get("multipliers")
        if best["value"] is None:
            out["reason"] = f"{best['status']}: {best['message']}"
        elif ref is not None:
            out["difference"] = best["value"] - ref
        if self.plans[engine]["compliant"]:
            out["settings"] = [{"setting": self.plans[engine]["setting"],
                                "value": r.get("setting_value"),
                                "contact_time": self.contact_times.get(engine, {}).get(
                                    str(r.get("setting_value"))),
                                "transition": r["value"], "status": r["status"],
                                "wall_time": r["wall_time"]} for r in recs]
            out["order"] = self.orders.get(f"{engine}|{transition}")
        return out

    def to_dict(self) -> dict:
        engines = {}
        for e in self.engines:
            rows = [{"transition": t, **self.cell(e, t)} for t in self.transitions]
            plan = self.plans[e]
            engines[e] = {"settings": {**plan, **{k: v for k, v in self.settings.items()
                                                  if k != "engines"}},
                          "transitions": rows,
                          "wall_time": sum(r["wall_time"] for r in self.records
                                           if r["engine"] == e)}
            if e in self.attractors:
                engines[e]["attractors"] = self.attractors[e]
        bias = {t: v - self.reference_values[t] for t, v in self.sweep_reference_values.items()
                if t in self.reference_values}
        perturbed = {t: {"value": r["value"], "precision": r.get("precision"),
                         "difference": (None if r["value"] is None or t not in self.reference_values
                                        else r["value"] - self.reference_values[t]),
                         "periods": r.get("periods"), "wall_time": r["wall_time"],
                         "status": r["status"]}
                     for t, r in self.reference_perturbation.items()}
        return {"study": "dynamics", "range": [0.75, 0.7885], "quick": self.quick,
                "reference": RIGID, "reference_values": dict(self.reference_values),
                "reference_perturbation": perturbed,
                "sweep_reference_values": dict(self.sweep_reference_values), "sweep_bias": bias,
                "engines": engines, "left_out": list(self.left_out),
                "records": [dict(r) for r in self.records], "wall_time": self.wall_time}

    def to_xarray(self):
        """The matrix (engine × transition: value, difference, reference value, order and its
        band; method and reason as strings) and the cells run (record: engine, transition,
        setting value, contact time, value, its precision, the map noise a perturbation
        tangent's cell measured (``map_noise``), status, wall time)."""
        import numpy as np
        import xarray as xr

        def num(v):
            return math.nan if v is None else float(v)

        E, T = list(self.engines), list(self.transitions)
        cells = [[self.cell(e, t) for t in T] for e in E]
        grid = {k: (("engine", "transition"), np.array([[num(c.get(k)) for c in row]
                                                         for row in cells]))
                for k in ("value", "difference", "reference_value")}
        for k in ("order", "band"):
            grid[k] = (("engine", "transition"), np.array(
                [[num((c.get("order") or {}).get(k)) for c in row] for row in cells]))
        for k in ("method", "reason"):
            grid[k] = (("engine", "transition"), np.array([[str(c.get(k) or "") for c in row]
                                                            for row in cells], dtype=object))
        recs = self.records
        rec = {"record_engine": ("record", np.array([r["engine"] for r in recs], dtype=object)),
               "record_transition": ("record", np.array([r["transition"] for r in recs],
                                                        dtype=object)),
               "record_setting_value": ("record", np.array([num(r.get("setting_value"))
                                                            for r in recs])),
               "record_contact_time": ("record", np.array([num(self.contact_times.get(
                   r["engine"], {}).get(str(r.get("setting_value")))) for r in recs])),
               "record_value": ("record", np.array([num(r["value"]) for r in recs])),
               "record_precision": ("record", np.array([num(r.get("precision")) for r in recs])),
               "record_map_noise": ("record", np.array([num(r.get("noise")) for r in recs])),
               "record_status": ("record", np.array([r["status"] for r in recs], dtype=object)),
               "record_wall_time": ("record", np.array([r["wall_time"] for r in recs]))}
        return xr.Dataset({**grid, **rec}, coords={"engine": E, "transition": T},
                          attrs={"study": "dynamics", "quick": int(self.quick),
                                 "reference": RIGID, "left_out": "; ".join(self.left_out)})

    def to_netcdf(self, path) -> str:
        """Write :meth:`to_xarray` to ``path`` (NetCDF 4; written aside and moved into place)."""
        import os
        from pathlib import Path
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        self.to_xarray().to_netcdf(tmp, engine="netcdf4")
        os.replace(tmp, path)
        return str(path)


def _estimate(spec, plan: dict, options: dict, costs: dict, sweep_points: int = 12,
              work: dict | None = None, flow_rates: dict | None = None,
              budget: float = math.inf) -> tuple[float, str] | None:
    """(seconds, how) a cell is estimated to take before it runs, or None (it runs).

    A sweep cell: the engine's probed seconds per period at its defaults (:func:`.attractors.
    probe_cost`) × its relative work at ``options`` × :func:`.transitions.cell_periods`,
    compared with the budget.  A continuation cell: the seconds of one period map at its
    options (``flow_rates``, :func:`_flow_rates`) × the reference's
    work on it (``work``: periods of runs, and of tangent maps at their 13 runs each); one
    measurement, not yet the cell's own costs, so only an estimate past twice the budget is
    returned (the rule of a cell's projection from its first calls, :class:`.transitions.
    OverBudget`); below it the cell runs and projects its own time."""
    from mbxval.engines import get_engine
    if plan["method"] == "continuation":
        expected = _continuation_seconds(plan["engine"], options, work, flow_rates)
        if expected is None or expected[0] <= 2.0 * budget:
            return None
        est, rate, periods = expected
        return est, (f"{rate:.2g} s per period of its map × {periods:.0f} periods, the reference's "
                     "work on it through its perturbation tangent")
    probe = costs.get(plan["engine"])
    if probe is None:
        return None
    c = probe[0]
    rel = get_engine(plan["engine"]).relative_work(options, load_scenario(spec.seed)) if options else 1.0
    periods = cell_periods(spec, plan, sweep_points=sweep_points)
    return c * rel * periods, (f"{c:.2g} s per period" + (f" × {rel:.3g} (its work at "
                               f"{', '.join(f'{k} {v:g}' for k, v in options.items())})"
                               if options else "") + f" × {periods:.0f} periods")


def _continuation_seconds(engine: str, options: dict, work: dict | None,
                          flow_rates: dict | None) -> tuple[float, float, float] | None:
    """(seconds, s per period, periods) a continuation cell is expected to take: the engine's
    probed period map at ``options`` (:func:`_flow_rates`) × the reference's ``work`` (periods
    of runs, and of tangent maps at their central perturbation's runs each); None when either
    is unknown."""
    rate = (flow_rates or {}).get((engine, tuple(sorted(options.items()))))
    if rate is None or not work:
        return None
    periods = work["flow"] + PERTURBATION_RUNS["central"] * work["tangent"]
    return rate * periods, rate, periods


def _flow_rates(engines, plans, orbits, s: DynamicsSettings) -> dict:
    """(engine, options) -> seconds per period of a period map of blue's orbit (4 impacts per
    period, the study's commonest; the second of two maps, the first holding the engine's
    construction) at the cell's options, for the continuation engines: what :func:`_estimate`
    multiplies the reference's work by.  An engine whose map fails here has no rate (its
    cells run and say why)."""
    settings = OrbitSettings(**_orbit_settings(s))
    spec = transition_spec("blue NS")
    sc = load_scenario(spec.seed).with_params(q1=spec.start)
    x = orbits[spec.key]["state"] if spec.key in orbits else reference_orbit(spec)["state"]
    out = {}
    for e in engines:
        plan = plans[e]
        if e == RIGID or plan["method"] != "continuation":
            continue
        for v in (plan["values"] if plan["compliant"] else [None]):
            options = _cell_options(plan, v)
            maps = PeriodMaps(sc, e, options)
            try:
                period_map(sc.params, x, 1, settings, variational=False, maps=maps)
                t0 = time.perf_counter()
                period_map(sc.params, x, 1, settings, variational=False, maps=maps)
            except Exception:  # noqa: BLE001 - the cell's own run says why
                continue
            out[(e, tuple(sorted(options.items())))] = time.perf_counter() - t0
    return out


def _probe_costs(engines, plans) -> dict:
    """sweep engine -> (s per period at its defaults, s per period of a shooting run), probed
    here (:func:`.attractors.probe_cost`); an engine whose probe fails is left out (its cells
    run)."""
    from .attractors import probe_cost
    out = {}
    for e in engines:
        if e == RIGID or plans[e]["method"] != "sweep":
            continue
        try:
            out[e] = probe_cost(e)
        except Exception:  # noqa: BLE001 - a probe that fails: the cell's own run says why
            pass
    return out


def _cell_options(plan: dict, value) -> dict:
    """A cell's engine options: the engine's own for the study's maps (``Engine.dynamics_options``)
    and a compliant wall's options at ``value`` of its setting (the plan's ``rungs``; None: a
    rigid wall)."""
    if value is None:
        return dict(plan.get("options", {}))
    return {**plan.get("options", {}), **plan["rungs"][plan["values"].index(value)]}


def _orbit_settings(s: DynamicsSettings) -> dict:
    return {"rtol": s.rtol, "tangent_eps": s.tangent_eps, "tangent_scheme": "central"}


def _perturbation_work(specs, orbits, s: DynamicsSettings) -> dict:
    """transition -> the reference's location of it through its *perturbation* tangent (a
    cell's record, :func:`.transitions.locate`): its ``work`` (periods of maps and of tangent
    maps) is what a perturbation engine's cell runs (the same shooting, continuation and
    location steps: the work a cell projects its time by, at its own measured cost per
    period), its value against the variational one the perturbation tangent's own error."""
    out = {}
    for spec in specs:
        out[spec.key] = locate({"engine": RIGID, "transition": spec.key, "method": "continuation",
                                "options": {}, "orbit": orbits[spec.key], "budget": s.budget,
                                "orbit_settings": {**_orbit_settings(s), "tangent": "perturbation"},
                                "locate_tol": s.locate_tol})
    return out


def _tasks(engines, specs, plans, orbits, s: DynamicsSettings, quick: bool, costs: dict,
           work: dict, flow_rates: dict):
    """The cells to run (key, task), what ``quick`` leaves out, and the records of the cells
    not run because their estimate (:func:`_estimate`) exceeds the budget."""
    orbit_settings = _orbit_settings(s)
    items, left, skipped = [], [], {}
    sweeps = not quick and any(plans[e]["method"] == "sweep" for e in engines)
    for e in engines:
        plan = plans[e]
        if quick and e != RIGID and (plan["compliant"] or plan["method"] == "sweep"):
            left.append(f"{e}: {'compliant wall' if plan['compliant'] else 'sweep'} not run in "
                        "--quick (the full study runs it)")
            continue
        for spec in specs:
            values = plan["values"] if plan["compliant"] else [None]
            for v in values:
                options = _cell_options(plan, v)
                key = f"{e}/{spec.key}/{v}"
                est = (_estimate(spec, plan, options, costs, s.sweep_points, work.get(spec.key),
                                 flow_rates, s.budget) if e != RIGID else None)
                if est is not None and est[0] > s.budget:
                    skipped[key] = {"engine": e, "transition": spec.key, "orbit": spec.orbit,
                                    "kind": spec.kind, "method": plan["method"], "options": options,
                                    "setting_value": v, "status": "over budget", "value": None,
                                    "precision": None, "multipliers": None, "critical_abs": None,
                                    "estimate": est[0], "wall_time": 0.0,
                                    "message": f"not run: estimated {est[0]:.0f} s ({est[1]}) "
                                               f"over its budget of {s.budget:g} s"}
                    continue
                task = {"engine": e, "transition": spec.key, "method": plan["method"],
                        "options": options, "setting_value": v, "orbit": orbits[spec.key],
                        "budget": s.budget, "orbit_settings": orbit_settings,
                        "locate_tol": s.locate_tol, "predict": plan["compliant"],
                        "sweep": {"points": s.sweep_points, "tol": s.sweep_tol},
                        "estimate": None if est is None else est[0],
                        "work": None if e == RIGID else work.get(spec.key)}
                items.append((key, task))
                if e == RIGID and sweeps:   # the sweep engines' origin (DynamicsResult)
                    items.append((f"{e}/{spec.key}/sweep", {**task, "method": "sweep"}))
    return _longest_first(items, work, flow_rates, s), left, skipped


def _longest_first(items, work, flow_rates, s: DynamicsSettings):
    """The cells in the order the workers take them: by their expected seconds (capped at the
    budget), longest first, so that the last cell a worker takes is a short one and no worker
    waits long for another's (a longest-processing-time schedule; the order changes no
    result).  Expected: a continuation cell's :func:`_continuation_seconds`, a sweep cell's
    estimate, nothing known: the budget (a cell of an unprobed engine may be long)."""
    def expected(item):
        task = item[1]
        if task["engine"] == RIGID:
            return 0.0
        if task["method"] == "continuation":
            sec = _continuation_seconds(task["engine"], task["options"],
                                        work.get(task["transition"]), flow_rates)
            sec = None if sec is None else sec[0]
        else:
            sec = task["estimate"]
        return min(s.budget if sec is None else sec, s.budget)
    return sorted(items, key=expected, reverse=True)


def _cell_order(engines, specs):
    """Sort key of a cell's key 'engine/transition/setting': engines and transitions in the
    study's order."""
    e_idx = {e: i for i, e in enumerate(engines)}
    t_idx = {t.key: i for i, t in enumerate(specs)}

    def key(k: str):
        e, t, v = k.split("/", 2)
        return (e_idx.get(e, len(e_idx)), t_idx.get(t, len(t_idx)), v)
    return key


def _contact_times(engines, plans) -> dict:
    """engine -> {setting value: the compliant wall's contact time there (unit effective mass)}."""
    out = {}
    sc = load_scenario(TRANSITIONS[0].seed)
    for e in engines:
        if plans[e]["compliant"]:
            out[e] = {str(v): make_engine(e, sc, **r).contact_duration()
                      for v, r in zip(plans[e]["values"], plans[e]["rungs"])}
    return out


def dynamics(engines=None, *, quick: bool = False, run: SweepOptions | None = None,
             settings: DynamicsSettings | None = None, transitions=None,
             include_attractors: bool = True) -> DynamicsResult:
    """Section 5's transitions (and, with ``include_attractors``, the attractors) on ``engines``.

    engines: names (default every available engine; the reference is always run, first: its
    values are the differences' origin); quick: the transitions of :data:`~.transitions.QUICK`
    and no compliant walls or sweeps (stated in ``left_out``), at :data:`QUICK_SETTINGS` unless
    ``settings`` are given; transitions: keys of
    :data:`~.transitions.TRANSITIONS` to run instead; run: where the cells run (their store,
    resume, progress).
    """
    from mbxval.engines import available_engines
    t0 = time.perf_counter()
    run = run or SweepOptions()
    s = settings or DynamicsSettings(**(QUICK_SETTINGS if quick else {}))
    engines = list(dict.fromkeys([RIGID, *(engines or available_engines())]))
    keys = list(transitions) if transitions else ([k for k in QUICK] if quick
                                                  else [t.key for t in TRANSITIONS])
    known = [t.key for t in TRANSITIONS]
    for k in keys:
        if k not in known:
            raise ValueError(f"transitions: unknown {k!r} (known: {', '.join(known)})")
    specs = [t for t in TRANSITIONS if t.key in keys]
    plans = {e: engine_plan(e) for e in engines}
    orbits = {spec.key: reference_orbit(spec) for spec in specs}
    costs = _probe_costs([e for e in engines if not (quick and (plans[e]["compliant"] or
                                                                plans[e]["method"] == "sweep"))],
                         plans)
    perturbed = _perturbation_work(specs, orbits, s)
    work = {k: r["work"] for k, r in perturbed.items() if r["status"] == "ok"}
    rates = _flow_rates([e for e in engines if not (quick and plans[e]["compliant"])], plans,
                        orbits, s)
    items, left, skipped = _tasks(engines, specs, plans, orbits, s, quick, costs, work, rates)
    if quick:
        left.insert(0, "transitions other than " + ", ".join(QUICK) + " not run in --quick")
    config = {"study": "dynamics", "settings": dataclasses.asdict(s), "keys": sorted(k for k, _ in items),
              "options": {k: t["options"] for k, t in items}}
    store = open_store(run, study="dynamics", config=config, scenario="q1-0750-07885")
    results, _ = execute(locate, items=items, run=run, store=store, title="dynamics",
                         unit="transitions", total=len(items))
    done = {**results, **skipped}
    records = tuple(done[k] for k in sorted(done, key=_cell_order(engines, specs)))
    ref_values = {r["transition"]: r["value"] for r in records
                  if r["engine"] == RIGID and r["value"] is not None and r["method"] == "continuation"}
    sweep_ref = {r["transition"]: r["value"] for r in records
                 if r["engine"] == RIGID and r["value"] is not None and r["method"] == "sweep"}
    ctimes = _contact_times([e for e in engines if any(r["engine"] == e for r in records)], plans)
    orders = {}
    for e, times in ctimes.items():
        origin = sweep_ref if plans[e]["method"] == "sweep" else ref_values
        for spec in specs:
            if spec.key not in origin:
                continue
            recs = [r for r in records if r["engine"] == e and r["transition"] == spec.key]
            orders[f"{e}|{spec.key}"] = convergence_order(
                [times.get(str(r["setting_value"])) for r in recs], [r["value"] for r in recs],
                origin[spec.key])
    att = {}
    if include_attractors:
        from .attractors import attractors  # the attractors' part (basins, Table 1 spectra)
        for e in engines:
            att[e] = attractors(e, options={}, quick=quick, run=run).to_dict()
    else:
        left.append("attractors and basins not run (include_attractors=False)")
    return DynamicsResult(engines=tuple(engines), transitions=tuple(keys), quick=quick,
                          plans=plans, records=records, reference_values=ref_values,
                          contact_times=ctimes, orders=orders, left_out=tuple(left),
                          settings={**dataclasses.asdict(s), "engines": engines},
                          wall_time=time.perf_counter() - t0, attractors=att,
                          sweep_reference_values=sweep_ref, reference_perturbation=perturbed)
