"""Brute-force map of a two-parameter plane: the attractor at every grid point (issue #23).

For every point of a --resolution N1xN2 grid over --param (default q1) in
--range and --param2 (default omega1) in --range2 (both ends included), the
attractor reached from the scenario's initial state (--start paper, the
default) or from the row neighbour's final state (--start neighbour,
continuation along --param decreasing) is classified as a basin cell is:
impacts per period, period (forcing periods), kind; --exponent-periods P adds
the largest Lyapunov exponent at the non-periodic points.  A point stops as
soon as its section points settle near the attractor its row neighbour found
(--no-recurrence: every point runs to its own classification), else by the
classification's rules, at most --max-periods.  Rows run in parallel on local
processes or a Dask cluster (--scheduler), every finished block of points in
the store (--resume).  --out writes the map as NetCDF; --figure draws it with
the curves of `mbxval curves --json` files (--curves, repeatable) and the
paper's line (the scenario's value of --param2) with Section 5's transitions.

Example (the (q1, omega1) plane around Fig. 4):
  mbxval map paper-q07885-blue --range 0.75:0.7885 --range2 0.9:1.1 --resolution 60x61 \\
      --out map.nc --figure map
"""
from __future__ import annotations

import math

from . import _budget
from ._common import (
    SWEEP_TIME_LIMIT,
    add_scenario_argument,
    add_sweep_arguments,
    as_flags,
    check_output_file,
    check_sweep_outputs,
    dump_json,
    scenario_from_args,
)

#: the most points a map's task runs (--block): a task is what an interruption may lose
MAX_BLOCK = 200
#: the longest per-point budget of --max-periods and --exponent-periods (forcing periods)
MAX_PERIODS = 5000


def add_arguments(p):
    add_scenario_argument(p)
    p.add_argument("--param", default="q1", help="first parameter, the image's x axis (default q1)")
    p.add_argument("--range", required=True, metavar="LO:HI", help="interval of --param")
    p.add_argument("--param2", default="omega1",
                   help="second parameter, the image's y axis (default omega1)")
    p.add_argument("--range2", required=True, metavar="LO:HI", help="interval of --param2")
    p.add_argument("--resolution", default="20x20", metavar="N1xN2",
                   help="grid values of --param and --param2 (default 20x20)")
    p.add_argument("--start", default="paper", choices=("paper", "neighbour"),
                   help="each point from the scenario's initial state (paper, default) or from "
                        "its row neighbour's final state (neighbour)")
    p.add_argument("--min-periods", type=int, default=20, help="periods before the first check "
                   "(default 20)")
    p.add_argument("--settle-periods", type=int, default=80,
                   help="periods after which a point showing no convergence stops as "
                        "non-periodic (default 80)")
    p.add_argument("--max-periods", type=int, default=200,
                   help="periods after which a point is non-periodic anyway (default 200)")
    p.add_argument("--chunk", type=int, default=10, help="periods between checks (default 10)")
    p.add_argument("--exponent-periods", type=int, default=0,
                   help="periods for λ1 at each non-periodic point (default 0: not computed)")
    p.add_argument("--no-recurrence", dest="recurrence", action="store_false",
                   help="no point stops on its neighbour's attractor (slower; for comparison)")
    p.add_argument("--block", type=int, default=10,
                   help=f"points per sweep task (1-{MAX_BLOCK}, default 10)")
    p.add_argument("--engine", default="reference", help="engine (default: reference)")
    p.add_argument("--curves", action="append", default=[], metavar="FILE.json",
                   help="curves of `mbxval curves --json` drawn over the map (repeatable)")
    p.add_argument("--figure", default=None, metavar="STEM", help="write STEM.png and STEM.svg")
    p.add_argument("--out", default=None, metavar="FILE.nc", help="write the map as NetCDF")
    p.add_argument("--json", action="store_true", help="print the result's summary as JSON")
    add_sweep_arguments(p, "map")


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def _range(text: str, flag: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"{flag} {text!r}: expected LO:HI, e.g. 0.75:0.7885") from None
    _require(math.isfinite(lo) and math.isfinite(hi) and hi > lo,
             f"{flag} {text!r}: need finite LO < HI")
    return lo, hi


def _resolution(text: str) -> tuple[int, int]:
    from ..studies.sweeps.parameter_map import MAX_POINTS
    try:
        n1, n2 = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution {text!r}: expected N1xN2, e.g. 200x200") from None
    _require(min(n1, n2) >= 1 and n1 * n2 <= MAX_POINTS,
             f"--resolution {text!r}: need positive N1, N2 and N1*N2 <= {MAX_POINTS}")
    return n1, n2


def _params(args, sc) -> None:
    from mbxval.reference.params import NONDIM_FIELDS
    for flag, name in (("--param", args.param), ("--param2", args.param2)):
        _require(name in NONDIM_FIELDS, f"{flag} {name!r}: not a non-dimensional parameter "
                 f"(one of {', '.join(NONDIM_FIELDS)})")
    _require(args.param != args.param2, f"--param2 {args.param2!r}: must differ from --param")
    _require(sc.units == "nondimensional", f"SCENARIO {sc.name!r}: physical; a map changes "
             "non-dimensional parameters, use a [nondimensional] scenario")


