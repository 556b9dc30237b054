"""Simulate a scenario on an engine and print its impacts and final state.

All times are non-dimensional (t = alpha1 * tau, Eq. 16) and rates are dpsi/dt.
Engine options (e.g. integrator, steps_per_period, rtol, backend) go through
repeatable --option KEY=VALUE; the scenario's [run] table gives the defaults.
"""
from __future__ import annotations

import sys

from ._common import add_scenario_argument, dump_json, parse_options, scenario_from_args

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engine", default="reference", help="engine name (see `mbxval engines`)")
    parser.add_argument("--t-end", type=float, default=None,
                        help="end time (non-dimensional; default: the scenario's run.t_end)")
    parser.add_argument("--dt-out", type=float, default=None,
                        help="sample spacing (default: the scenario's run.dt_out)")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine option, e.g. --option integrator=dopri5 (repeatable)")
    parser.add_argument("--samples", action="store_true", help="include the samples in --json output")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args) -> int:
    from mbxval.engines import make_engine
    sc = scenario_from_args(args)
    engine = make_engine(args.engine, sc, **parse_options(args.option))
    res = engine.simulate(t_end=args.t_end, dt_out=args.dt_out)
    if args.json:
        dump_json(res.to_dict(samples=args.samples))
    else:
        print(f"engine {res.engine} on scenario {sc.name!r}: {res.status.name} at t = {res.t_final:.12g}"
              " (non-dimensional)")
        if res.message:
            print(f"  {res.message}")
        print(f"  impacts: {len(res.impacts)}; contact phases: {len(res.contacts)}; "
              f"wall time {res.stats.get('wall_time', float('nan')):.3f} s")
        for imp in res.impacts[:10]:
            print(f"    t = {imp.t:.12g}  constraint {imp.constraint}  dpsi- = "
                  f"{[round(float(v), 9) for v in imp.dpsi_minus]}  dpsi+ = {[round(float(v), 9) for v in imp.dpsi_plus]}")
        if len(res.impacts) > 10:
            print(f"    ... {len(res.impacts) - 10} more (use --json)")
        print(f"  final psi  = {res.x_final[:3].tolist()}")
        print(f"  final dpsi = {res.x_final[3:].tolist()}")
    if not res.status.ok:
        print(f"mbxval simulate: {res.status.name}: {res.message}", file=sys.stderr)
        return 1
    return 0
