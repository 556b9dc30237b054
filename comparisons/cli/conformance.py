"""Check that an engine meets the engine contract: the conformance suite anyone runs on their engine.

  mbxval conformance ENGINE [--only CHECK] [--json]

The checks (mbxval.comparisons.conformance): what the engine declares (name, capabilities,
version, error laws, contact duration), option errors naming the engine and the option, a
run's Result (grid, shapes, status, final state), bad starts refused, the wall-clock limit,
advance, flow and tangent (against one run and the reference's variational tangent map, to
the engine's own error from its law's ladder plus the arithmetic floor), its model probe
against the reference model, and for a rigid wall the contact rule (one impact, simultaneous
impacts, rest and lift-off, accumulation) or for a compliant or time-stepping wall its
declared error law.  Each prints PASS, FAIL with the reason, SKIP with why it does not apply,
or KNOWN (a failure the engine states as a finding of its own).  An engine of another package
registered through the entry-point group mbxval.engines is checked the same way.
Exit status: 0 if the engine conforms, 1 if a check fails, 2 on bad input.
"""
from __future__ import annotations

from ._common import dump_json

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    parser.add_argument("engine", metavar="ENGINE", help="a registered engine (see `mbxval engines`)")
    parser.add_argument("--only", action="append", metavar="CHECK", help="run only this check (repeatable)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args) -> int:
    from ..conformance import run_conformance
    show = None if args.json else (lambda o: print(f"{o.verdict:<5} {o.check:<22} {o.seconds:6.2f} s  {o.detail}"))
    report = run_conformance(args.engine, only=args.only, progress=show)
    if args.json:
        dump_json(report.to_dict())
    elif report.unavailable:
        print(f"UNAVAILABLE  {args.engine}: {report.unavailable}")
    else:
        n_fail = sum(not o.conforms for o in report.outcomes)
        print(f"{'CONFORMS' if report.passed else f'FAILED ({n_fail} checks)'}  {args.engine}")
    return 0 if report.passed else 1
