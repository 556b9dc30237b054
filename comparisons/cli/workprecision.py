"""Engine-choice study: work-precision of every engine, integrator and contact model.

Runs the configuration matrix of mbxval.comparisons.studies.workprecision.matrix (engine x
integrator x step or tolerance x contact setting) on the smooth, the blue periodic
(4 impacts per period) and the collapse-into-resting-contact scenarios, and in the full
study the hyperchaotic one (attractor statistics and spectra); measures each run's CPU
seconds per simulated time unit and its errors against the reference engine's DOPRI5 at
rtol 1e-13 (state at a fixed time, impact times and effective restitution over the first
impacts, contact-phase start/end, energy-balance residual) and, in the full study, the
error of a located transition of Section 5 against the CPU seconds of its location (the
dynamics metric: blue's Neimark-Sacker point on the lines that declare values for it),
fits the convergence orders
and writes OUT/workprecision.nc (xarray), OUT/summary.json and the work-precision
diagrams OUT/wp-*.png/svg; prints the recommendation table (cheapest configuration per
engine reaching an impact-time error eps, or "cannot" with its floor).

Before any run the study's wall time is estimated from short timed runs; a set estimated
over its budget (3 min for --quick, 30 min for the full study) is refused unless
--allow-long.

Examples:
  mbxval workprecision --quick
  mbxval workprecision --engines reference,mujoco --scenarios paper-q07885-blue --json
  mbxval workprecision --kinds dynamics --scenarios paper-q07885-blue --out wp-dynamics
"""
from __future__ import annotations

import sys
from pathlib import Path

from ._common import (
    add_sweep_arguments,
    check_output_dir,
    check_output_file,
    dump_json,
    engine_list,
    name_list,
    positive_float,
)

__all__ = ["add_arguments", "run"]


def add_arguments(p):
    p.add_argument("--quick", action="store_true",
                   help="a few values per line, no hyperchaotic scenario (under 3 min on 2 cores)")
    p.add_argument("--engines", type=name_list, default=None,
                   help="comma-separated engines (default: every available one)")
    p.add_argument("--scenarios", type=name_list, default=None,
                   help="comma-separated scenarios of the study (default: all of the plan)")
    p.add_argument("--kinds", type=name_list, default=None, metavar="K,L",
                   help="only configurations of these kinds: run, spectrum, dynamics (default: all)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="folder of workprecision.nc, summary.json and the figures (default: "
                        "reports/workprecision, the committed results the HTML report shows; "
                        "workprecision-quick with --quick)")
    p.add_argument("--run-limit", type=positive_float, default=120.0, metavar="SECONDS",
                   help="wall-clock limit of every run (default 120; a run reaching it is "
                        "reported with status TIME_LIMIT)")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("--json", action="store_true",
                   help="print configurations, orders, recommendations and the NetCDF path as JSON")
    add_sweep_arguments(p, "workprecision")
    # the store's {scenario} is 'quick' or 'full'
    p.set_defaults(store="mbxval-store/workprecision-{scenario}-{hash}.jsonl")


def _check_scenarios(args):
    from ..studies import WORKPRECISION_PLANS as plans
    from ..studies.workprecision.matrix import KINDS
    for k in args.kinds or ():
        if k not in KINDS:
            raise ValueError(f"--kinds: {k!r} is not a kind of configuration (known: {', '.join(KINDS)})")
    if args.quick and args.kinds and set(args.kinds) <= {"spectrum", "dynamics"}:
        raise ValueError(f"--kinds: {', '.join(args.kinds)} run only in the full study (drop --quick)")
    if args.scenarios:
        unknown = [s for s in args.scenarios if s not in plans]
        if unknown:
            raise ValueError(f"--scenarios: {unknown[0]!r} is not a scenario of the study (known: "
                             f"{', '.join(plans)})")
        if args.quick and all(plans[s].full_only for s in args.scenarios):
            raise ValueError(f"--scenarios: {', '.join(args.scenarios)} run only in the full study "
                             "(drop --quick)")


def _check(args, settings):
    """Every flag checked once, before any run (the estimate's probes included)."""
    from ..runs import sweep
    from ..studies import WORKPRECISION_PLANS as plans
    from ..studies import plan_workprecision
    if args.resume and args.overwrite:
        raise ValueError("--resume: cannot be combined with --overwrite (reuse the store, or start it afresh)")
    out = check_output_dir(args.out or ("workprecision-quick" if args.quick else "reports/workprecision"),
                           "--out")
    configs, _ = plan_workprecision(settings)
    if not configs:
        raise ValueError(f"--engines: no configuration of {', '.join(settings.engines or ())} runs on "
                         f"{', '.join(settings.scenarios or plans)}"
                         f"{' with --quick' if args.quick else ''} (see the study's matrix)")
    if args.store:
        path = sweep.store_path(args.store, scenario="quick" if args.quick else "full",
                                config=settings.measurement())
        check_output_file(path, "--store")
        if path.exists() and path.stat().st_size > 0 and not (args.resume or args.overwrite):
            raise ValueError(f"--store {path}: exists (a study run before); pass --resume to reuse "
                             "its finished runs, --overwrite to start afresh, or another --store")
    return out


def run(args) -> int:
    import os

    from .. import studies
    from ..runs.limits import check_time, format_seconds
    engines = tuple(engine_list(args.engines, "--engines")) if args.engines else None
    _check_scenarios(args)
    settings = studies.WorkPrecisionSettings(
        quick=args.quick, engines=engines, scenarios=tuple(args.scenarios) if args.scenarios else None,
        kinds=tuple(args.kinds) if args.kinds else None, wall_clock_limit=args.run_limit)
    out = _check(args, settings)
    workers = args.workers or os.cpu_count() or 1
    est = studies.estimate_time(settings, workers=workers)
    if not args.allow_long:
        check_time(est["seconds"], settings.budget, f"the {'quick' if args.quick else 'full'} "
                   f"work-precision study ({est['configurations']} configurations)",
                   f"from a short timed run of the cheapest configuration per engine and scenario, "
                   f"{workers} workers", "choose fewer --engines or --scenarios, --quick, more "
                   "--workers, or pass --allow-long")
    if not args.quiet:
        print(f"mbxval workprecision: {est['configurations']} configurations, estimated "
              f"{format_seconds(est['seconds'])} on {workers} workers", file=sys.stderr)
    sweep = studies.SweepOptions(workers=args.workers, scheduler=args.scheduler, store=args.store,
                                 resume=args.resume, overwrite=args.overwrite, progress=not args.quiet)
    res = studies.workprecision(settings, run=sweep)
    res.stats["estimate"] = est
    figures = []
    if not args.no_figures:
        from ..report.workprecision_figures import workprecision_figures
        Path(out).mkdir(parents=True, exist_ok=True)
        figures = workprecision_figures(res.to_dict(), out)
    summary = res.write(out, figures=figures)
    if args.json:
        dump_json(summary)
    else:
        print(studies.workprecision_summary(summary))
    bad = [sc for sc, ok in summary["checks"]["yardstick_converged"].items() if not ok]
    if bad:  # every error would be measured against an unconverged yardstick
        print(f"mbxval workprecision: the yardstick is not converged on {', '.join(bad)} (its floor, "
              "rtol 1e-12 against 1e-13, is above a tenth of the smallest epsilon)", file=sys.stderr)
        return 1
    return 0

