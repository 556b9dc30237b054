"""How exudyn-penalty's contact phases converge to the rigid wall's, and what they cost.

:func:`penalty_contact_convergence` runs a scenario on a rigid engine and on exudyn-penalty at
several stiffnesses and pairs the contact phases (same point, nearest start): their start and
end errors, the final-state error, and the penalty runs' cost by mode (free flight, contact,
rest: simulated time, wall time, solver calls; see :mod:`.penalty`).  The measurements behind
the profile's choice of stiffness::

    python -m mbxval.engines.exudyn.convergence unequal-rods-collapse 1e4,1e5,1e6,1e7,1e8
    python -m mbxval.engines.exudyn.convergence two-point-contact 1e4,1e5,1e6,1e7,1e8 --rigid pinocchio
    python -m mbxval.engines.exudyn.convergence unequal-rods 1e4,1e5,1e6,1e7,1e8 --t-end 69.77

Nothing here evaluates the reference model (the rigid run is an engine's).
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from mbxval.reference.results import EngineError
from mbxval.reference.scenario import Scenario, load_scenario

from .engines import ExudynPenaltyEngine, _rigid_engine

__all__ = ["penalty_contact_convergence", "format_rows", "main"]

MODES = ("flight", "contact", "rest")


def penalty_contact_convergence(scenario: Scenario, stiffnesses, *, rigid=None, x0=None, t0=None,
                                t_end=None, **options) -> list[dict]:
    """One dict per stiffness k (non-dimensional) of exudyn-penalty against ``rigid`` (default:
    the reference engine if it builds, else exudyn-minimal), both from (x0, t0) to t_end:

    stiffness, stiffness_physical [N/m], status, phases (one per rigid phase: constraint,
    t_start, start_error, t_end, end_error -- signed, penalty minus rigid, None without a
    penalty phase of that point), penalty_phases (their number), final_error (max-norm of the
    final states), contacts (penalty contact records), max_contact_time (the largest nominal
    contact duration T_c met), cost ({mode: {time, wall, calls, wall_per_time}}), wall_time.
    ``options`` go to every penalty engine.
    """
    ks = [float(k) for k in stiffnesses]
    if not ks or any(not math.isfinite(k) or k <= 0 for k in ks):
        raise EngineError(f"penalty_contact_convergence: stiffnesses must be positive numbers, got {stiffnesses!r}")
    if not scenario.params.has_wall:
        raise EngineError(f"penalty_contact_convergence: scenario {scenario.name!r} has no wall")
    rigid = rigid or _rigid_engine(scenario)
    ref = rigid.simulate(x0=x0, t0=t0, t_end=t_end, dt_out=0.0)
    out = []
    for k in ks:
        pen = ExudynPenaltyEngine(scenario, stiffness=k, **options)
        r = pen.simulate(x0=x0, t0=t0, t_end=t_end, dt_out=0.0)
        phases = []
        for b in ref.contacts:
            same = [a for a in r.contacts if a.constraint == b.constraint]
            a = min(same, key=lambda c: abs(c.t_start - b.t_start)) if same else None
            phases.append({"constraint": b.constraint, "t_start": b.t_start, "t_end": b.t_end,
                           "start_error": None if a is None else a.t_start - b.t_start,
                           "end_error": None if a is None else a.t_end - b.t_end})
        st = r.stats
        cost = {m: {"time": st[f"time_{m}"], "wall": st[f"wall_{m}"], "calls": st[f"calls_{m}"],
                    "wall_per_time": st[f"wall_{m}"] / st[f"time_{m}"] if st[f"time_{m}"] > 0 else math.nan}
                for m in MODES}
        out.append({"stiffness": k, "stiffness_physical": pen.stiffness_physical, "status": r.status.name,
                    "phases": phases, "penalty_phases": len(r.contacts),
                    "final_error": float(np.max(np.abs(r.x_final - ref.x_final))) if r.status.ok else math.nan,
                    "contacts": len(r.impacts), "max_contact_time": st["max_contact_time"], "cost": cost,
                    "wall_time": st["wall_time"]})
    return out


def format_rows(rows) -> str:
    """A plain-text table of :func:`penalty_contact_convergence`'s rows."""
    lines = []
    for row in rows:
        cost = "  ".join(f"{m} {c['time']:.3g} u {c['wall']:.2f} s ({c['wall_per_time']:.3g} s/u, {c['calls']} calls)"
                         for m, c in row["cost"].items())
        lines.append(f"k = {row['stiffness']:.0e}  {row['status']}  {row['wall_time']:.1f} s  "
                     f"{row['contacts']} contacts, {row['penalty_phases']} phases, T_c {row['max_contact_time']:.3g}, "
                     f"final error {row['final_error']:.3g}")
        lines.append(f"    {cost}")
        for p in row["phases"]:
            fmt = lambda v: "-" if v is None else f"{v:+.3e}"  # noqa: E731
            lines.append(f"    O{p['constraint'] + 1} [{p['t_start']:.6f}, {p['t_end']:.6f}]  "
                         f"start {fmt(p['start_error'])}  end {fmt(p['end_error'])}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mbxval.engines.exudyn.convergence",
                                 description="exudyn-penalty's contact phases against a rigid engine, by stiffness")
    ap.add_argument("scenario", help="built-in scenario name or TOML file")
    ap.add_argument("stiffnesses", help="comma-separated non-dimensional stiffnesses, e.g. 1e4,1e6,1e8")
    ap.add_argument("--rigid", default="reference", help="the rigid engine (default: reference)")
    ap.add_argument("--t-end", type=float, default=None, help="non-dimensional end time (default: the scenario's)")
    args = ap.parse_args(argv)
    try:
        ks = [float(v) for v in args.stiffnesses.split(",")]
    except ValueError:
        ap.error(f"stiffnesses: expected comma-separated numbers, got {args.stiffnesses!r}")
    from mbxval.engines import make_engine
    sc = load_scenario(args.scenario)
    rows = penalty_contact_convergence(sc, ks, rigid=make_engine(args.rigid, sc), t_end=args.t_end)
    print(format_rows(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
