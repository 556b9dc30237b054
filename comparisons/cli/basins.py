"""Basins of attraction on a grid of initial states (paper Figs. 5a, 6a).

Initial states psi1 = 0, dpsi = 0 (or --base) with the two --grid components
at the centres of --resolution cells over --range (default (-pi, pi)); each
cell is integrated until its attractor is identified: periodic (a cycle found
on the Poincaré section twice in a row; early stop), non-periodic once no
return distance trends down after --settle-periods (or at --max-periods),
told apart by the impact rate and, once per attractor, the largest exponents.
Cells run in waves (a coarse sub-grid first) and a cell whose section points
stay near an attractor found earlier for a few periods in a row takes its
label at once (--no-recurrence: every cell runs to its own classification).
States that penetrate the wall are labelled infeasible (-1).  See
mbxval.comparisons.studies.sections.classify for the identification rules.

Example (Fig. 5a at 100x100):
  mbxval basins paper-q0750-green --grid psi2,psi3 --resolution 100 --figure basins-075
"""
from __future__ import annotations

import math

from . import _budget
from ._common import (
    SWEEP_TIME_LIMIT,
    add_scenario_argument,
    add_sweep_arguments,
    as_flags,
    check_sweep_outputs,
    dump_json,
    scenario_from_args,
    tolerance,
)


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
    p.add_argument("--tol", type=tolerance, default=1e-6, help="period-detection tolerance")
    p.add_argument("--exponent-periods", type=int, default=200,
                   help="periods for the exponents of each non-periodic attractor (0: off)")
    p.add_argument("--no-recurrence", dest="recurrence", action="store_false",
                   help="the current rules only: no cell is labelled by recognising an "
                        "attractor found earlier (slower; for comparison)")
    p.add_argument("--engine", default="reference", help="engine (default: reference)")
    p.add_argument("--figure", default=None, metavar="STEM", help="write STEM.png and STEM.svg")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_sweep_arguments(p, "basins")


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def _grid(args) -> tuple[str, str]:
    from ..studies import STATE_NAMES
    grid = tuple(g.strip() for g in args.grid.split(","))
    _require(len(grid) == 2 and grid[0] != grid[1] and all(g in STATE_NAMES for g in grid),
             f"--grid: expected two different state components out of "
             f"{', '.join(STATE_NAMES)}, got {args.grid}")
    return grid


def _resolution(text: str) -> list[int]:
    try:
        res = [int(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--resolution {text!r}: expected N or N,M") from None
    res = res * 2 if len(res) == 1 else res
    _require(len(res) == 2 and min(res) >= 1, f"--resolution {text!r}: expected N or N,M, "
             "positive")
    return res


def _ranges(text: str) -> list[tuple[float, float]]:
    try:
        rngs = [tuple(_num(v) for v in r.split(":")) for r in text.split(",")]
    except ValueError:
        raise ValueError(f"--range {text!r}: expected LO:HI[,LO:HI], e.g. -pi:pi") from None
    rngs = rngs * 2 if len(rngs) == 1 else rngs
    _require(len(rngs) == 2 and all(len(r) == 2 for r in rngs),
             f"--range {text!r}: expected LO:HI[,LO:HI]")
    _require(all(b > a for a, b in rngs), f"--range {text!r}: need LO < HI")
    return rngs


def _base(text: str | None) -> list[float] | None:
    if not text:
        return None
    try:
        base = [_num(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--base {text!r}: expected 6 numbers") from None
    _require(len(base) == 6, f"--base {text!r}: expected 6 numbers")
    return base


def _state_bounds(grid, ranges, base) -> None:
    """Grid axes and base state within the scenario's bounds on angles and rates."""
    import math

    from mbxval.reference.scenario import MAX_ANGLE, MAX_RATE

    from ..studies import STATE_NAMES
    for name, (lo, hi) in zip(grid, ranges):
        bound = MAX_ANGLE if STATE_NAMES.index(name) < 3 else MAX_RATE
        _require(math.isfinite(lo) and math.isfinite(hi) and max(abs(lo), abs(hi)) <= bound,
                 f"--range {lo:g}:{hi:g}: {name} must stay within ±{bound:g} (see "
                 "mbxval.reference.scenario.MAX_ANGLE)")
    for i, v in enumerate(base or ()):
        bound = MAX_ANGLE if i < 3 else MAX_RATE
        _require(math.isfinite(v) and abs(v) <= bound,
                 f"--base: {STATE_NAMES[i]} = {v:g} must be finite, within ±{bound:g}")


def _settings(args):
    """The study's settings from the flags, validated once by :class:`BasinSettings` (its
    messages name its fields; here they name the flags)."""
    from .. import studies
    try:
        return studies.BasinSettings(
            min_periods=args.min_periods, settle_periods=args.settle_periods,
            max_periods=args.max_periods, chunk=args.chunk, window=args.window,
            exponent_periods=args.exponent_periods, classify=studies.ClassifySettings(tol=args.tol),
            recurrence=args.recurrence)
    except ValueError as exc:
        raise ValueError(as_flags(str(exc), ("min_periods", "settle_periods", "max_periods", "chunk",
                                             "window", "exponent_periods", "tol"))) from None


def _check(args):
    """The flags, checked before anything runs; the study's settings."""
    from mbxval.engines import ENGINES
    _require(args.engine in ENGINES, f"--engine {args.engine!r}: unknown (known: {', '.join(ENGINES)})")
    settings = _settings(args)
    check_sweep_outputs(args)
    return settings


def run(args) -> int:
    from .. import studies

    sc = scenario_from_args(args)
    settings = _check(args)
    grid, resolution = _grid(args), _resolution(args.resolution)
    ranges, base = _ranges(args.range), _base(args.base)
    _state_bounds(grid, ranges, base)
    _budget.basins(args, sc, resolution=resolution, settings=settings)
    sweep = studies.SweepOptions(workers=args.workers, scheduler=args.scheduler,
                                 store=args.store, resume=args.resume,
                                 overwrite=args.overwrite, progress=not args.quiet)
    with _budget.command_deadline(None if args.allow_long else SWEEP_TIME_LIMIT,
                                  "the sweep's wall-clock limit"):
        res = studies.basins(sc, grid=grid, resolution=resolution, ranges=ranges, base=base,
                             engine=args.engine, settings=settings, run=sweep)
    out = res.to_dict()
    figures = []
    if args.figure:
        from ..report.study_figures import basins_figure
        figures = out["figures"] = basins_figure(out, args.figure)
    if args.json:
        dump_json(out)
        return 0
    print(studies.basins_summary(res, figures))
    return 0
