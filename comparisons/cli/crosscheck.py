"""Cross-check the reference model against every engine family's model probes (Pinocchio,
Exudyn; ``mbxval.engines.probe_families()``) and the Lagrangian derivation at random states of three
parameter sets (identical and unequal rods); exit 1 if a check fails."""
from __future__ import annotations

import sys

from ._common import dump_json, nonnegative_int, positive_int

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--states", type=positive_int, default=200, metavar="N",
                        help="random states per parameter set (default 200)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")


def run(args) -> int:
    from ..analysis.crosscheck import format_table, run_crosscheck
    from . import _budget
    _budget.crosscheck(args, args.states)
    with _budget.command_deadline(_budget.RUN_LIMIT):
        result = run_crosscheck(args.states, args.seed,
                                progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    if args.json:
        dump_json(result)
    else:
        print(format_table(result))
    return 0 if result["passed"] else 1
