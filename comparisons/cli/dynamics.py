"""Section 5's transitions on every engine: one engine x transition matrix (issue #21).

For q1 in [0.75, 0.7885] each engine locates the 6d orbit's fold, blue's Neimark-Sacker
point, the 2-impact grazing, the period-5 fold and grazing and the period-7 window's points:
by continuation (shooting on its variational or perturbation tangent, each point located to
--locate-tol, with its Floquet multipliers) where its impacts are located events at its
declared dynamics options (MuJoCo: its steps cut at every contact onset), by the sweep's
classifier (``mbxval bifurcation``, bisected) where they are resolved within a time step; a
compliant wall at each of its declared stiffnesses, with the fitted order of convergence of
every value to the rigid one against the contact time.  The reference always runs first: every
difference is taken from its values by the same method (a sweep engine's from the reference's
own sweep of the window; the sweep's bias, sweep minus continuation, is reported).  A sweep
engine's cost per period is probed first, and a sweep cell estimated past --budget is not run
and says so with its estimate; every cell projects its own time as it runs and stops as 'over
budget' once the projection exceeds --budget.  Every transition is located to 1e-7
(--locate-tol) on period maps at rtol 1e-12 (--rtol; 1e-10 with --quick; an engine whose
error control the rtol does not reach runs its declared dynamics options, Drake's runge_kutta5
at accuracy 1e-12); a perturbation tangent's cell measures its map's noise first and shoots
and differences at what that allows; a compliant wall whose orbit Newton does not reach from
the reference's is shot again after a transient of its own flow.  --quick: the 6d
fold and blue's Neimark-Sacker point on the rigid event-driven engines only (what it leaves
out is stated in the result).

Example:
  mbxval dynamics --quick --engines pinocchio,exudyn-minimal --out dynamics.nc
"""
from __future__ import annotations

from ._common import (
    add_sweep_arguments,
    check_figure,
    check_sweep_outputs,
    dump_json,
    engine_list,
    name_list,
    seconds,
    tolerance,
)


def add_arguments(p):
    p.add_argument("--engines", type=name_list, default=None, metavar="A,B",
                   help="engines (default: every available one; the reference always runs)")
    p.add_argument("--quick", action="store_true",
                   help="the 6d fold and blue's Neimark-Sacker point on the rigid engines only")
    p.add_argument("--transitions", type=name_list, default=None, metavar="T,U",
                   help="only these transitions (names as in the matrix, e.g. '6d fold')")
    p.add_argument("--budget", type=seconds, default=None, metavar="SECONDS",
                   help="time per engine x transition x stiffness (default 120); past it the "
                        "cell says 'time budget exceeded'; a continuation cell whose time, "
                        "projected from its first maps, exceeds it stops, and a sweep cell "
                        "estimated past it from the engine's probed cost is not run ('over "
                        "budget')")
    p.add_argument("--locate-tol", type=tolerance, default=None, metavar="DQ1",
                   help="precision of every located transition, in q1 (default 1e-7: a tenth "
                        "of the 1e-6 the rigid engines must agree to)")
    p.add_argument("--rtol", type=tolerance, default=None, metavar="RTOL",
                   help="relative tolerance of every period map (default 1e-12; 1e-10 with "
                        "--quick)")
    p.add_argument("--no-attractors", action="store_true",
                   help="the transitions only (no basin fractions or Table 1 spectra)")
    p.add_argument("--out", default=None, metavar="FILE.nc", help="write the matrix as NetCDF")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write DIR/dynamics.nc, DIR/summary.json and DIR/README.md (the matrix "
                        "and the per-engine tables)")
    p.add_argument("--figure", default=None, metavar="STEM",
                   help="write STEM.png and STEM.svg: Fig. 4a/4c's transitions per engine")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_sweep_arguments(p, "dynamics")


def _check(args) -> list[str]:
    from ..runs.outputs import check_output_file
    from ..studies.dynamics import TRANSITIONS
    engines = engine_list(args.engines, "--engines") if args.engines else None
    known = [t.key for t in TRANSITIONS]
    for t in args.transitions or ():
        if t not in known:
            raise ValueError(f"--transitions: unknown {t!r} (known: {', '.join(known)})")
    if args.out:
        if not args.out.endswith(".nc"):
            raise ValueError(f"--out {args.out!r}: expected a .nc file (NetCDF)")
        check_output_file(args.out, "--out")
    if args.report:
        from ..runs.outputs import check_output_dir
        check_output_dir(args.report, "--report")
    check_figure(args)
    check_sweep_outputs(args)
    return engines


def run(args) -> int:
    from ..studies import SweepOptions
    from ..studies.dynamics import QUICK_SETTINGS, DynamicsSettings, dynamics

    engines = _check(args)
    given = {**(QUICK_SETTINGS if args.quick else {}), **{
        k: v for k, v in (("budget", args.budget), ("locate_tol", args.locate_tol),
                          ("rtol", args.rtol)) if v is not None}}
    settings = DynamicsSettings(**given)
    opts = SweepOptions(workers=args.workers, scheduler=args.scheduler, store=args.store,
                        resume=args.resume, overwrite=args.overwrite, progress=not args.quiet)
    res = dynamics(engines, quick=args.quick, run=opts, settings=settings,
                   transitions=args.transitions, include_attractors=not args.no_attractors)
    out = res.to_dict()
    if args.out:
        res.to_netcdf(args.out)
    if args.figure:
        from ..report.dynamics_figures import dynamics_figure
        out["figures"] = dynamics_figure(out, args.figure)
    if args.report:
        _write_report(res, out, args.report)
    if args.json:
        dump_json(out)
    else:
        print(summary_text(out))
    bad = [c for e in out["engines"].values() for c in e["transitions"]
           if c.get("status") not in (None, "ok")]
    # a cell past its budget, or estimated past it and not run: the matrix is incomplete
    return 1 if any(c["status"] in ("time budget exceeded", "over budget") for c in bad) else 0


def _write_report(res, out: dict, folder) -> None:
    import json
    import shlex
    import sys
    from pathlib import Path

    from ..studies.dynamics.text import dynamics_markdown
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    res.to_netcdf(folder / "dynamics.nc")
    command = "mbxval " + shlex.join(a for a in sys.argv[1:] if a != "--quiet")
    (folder / "summary.json").write_text(json.dumps({**out, "command": command}, indent=1,
                                                    default=str) + "\n", encoding="utf-8")
    (folder / "README.md").write_text(dynamics_markdown(out, command), encoding="utf-8")


def summary_text(d: dict) -> str:
    from ..studies.dynamics.text import ladder_text
    lines = [f"dynamics: {len(d['engines'])} engines, {d['wall_time']:.0f} s"
             + (" (--quick)" if d["quick"] else "")]
    for e, row in d["engines"].items():
        s = row["settings"]
        lines.append(f"{e} ({s['method']}" + (f", {ladder_text(s)}" if s["compliant"]
                                              else "") + f", {row['wall_time']:.0f} s):")
        for c in row["transitions"]:
            if c["value"] is None:
                lines.append(f"  {c['transition']:<18} -  {c['reason']}")
                continue
            diff = "" if c["difference"] is None else f"  diff {c['difference']:+.2e}"
            order = c.get("order") or {}
            o = (f"  order {order['order']:.3f} ± {order['band']:.1g}"
                 if order.get("order") == order.get("order") and order.get("order") is not None
                 else "")
            lines.append(f"  {c['transition']:<18} {c['value']:.10f}{diff}{o}")
    for why in d["left_out"]:
        lines.append(f"left out: {why}")
    return "\n".join(lines)