def _values(sc, param: str, flag: str, lo: float, hi: float) -> None:
    """Both ends of a range give a valid scenario (the scenario's checks, naming the flag)."""
    for v in (lo, hi):
        try:
            sc.with_params(**{param: v})
        except ValueError as exc:
            raise ValueError(f"{flag} {lo:g}:{hi:g}: {param} = {v:g} is not valid ({exc})") from None


def _settings(args):
    from .. import studies
    from ..studies.sweeps.parameter_map import MAP_CELL, MapSettings
    try:
        cell = studies.BasinSettings(
            min_periods=args.min_periods, settle_periods=args.settle_periods,
            max_periods=args.max_periods, chunk=args.chunk, window=MAP_CELL.window,
            exponent_periods=0, recurrence=args.recurrence, recognition=MAP_CELL.recognition)
        return MapSettings(start=args.start, cell=cell, exponent_periods=args.exponent_periods,
                           block=args.block)
    except ValueError as exc:
        raise ValueError(as_flags(str(exc), ("min_periods", "settle_periods", "max_periods",
                                             "chunk", "exponent_periods", "block"))) from None


def _budget_check(args, sc, resolution, settings) -> float:
    """Every point at least to its recognition (recurrence: about 12 periods) or its first
    confirmed classification; one task at its worst: --block points to --max-periods, with
    λ1's tangent integration."""
    s = settings.cell
    least = min(s.max_periods, math.ceil(s.min_periods / s.chunk) * s.chunk + s.chunk)
    if s.recurrence:
        least = min(least, 12)
    worst = settings.block * (s.max_periods + _budget.TANGENT_FACTOR * settings.exponent_periods)
    n = resolution[0] * resolution[1]
    return _budget._sweep(
        args, command="map", tasks=n, periods_least=least, serial_periods=0.0,
        task_worst=worst, bytes_per_task=1024, what=f"the {resolution[0]}x{resolution[1]} map",
        advice="lower --resolution", worst_what=f"--block {settings.block} points of "
        f"{s.max_periods} periods (--max-periods)"
        + (f", λ1 over {settings.exponent_periods}" if settings.exponent_periods else ""),
        worst_advice="lower --block, --max-periods or --exponent-periods", scenario=sc)


def _check(args, sc):
    """Every flag, before any work: the study's settings, grid, curves."""
    from mbxval.engines import ENGINES

    from ..report.map_figures import load_curves
    _require(args.engine in ENGINES,
             f"--engine {args.engine!r}: unknown (known: {', '.join(ENGINES)})")
    _require(not (args.scheduler and args.workers),
             "--workers, --scheduler: local processes or a Dask cluster, not both")
    _require(1 <= args.block <= MAX_BLOCK, f"--block: must be 1 to {MAX_BLOCK}, got {args.block}")
    for flag in ("--max-periods", "--exponent-periods"):
        v = getattr(args, flag[2:].replace("-", "_"))
        _require(v <= MAX_PERIODS, f"{flag}: at most {MAX_PERIODS} periods per point, got {v}")
    _params(args, sc)
    r1, r2 = _range(args.range, "--range"), _range(args.range2, "--range2")
    _values(sc, args.param, "--range", *r1)
    _values(sc, args.param2, "--range2", *r2)
    resolution = _resolution(args.resolution)
    settings = _settings(args)
    curves = []
    for path in args.curves:
        curves += load_curves(path, (args.param, args.param2))
    _require(not curves or args.figure, "--curves: drawn on the figure only; give --figure STEM")
    check_sweep_outputs(args)
    if args.out:
        check_output_file(args.out, "--out")
    return (r1, r2), resolution, settings, curves


def run(args) -> int:
    from .. import studies
    from ..studies.sweeps.parameter_map import parameter_map

    sc = scenario_from_args(args)
    ranges, resolution, settings, curves = _check(args, sc)
    _budget_check(args, sc, resolution, settings)
    sweep = studies.SweepOptions(workers=args.workers, scheduler=args.scheduler,
                                 store=args.store, resume=args.resume,
                                 overwrite=args.overwrite, progress=not args.quiet)
    with _budget.command_deadline(None if args.allow_long else SWEEP_TIME_LIMIT,
                                  "the sweep's wall-clock limit"):
        res = parameter_map(sc, params=(args.param, args.param2), ranges=ranges,
                            resolution=resolution, engine=args.engine, settings=settings,
                            run=sweep)
    out = res.to_dict()
    if args.out:
        out["netcdf"] = res.to_netcdf(args.out)
    if args.figure:
        from ..report.map_figures import map_figure
        out["figures"] = map_figure(res.to_xarray(), args.figure, curves=curves)
    if args.json:
        dump_json(out)
        return 0
    n1, n2 = resolution
    print(f"map of {sc.name}: {n1}x{n2} points over {args.param} in {ranges[0][0]:g}:"
          f"{ranges[0][1]:g}, {args.param2} in {ranges[1][0]:g}:{ranges[1][1]:g} "
          f"(from the {settings.start}'s state)")
    for name, count in out["labels"].items():
        print(f"  {name:<32} {count:>7} points ({100 * count / (n1 * n2):.1f} %)")
    st = res.sweep
    print(f"{res.mean_periods_per_point:.3g} periods per point on average (at most "
          f"{settings.cell.max_periods}); {st.ran} blocks run, {st.reused} from the store, "
          f"{st.wall_time:.1f} s on {st.executor}")
    for key in ("netcdf", "figures"):
        if out.get(key):
            print(f"{key}: {', '.join(out[key]) if isinstance(out[key], list) else out[key]}")
    return 0
