"""Simulate a scenario on an engine and print its impacts and final state.

Times printed are non-dimensional (t = alpha1 * tau, Eq. 16) and rates are dpsi/dt;
--t-end and --dt-out are in the scenario's units.  A run whose output would not
fit in memory, or whose time (estimated from its first two forcing periods)
exceeds the engine's wall-clock limit, is refused before it starts.
Engine options (e.g. integrator, steps_per_period, rtol, backend) go through
repeatable --option KEY=VALUE; the scenario's [run] table gives the defaults.
"""
from __future__ import annotations

import sys

from ._common import (
    add_scenario_argument,
    dump_json,
    engine_list,
    finite_float,
    nonnegative_float,
    parse_options,
    scenario_from_args,
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engine", default="reference", help="engine name (see `mbxval engines`)")
    parser.add_argument("--t-end", type=finite_float, default=None,
                        help="end time, in the scenario's units (seconds for a physical scenario; "
                             "default: the scenario's run.t_end)")
    parser.add_argument("--dt-out", type=nonnegative_float, default=None,
                        help="sample spacing in the scenario's units (0: only the final state; "
                             "default: the scenario's run.dt_out)")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="engine option, e.g. --option integrator=dopri5 (repeatable); "
                             "--option wall_clock_limit=SECONDS allows a longer run")
    parser.add_argument("--samples", action="store_true", help="include the samples in --json output")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args) -> int:
    from tqdm.auto import tqdm

    from mbxval.engines import make_engine

    from . import _budget
    sc = scenario_from_args(args, {"--t-end": "run.t_end", "--dt-out": "run.dt_out"})
    engine_list([args.engine], "--engine")
    engine = make_engine(args.engine, sc, **parse_options(args.option))
    span = sc.run.t_end - sc.t0
    _budget.simulate(args, sc, engine)
    bar = tqdm(total=span, desc=f"{engine.name} {sc.name}", unit="t", delay=2.0, leave=False,
               disable=True if args.quiet else None,
               bar_format="{l_bar}{bar}| t = {n:.4g} / {total:.4g} [{elapsed}<{remaining}]")
    with _budget.command_deadline(engine.options.get("wall_clock_limit")), bar:
        def progress(t):
            bar.update(max(0.0, min(t - sc.t0, span) - bar.n))
        res = engine.simulate(progress=progress)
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
        print(f"mbxval simulate: {res.status.name}: {' '.join(res.message.split())}", file=sys.stderr)
        return 1
    return 0
