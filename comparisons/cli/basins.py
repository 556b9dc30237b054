"""Basins of attraction on a grid of initial states (paper Figs. 5a, 6a).

Initial states psi1 = 0, dpsi = 0 (or --base) with the two --grid components
at the centres of --resolution cells over --range (default (-pi, pi)); each
cell is integrated until its attractor is identified: periodic (a cycle found
on the Poincaré section twice in a row; early stop), non-periodic once no
return distance trends down after --settle-periods (or at --max-periods),
told apart by the impact rate and, once per attractor, the largest exponents.
States that penetrate the wall are labelled infeasible (-1).  See
mbxval.comparisons.studies for the identification rules.

Example (Fig. 5a at 100x100):
  mbxval basins paper-q0750-green --grid psi2,psi3 --resolution 100 --figure basins-075
"""
from __future__ import annotations

import math

from ._common import add_scenario_argument, add_sweep_arguments, dump_json, scenario_from_args


def _num(text: str) -> float:
    t = text.strip().lower().replace(" ", "")
    sign = -1.0 if t.startswith("-") else 1.0
    t = t.lstrip("+-")
    if t.endswith("pi"):
        k = t[:-2].rstrip("*")
        return sign * (float(k) if k else 1.0) * math.pi
    return sign * float(t)


def add_arguments(p):
    add_scenario_argument(p)
    p.add_argument("--grid", default="psi2,psi3", help="two state components (default psi2,psi3)")
    p.add_argument("--resolution", default="50", metavar="N[,M]",
                   help="cells per axis (default 50)")
    p.add_argument("--range", default="-pi:pi", metavar="LO:HI[,LO:HI]",
                   help="axis ranges, write --range=-pi:pi (default (-pi, pi) for both)")
    p.add_argument("--base", default=None, metavar="X1,...,X6",
                   help="the other state components (default 0,0,0,0,0,0)")
    p.add_argument("--min-periods", type=int, default=40, help="periods before the first check")
    p.add_argument("--settle-periods", type=int, default=120,
                   help="periods after which a cell showing no convergence stops as "
                        "non-periodic (default 120)")
    p.add_argument("--max-periods", type=int, default=400,
                   help="periods after which a cell is non-periodic anyway (default 400)")
    p.add_argument("--chunk", type=int, default=20, help="periods between checks (default 20)")
    p.add_argument("--window", type=int, default=100,
                   help="periods over which the impact rate is measured (default 100)")
    p.add_argument("--tol", type=float, default=1e-6, help="period-detection tolerance")
    p.add_argument("--exponent-periods", type=int, default=200,
                   help="periods for the exponents of each non-periodic attractor (0: off)")
    p.add_argument("--engine", default="reference", help="engine (default: reference)")
    p.add_argument("--figure", default=None, metavar="STEM", help="write STEM.png and STEM.svg")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_sweep_arguments(p, "basins")


def run(args) -> int:
    from ..studies import studies

    sc = scenario_from_args(args)
    grid = tuple(g.strip() for g in args.grid.split(","))
    try:
        res_ = [int(v) for v in args.resolution.split(",")]
    except ValueError:
        raise ValueError(f"--resolution {args.resolution!r}: expected N or N,M") from None
    res_ = res_ * 2 if len(res_) == 1 else res_
    try:
        rngs = [tuple(_num(v) for v in r.split(":")) for r in args.range.split(",")]
    except ValueError:
        raise ValueError(f"--range {args.range!r}: expected LO:HI[,LO:HI], e.g. -pi:pi") from None
    rngs = rngs * 2 if len(rngs) == 1 else rngs
    if any(len(r) != 2 for r in rngs) or len(rngs) != 2:
        raise ValueError(f"--range {args.range!r}: expected LO:HI[,LO:HI]")
    base = None
    if args.base:
        try:
            base = [_num(v) for v in args.base.split(",")]
        except ValueError:
            raise ValueError(f"--base {args.base!r}: expected 6 numbers") from None
    res = studies.basins(sc, grid=grid, resolution=res_, ranges=rngs, base=base,
                         engine=args.engine, min_periods=args.min_periods,
                         settle_periods=args.settle_periods,
                         max_periods=args.max_periods, chunk=args.chunk, window=args.window,
                         classify=studies.ClassifySettings(tol=args.tol),
                         exponent_periods=args.exponent_periods, store_path=args.store,
                         resume=args.resume, workers=args.workers, scheduler=args.scheduler,
                         progress=not args.quiet)
    if args.figure:
        from ..report.study_figures import basins_figure
        res["figures"] = basins_figure(res, args.figure)
    if args.json:
        dump_json(res)
        return 0
    print(studies.basins_summary(res))
    return 0
