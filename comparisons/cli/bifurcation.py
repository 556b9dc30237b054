"""Bifurcation diagram on the Poincaré section with continuation (paper Fig. 4 a/b/c).

Sweeps a non-dimensional parameter over --range in --points steps, in both
directions, each point started from the previous point's final state, for
--branches seeds: the scenario's x0 first, then states on further distinct
attractors found at the scenario's own parameter value from deterministic
initial states psi1 = 0, psi2, psi3 in (-pi, pi), at rest (or the x0 of
--seed-scenario NAMEs, first).
Each point runs --transient forcing periods and samples --periods section
points x(kT); --exponents P adds the two largest exponents over P periods
(Fig. 4b); a point that settles on the previous point's cycle (same period and
impacts, nearby) stops as soon as it has (--no-recurrence: the whole transient
and two agreeing checks).  Transitions (period changes, onset of non-periodic motion, jumps
where a branch vanishes, grazing) are located between neighbouring points and,
with --refine TOL, bisected to width TOL.

Example (Fig. 4a at 400 points, three seeds):
  mbxval bifurcation paper-q07885-green --param q1 --range 0.75:0.7885 --points 400 --branches 3
"""
from __future__ import annotations

import math

from . import _budget
from ._common import (
    SWEEP_TIME_LIMIT,
    add_scenario_argument,
    add_sweep_arguments,
    check_sweep_outputs,
    dump_json,
    optional_tolerance,
    scenario_from_args,
    tolerance,
)


