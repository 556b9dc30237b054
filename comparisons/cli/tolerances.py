"""Print every tolerance of an engine against the reference on a scenario, with its derivation.

  mbxval tolerances SCENARIO --engine E [--option KEY=VALUE] [--set KEY=VALUE]
                    [--reference R] [--profile P] [--json]

Each accuracy tolerance (state, impact time, contact-phase times, contact force) is
SAFETY × (the engine's law + the reference's law) + FLOOR_SAFETY × the case's arithmetic
floor (mbxval.comparisons.analysis.derivation): for each engine the law (setting, value,
order), its constant and the fitted order with its interval (measured by `mbxval calibrate`
on this case: the source is named), the factors and the floor; the matching windows follow
from them and the compliant walls' contact durations.  The same numbers `compare`, `check`
and `report` use for that engine, options and scenario.  A case or setting the committed
calibration lacks is calibrated first (a few runs per engine).  --profile (default ci)
supplies the method parameters and engine options; --option adds engine options.
"""
from __future__ import annotations

import math
import sys

from ._common import add_scenario_argument, dump_json, parse_options, scenario_from_args

__all__ = ["add_arguments", "run", "format_derivation"]


def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engine", required=True, help="the engine compared with the reference")
    parser.add_argument("--reference", default="reference", help="the engine compared against")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="an option of --engine (repeatable)")
    parser.add_argument("--profile", default="ci", help="method parameters and engine options (default ci)")
    parser.add_argument("--json", action="store_true", help="print the derivation as JSON")


def format_derivation(d) -> list[str]:
    """Lines of text for one :class:`~mbxval.comparisons.analysis.derivation.Derivation`."""
    lines = [f"{d.field:<18} {d.value:<10.3g} [{d.kind}] {d.text}"]
    for t in d.terms:
        if t["constant"] is None:
            continue
        o, ci = t["fitted_order"], t["fitted_ci95"]
        fit = (f"fitted order {o:.3g}" + (f" ± {ci:.2g}" if math.isfinite(ci) else "")
               if math.isfinite(o) else "order not fitted")
        lines.append(f"{'':<18}   {t['role']}: {t['engine']} {t['line']}: C = {t['constant']:.3g} "
                     f"({t['points']} points, {fit}, declared {t['order']:g}); {t['source']}")
    if d.floor and d.floor.get("value"):
        lines.append(f"{'':<18}   floor {d.floor['value']:.3g} × {d.floor['factor']:g}: {d.floor['source']}")
    return lines


def run(args) -> int:
    from mbxval.engines import ENGINES

    from ..runs.calibrate import entries_of_pairs
    from ..runs.compare import calibrated, derive_pairs
    from ..runs.profiles import load_profile
    from ._common import engine_list
    scenario = scenario_from_args(args)
    engine_list([args.engine, args.reference], "--engine")
    if args.engine not in ENGINES:
        raise ValueError(f"--engine {args.engine!r}: unknown")
    profile = load_profile(args.profile)
    options = {e: dict(o) for e, o in profile.options.items()}
    options.setdefault(args.engine, {}).update(parse_options(args.option))
    entries = entries_of_pairs(scenario, args.set, [args.engine], args.reference, options)
    cal = calibrated(None, entries, progress=not args.json)
    d = derive_pairs(scenario, [args.engine], reference=args.reference, sets=args.set, calibration=cal,
                     tolerances=profile.tolerances, engine_options=options)[args.engine]
    if isinstance(d, Exception):  # no calibration run reproduced the case: a finding, not bad input
        print(f"mbxval tolerances: not derived: {d}", file=sys.stderr)
        return 1
    if args.json:
        dump_json({"engine": args.engine, "reference": args.reference, "scenario": scenario.name,
                   "options": options.get(args.engine, {}), **d.to_dict()})
        return 0
    print(f"{args.engine} against {args.reference} on {d.case}"
          + (f" (laws measured up to t = {d.t_valid:.4g})" if math.isfinite(d.t_valid) else ""))
    for key in d.derivations:
        for line in format_derivation(d.derivations[key]):
            print(line)
    return 0
