"""Two-parameter curves of folds, period doublings, Neimark-Sacker points and grazings.

The --kind points of the scenario's periodic orbits are located in --param over --range by
the one-parameter continuation (`mbxval continuation`, to --tol), then each is continued in
--param2 over --range2: at each step in --param2 the point is solved for the orbit and
--param by Newton on the extended system (the periodic-orbit equations and the point's
defining condition: a multiplier +1 or -1, the Neimark-Sacker pair's |mu|^2 = 1) or, for a
grazing, by secant steps driving the orbit's gap margin (or squared impact rate) to zero.
Along each curve: the codimension-two points met (1:1, 1:2, 1:3, 1:4 resonances, fold-flip,
fold-Neimark-Sacker, a fold curve's cusp, the continued orbit grazing the wall), the turns
of --param, the ends.  --bounds widens the --param interval the curves stay in.
Every curve stops at --max-points per direction and at --time-budget seconds.

--json prints {"curves": [{"kind", "params": [P, P2], "points": [[v1, v2], ...],
"codim2": [{"kind", "point": [v1, v2], ...}], "turns", "ends", "orbits", ...}], ...}.

Example (blue's Neimark-Sacker curve in (q1, omega1); ~10 s):
  mbxval curves paper-q07885-blue --kind neimark-sacker --range 0.7880:0.7885 \\
      --param2 omega1 --range2 0.9995:1.0005 --max-period 1
"""
from __future__ import annotations

import sys

from . import _budget
from ._common import (
    add_scenario_argument,
    dump_json,
    finite_float,
    nonnegative_int,
    parse_options,
    positive_float,
    positive_int,
    scenario_from_args,
    tolerance,
)
from .bifurcation import _range
from .continuation import _engine

#: the largest --max-points and --max-curves (nothing unbounded)
MAX_POINTS, MAX_CURVES = 1000, 20


def _bounded_int(limit: int):
    def parse(text: str) -> int:
        import argparse
        v = positive_int(text)
        if v > limit:
            raise argparse.ArgumentTypeError(f"at most {limit}, got {text!r}")
        return v
    return parse