def _range(text: str, flag: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"{flag} {text!r}: expected LO:HI, e.g. 0.75:0.7885") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ValueError(f"{flag} {text!r}: need finite LO < HI")
    return lo, hi


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def add_arguments(p):
    add_scenario_argument(p)
    p.add_argument("--param", default="q1", help="non-dimensional parameter to sweep (default q1)")
    p.add_argument("--range", required=True, metavar="LO:HI", help="parameter interval")
    p.add_argument("--points", type=int, default=100, help="parameter values (default 100)")
    p.add_argument("--branches", type=int, default=1, metavar="K",
                   help="continuation seeds (default 1: the scenario's x0)")
    p.add_argument("--seed-scenario", action="append", default=[], metavar="NAME",
                   help="take a seed state from this scenario's x0 (repeatable; first)")
    p.add_argument("--directions", default="down,up", help="down, up or down,up (default)")
    p.add_argument("--transient", type=int, default=50,
                   help="periods before sampling (default 50; the previous point is already "
                        "on the attractor)")
    p.add_argument("--first-transient", type=int, default=500,
                   help="transient of a chain's first point (default 500)")
    p.add_argument("--periods", type=int, default=100,
                   help="section points per value (default 100; a periodic point stops "
                        "once its cycle is confirmed)")
    p.add_argument("--exponents", type=int, default=0, metavar="PERIODS",
                   help="two largest exponents over PERIODS periods per point (default: off)")
    p.add_argument("--refine", type=optional_tolerance, default=0.0, metavar="TOL",
                   help="bisect every transition to width TOL (default: off)")
    p.add_argument("--tol", type=tolerance, default=1e-6, help="period-detection tolerance")
    p.add_argument("--no-recurrence", dest="recurrence", action="store_false",
                   help="the current rules only: no point stops early on the previous "
                        "point's cycle (slower; for comparison)")
    p.add_argument("--engine", default="reference", help="engine (default: reference)")
    p.add_argument("--observable", default="yO4", help="figure ordinate (default yO4, Fig. 4)")
    p.add_argument("--exponents-branch", default=None, metavar="NAME",
                   help="branch of the Fig. 4b panel (default: the most chaotic one)")
    p.add_argument("--zoom", default=None, metavar="LO:HI",
                   help="also draw a zoom, e.g. 0.788:0.7885 (Fig. 4c)")
    p.add_argument("--figure", default=None, metavar="STEM",
                   help="write STEM.png and STEM.svg (and STEM-zoom.* with --zoom)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_sweep_arguments(p, "bifurcation")


def _check(args, sc) -> None:
    """The flags, checked before anything runs (the library names its parameters instead)."""
    from mbxval.engines import ENGINES
    from mbxval.reference.params import NONDIM_FIELDS

    from ..studies import OBSERVABLES
    _require(args.engine in ENGINES, f"--engine {args.engine!r}: unknown (known: {', '.join(ENGINES)})")
    _require(args.param in NONDIM_FIELDS, f"--param {args.param!r}: not a non-dimensional "
             f"parameter (one of {', '.join(NONDIM_FIELDS)})")
    _require(sc.units == "nondimensional", f"--param {args.param}: scenario {sc.name!r} is "
             "physical; sweeps change non-dimensional parameters, use a [nondimensional] scenario")
    _require(args.points >= 2, f"--points: need at least 2, got {args.points}")
    _require(args.branches >= 1, f"--branches: need at least 1, got {args.branches}")
    for flag, value in (("--transient", args.transient), ("--exponents", args.exponents),
                        ("--first-transient", args.first_transient), ("--refine", args.refine)):
        _require(value >= 0, f"{flag}: must be at least 0, got {value}")
    _require(args.periods >= 1, f"--periods: must be at least 1, got {args.periods}")
    _require(args.observable in OBSERVABLES, f"--observable {args.observable!r}: unknown "
             f"(known: {', '.join(OBSERVABLES)})")
    _require(args.tol > 0, f"--tol: must be positive, got {args.tol}")
    check_sweep_outputs(args)


def run(args) -> int:
    from mbxval.reference import load_scenario
    from mbxval.reference.geometry import gaps

    from .. import studies

    sc = scenario_from_args(args)
    _check(args, sc)
    lo, hi = _range(args.range, "--range")
    for end in (lo, hi):  # both ends must be valid parameter values (e.g. omega1 > 0)
        try:
            sc.params.replace(**{args.param: end})
        except ValueError as exc:
            raise ValueError(f"--range {args.range}: {exc}") from None
    zoom = _range(args.zoom, "--zoom") if args.zoom else None
    dirs = tuple(d.strip() for d in args.directions.split(",") if d.strip())
    _require(bool(dirs) and set(dirs) <= {"down", "up"},
             f"--directions: expected up and/or down, got {args.directions!r}")
    seeds = []
    for name in args.seed_scenario:
        x0 = load_scenario(name).x0
        _require(not (sc.params.has_wall and (gaps(sc.params, x0) < 0).any()),
                 f"--seed-scenario {name}: its x0 penetrates the wall (Eq. 36)")
        seeds.append(x0)
    n_dirs = len(dirs)
    _budget.bifurcation(args, sc, chains=max(args.branches, len(seeds), 1) * n_dirs, points=args.points,
                        seeds_to_find=max(0, args.branches - max(len(seeds), 1)))
    settings = studies.BifurcationSettings(
        transient=args.transient, first_transient=args.first_transient, periods=args.periods,
        exponent_periods=args.exponents, refine=args.refine,
        classify=studies.ClassifySettings(tol=args.tol), recurrence=args.recurrence)
    sweep = studies.SweepOptions(workers=args.workers, scheduler=args.scheduler,
                                 store=args.store, resume=args.resume,
                                 overwrite=args.overwrite, progress=not args.quiet)
    with _budget.command_deadline(None if args.allow_long else SWEEP_TIME_LIMIT,
                                  "the sweep's wall-clock limit"):
        res = studies.bifurcation(sc, param=args.param, lo=lo, hi=hi, points=args.points,
                                  branches=max(args.branches, len(seeds)), seeds=seeds,
                                  directions=dirs, engine=args.engine, settings=settings, run=sweep)
    out = res.to_dict()
    figures = []
    if args.figure:
        from ..report.study_figures import bifurcation_figure
        figures = bifurcation_figure(out, args.figure, observable=args.observable,
                                     exponents_branch=args.exponents_branch)
        if zoom:
            figures += bifurcation_figure(out, args.figure + "-zoom", observable=args.observable,
                                          xlim=zoom)
        out["figures"] = figures
    if args.json:
        dump_json(out)
        return 0
    print(studies.bifurcation_summary(res, figures))
    return 0
