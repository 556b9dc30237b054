"""The dynamics study (``mbxval dynamics``): Section 5's transitions on every engine, as a matrix.

For q1 ∈ [0.75, 0.7885] (Section 5, Fig. 4a/4c) each engine locates the transitions of
:data:`~.transitions.TRANSITIONS` by continuation or by sweep (:func:`.transitions.engine_plan`),
a compliant wall at each of its stiffnesses with the fitted order of convergence to the rigid
value; every cell of the engine × transition matrix holds a value or the stated reason why not.
The attractors' part (basin fractions of Figs. 5a/6a, Table 1's spectra) is
:func:`.attractors.attractors`, called once per engine when ``include_attractors``.

The cells run on the sweep machinery (:func:`~mbxval.comparisons.studies._execution.execute`:
local processes or Dask, a resumable store, progress), each within its time budget.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

from mbxval.engines import make_engine
from mbxval.reference import load_scenario

from .._execution import SweepOptions, execute, open_store
from .transitions import (
    QUICK,
    TRANSITIONS,
    convergence_order,
    engine_plan,
    locate,
    reference_orbit,
)

__all__ = ["DynamicsSettings", "DynamicsResult", "dynamics"]

#: the rigid engine every difference is taken from
RIGID = "reference"


@dataclass(frozen=True)
class DynamicsSettings:
    """The numbers of the study.  budget: seconds per cell (engine × transition × stiffness),
    past which the cell's status is 'time budget exceeded'; locate_tol: of every located
    transition; rtol: of every period map (DOPRI5 or the engine's default integrator);
    tangent_eps: the perturbation tangent's step; sweep_points, sweep_tol: the sweep's grid
    over a window and its bisection width."""

    budget: float = 600.0
    locate_tol: float = 1e-8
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
    plans: how each engine was studied; reference_values: the rigid reference's located values
    (this run), from which every difference is taken; orders: (engine, transition) -> the fitted
    order against contact time; left_out: what ``quick`` (or a missing part) leaves out."""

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

    def cell(self, engine: str, transition: str) -> dict:
        """The matrix's cell: value (a compliant wall's at its stiffest setting), difference from
        the reference's value, method, order with its band, or the reason there is none."""
        spec = next(s for s in TRANSITIONS if s.key == transition)
        recs = [r for r in self.records if r["engine"] == engine and r["transition"] == transition]
        ref = self.reference_values.get(transition)
        out = {"orbit": spec.orbit, "kind": spec.kind, "method": self.plans[engine]["method"],
               "reference_value": ref, "value": None, "difference": None, "reason": ""}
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
        return {"study": "dynamics", "range": [0.75, 0.7885], "quick": self.quick,
                "reference": RIGID, "reference_values": dict(self.reference_values),
                "engines": engines, "left_out": list(self.left_out),
                "records": [dict(r) for r in self.records], "wall_time": self.wall_time}

    def to_xarray(self):
        """The matrix (engine × transition: value, difference, reference value, order and its
        band; method and reason as strings) and the cells run (record: engine, transition,
        setting value, contact time, value, status, wall time)."""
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


def _tasks(engines, specs, plans, orbits, s: DynamicsSettings, quick: bool):
    orbit_settings = {"rtol": s.rtol, "tangent_eps": s.tangent_eps, "tangent_scheme": "central"}
    items, left = [], []
    for e in engines:
        plan = plans[e]
        if quick and e != RIGID and (plan["compliant"] or plan["method"] == "sweep"):
            left.append(f"{e}: {'compliant wall' if plan['compliant'] else 'sweep'} not run in "
                        "--quick (the full study runs it)")
            continue
        for spec in specs:
            values = plan["values"] if plan["compliant"] else [None]
            for v in values:
                options = {} if v is None else {plan["setting"]: v}
                task = {"engine": e, "transition": spec.key, "method": plan["method"],
                        "options": options, "setting_value": v, "orbit": orbits[spec.key],
                        "budget": s.budget, "orbit_settings": orbit_settings,
                        "locate_tol": s.locate_tol, "predict": plan["compliant"],
                        "sweep": {"points": s.sweep_points, "tol": s.sweep_tol}}
                items.append((f"{e}/{spec.key}/{v}", task))
    return items, left


def _contact_times(engines, plans) -> dict:
    """engine -> {setting value: the compliant wall's contact time there (unit effective mass)}."""
    out = {}
    sc = load_scenario(TRANSITIONS[0].seed)
    for e in engines:
        if plans[e]["compliant"]:
            out[e] = {str(v): make_engine(e, sc, **{plans[e]["setting"]: v}).contact_duration()
                      for v in plans[e]["values"]}
    return out


def dynamics(engines=None, *, quick: bool = False, run: SweepOptions | None = None,
             settings: DynamicsSettings | None = None, transitions=None,
             include_attractors: bool = True) -> DynamicsResult:
    """Section 5's transitions (and, with ``include_attractors``, the attractors) on ``engines``.

    engines: names (default every available engine; the reference is always run, first: its
    values are the differences' origin); quick: the transitions of :data:`~.transitions.QUICK`
    and no compliant walls or sweeps (stated in ``left_out``); transitions: keys of
    :data:`~.transitions.TRANSITIONS` to run instead; run: where the cells run (their store,
    resume, progress).
    """
    from mbxval.engines import available_engines
    t0 = time.perf_counter()
    run = run or SweepOptions()
    s = settings or DynamicsSettings()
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
    items, left = _tasks(engines, specs, plans, orbits, s, quick)
    if quick:
        left.insert(0, "transitions other than " + ", ".join(QUICK) + " not run in --quick")
    config = {"study": "dynamics", "settings": dataclasses.asdict(s), "keys": sorted(k for k, _ in items)}
    store = open_store(run, study="dynamics", config=config, scenario="q1-0750-07885")
    results, _ = execute(locate, items=items, run=run, store=store, title="dynamics",
                         unit="transitions", total=len(items))
    records = tuple(results[k] for k, _ in items if k in results)
    ref_values = {r["transition"]: r["value"] for r in records
                  if r["engine"] == RIGID and r["value"] is not None}
    ctimes = _contact_times([e for e in engines if any(r["engine"] == e for r in records)], plans)
    orders = {}
    for e, times in ctimes.items():
        for spec in specs:
            if spec.key not in ref_values:
                continue
            recs = [r for r in records if r["engine"] == e and r["transition"] == spec.key]
            orders[f"{e}|{spec.key}"] = convergence_order(
                [times.get(str(r["setting_value"])) for r in recs], [r["value"] for r in recs],
                ref_values[spec.key])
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
                          wall_time=time.perf_counter() - t0, attractors=att)