def add_arguments(p):
    from mbxval.comparisons.studies.continuation.curve_records import CURVE_KINDS
    add_scenario_argument(p)
    p.add_argument("--kind", required=True, choices=CURVE_KINDS,
                   help="the codimension-one point continued")
    p.add_argument("--param", default="q1", help="first non-dimensional parameter (default q1)")
    p.add_argument("--range", required=True, metavar="LO:HI",
                   help="--param interval: where the point is located, and the curve stays")
    p.add_argument("--bounds", default=None, metavar="LO:HI",
                   help="--param interval the curves stay in (default --range; must hold it)")
    p.add_argument("--param2", required=True, help="second non-dimensional parameter")
    p.add_argument("--range2", required=True, metavar="LO:HI",
                   help="--param2 interval (holding the scenario's value, where curves start)")
    p.add_argument("--at", type=finite_float, default=None, metavar="VALUE",
                   help="continue the located points nearest this --param value first")
    p.add_argument("--max-curves", type=_bounded_int(MAX_CURVES), default=4, metavar="N",
                   help=f"curves at most (default 4, at most {MAX_CURVES})")
    p.add_argument("--seed-scenario", action="append", default=[], metavar="NAME",
                   help="also seed the location from this scenario's x0 (repeatable)")
    p.add_argument("--period", type=positive_int, default=None, metavar="K",
                   help="period of the seeds in forcing periods (default: detected)")
    p.add_argument("--transient", type=nonnegative_int, default=300, metavar="PERIODS",
                   help="periods before the shooting of a seed (default 300)")
    p.add_argument("--max-period", type=positive_int, default=8, metavar="K",
                   help="longest period of the seeds and switched branches (default 8)")
    p.add_argument("--step", type=positive_float, default=None, metavar="DP2",
                   help="--param2 step (default: a twentieth of --range2)")
    p.add_argument("--max-points", type=_bounded_int(MAX_POINTS), default=40, metavar="N",
                   help=f"points per curve and direction at most (default 40, at most {MAX_POINTS})")
    p.add_argument("--time-budget", type=positive_float, default=300.0, metavar="SECONDS",
                   help="wall seconds per curve at most (default 300)")
    p.add_argument("--tol", type=tolerance, default=1e-8,
                   help="precision in --param of every point (default 1e-8)")
    p.add_argument("--rtol", type=tolerance, default=1e-12,
                   help="relative tolerance of every period map (default 1e-12)")
    p.add_argument("--engine", default="reference",
                   help="engine of every period map (default: reference)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="engine option (repeatable)")
    p.add_argument("--tangent-eps", type=positive_float, default=None, metavar="EPS",
                   help="perturbation tangent's step, on an engine without variational equations")
    p.add_argument("--level", type=finite_float, action="append", default=[], metavar="VALUE",
                   help="also print where each curve reaches --param = VALUE (linear between "
                        "its points; repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def _check(args, sc):
    """Every value checked once, before any work; messages name the flag as typed."""
    from mbxval.reference.params import NONDIM_FIELDS, ParameterError
    for flag, name in (("--param", args.param), ("--param2", args.param2)):
        _require(name in NONDIM_FIELDS, f"{flag}: unknown parameter {name!r}; one of "
                 f"{', '.join(NONDIM_FIELDS)}")
    _require(args.param != args.param2, f"--param2: {args.param2!r} is --param too; "
             "give a second parameter")
    _require(sc.units == "nondimensional", f"SCENARIO {sc.name!r}: physical; curves change "
             "non-dimensional parameters, use a [nondimensional] scenario")
    lo, hi = _range(args.range, "--range")
    lo2, hi2 = _range(args.range2, "--range2")
    for flag, name, a, b in (("--range", args.param, lo, hi), ("--range2", args.param2, lo2, hi2)):
        for v in (a, b):
            try:
                sc.params.replace(**{name: v})
            except ParameterError as exc:
                raise ValueError(f"{flag} {a:g}:{b:g}: {name} = {v:g} is not a valid value "
                                 f"({exc})") from None
    bounds = None
    if args.bounds is not None:
        bounds = _range(args.bounds, "--bounds")
        _require(bounds[0] <= lo and hi <= bounds[1], f"--bounds {args.bounds}: must hold "
                 f"--range {args.range}")
    v2 = getattr(sc.params, args.param2)
    _require(lo2 <= v2 <= hi2, f"--range2 {args.range2}: the scenario's {args.param2} = {v2:g}, "
             "where the curves start, lies outside it")
    if args.step is not None:
        _require(args.step <= hi2 - lo2, f"--step {args.step:g}: larger than --range2 "
                 f"({hi2 - lo2:g})")
    _require(args.time_budget * args.max_curves <= _budget.RUN_LIMIT,
             f"--time-budget {args.time_budget:g}: times --max-curves {args.max_curves} is over "
             f"the command's limit of {_budget.RUN_LIMIT:g} s; lower either")
    return lo, hi, lo2, hi2, bounds


def run(args) -> int:
    from mbxval.reference import load_scenario
    from mbxval.reference.geometry import gaps

    from .. import studies
    from ..studies.continuation.curves import CurveSettings, curves, curves_summary

    sc = scenario_from_args(args)
    lo, hi, lo2, hi2, bounds = _check(args, sc)
    orbit = studies.OrbitSettings(rtol=args.rtol, **(
        {"tangent_eps": args.tangent_eps} if args.tangent_eps is not None else {}))
    engine = _engine(args, sc, orbit)
    settings = CurveSettings(orbit=orbit, step=args.step, max_points=args.max_points,
                             tol=args.tol, time_budget=args.time_budget,
                             max_curves=args.max_curves, transient=args.transient,
                             max_period=args.max_period)
    starts = [(None, None)]
    for name in args.seed_scenario:
        x0 = load_scenario(name).x0
        _require(not (sc.params.has_wall and (gaps(sc.params, x0) < 0).any()),
                 f"--seed-scenario {name}: its x0 penetrates the wall (Eq. 36)")
        starts.append((name, x0))
    cont = studies.ContinuationSettings(orbit=orbit, locate_tol=args.tol, transient=args.transient,
                                        max_period=args.max_period)
    _budget.continuation(args, sc, seeds=len(starts), scenario_seeds=len(starts), directions=2,
                         settings=cont, engine=engine)
    options = parse_options(args.option)
    from tqdm.auto import tqdm
    with _budget.command_deadline(_budget.RUN_LIMIT), \
            tqdm(desc=f"{args.kind} curves", unit="point", delay=2.0, leave=False,
                 disable=args.quiet or not sys.stderr.isatty()) as bar:
        maps = studies.PeriodMaps(sc, args.engine, options)
        seeds = [studies.scenario_seed(sc, param=args.param, x0=x0, label=name, period=args.period,
                                       transient=args.transient, settings=orbit,
                                       max_period=args.max_period, maps=maps)
                 for name, x0 in starts]
        res = curves(sc, kind=args.kind, param=args.param, lo=lo, hi=hi, param2=args.param2,
                     lo2=lo2, hi2=hi2, seeds=seeds, at=args.at, bounds=bounds, engine=args.engine,
                     options=options, settings=settings, progress=bar.update)
    out = res.to_dict()
    for c, d in zip(res.curves, out["curves"]):
        d["levels"] = [{"value": v, args.param2: c.level(v)} for v in args.level]
    if args.json:
        dump_json(out)
    else:
        print(curves_summary(res))
        for i, c in enumerate(out["curves"]):
            for lv in c["levels"]:
                where = ", ".join(f"{v:.8f}" for v in lv[args.param2]) or "nowhere on the curve"
                print(f"  curve {i} reaches {args.param} = {lv['value']:g} at {args.param2} = {where}")
    return 0 if res.curves else 1
