"""Poincaré map and phase trajectory of one solution (paper Figs. 5b-d, 6b-d, 7), and Fig. 8.

Integrates the scenario from its initial state; the section is x(t0 + kT),
one point per forcing period T = 2 pi / omega1, for t in
(--t-transient, --t-end) (Fig. 5c: 2000 to 100000, 15597 points); the phase
trajectory is drawn over --trajectory A:B (default the last 50 time units).
--fig8 instead computes the largest exponent for RK4 steps 2 pi/1000,
2 pi/400, 2 pi/200 and the adaptive integrator (Fig. 8), over the
scenario's [lyapunov] times or --t-transient/--t-end.
"""
from __future__ import annotations

from ._common import add_scenario_argument, check_figure, dump_json, finite_float, scenario_from_args


def add_arguments(p):
    add_scenario_argument(p)
    p.add_argument("--t-transient", type=finite_float, default=None,
                   help="start of the sampled window (default 2000; --fig8: the scenario's)")
    p.add_argument("--t-end", type=finite_float, default=None,
                   help="end of the sampled window (default 10000; --fig8: the scenario's)")
    p.add_argument("--trajectory", default=None, metavar="A:B", help="phase-trajectory window")
    p.add_argument("--exponents", type=int, default=0, metavar="PERIODS",
                   help="also the two largest exponents over PERIODS periods")
    p.add_argument("--engine", default="reference", help="engine (default: reference)")
    p.add_argument("--fig8", action="store_true",
                   help="Fig. 8: largest exponent vs integration step (and adaptive)")
    p.add_argument("--steps", default="1000,400,200",
                   help="--fig8 steps per period (default 1000,400,200)")
    p.add_argument("--figure", default=None, metavar="STEM",
                   help="write STEM-section.*, STEM-trajectory.* (or STEM.* with --fig8)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def _fig8(args, sc) -> int:
    from mbxval.engines import get_engine

    from .. import studies
    try:
        steps = [int(s) for s in args.steps.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--steps {args.steps!r}: expected N[,N...], e.g. 1000,400,200") from None
    _require(bool(steps) and min(steps) >= 1, f"--steps {args.steps!r}: expected positive integers")
    _require("variational" in get_engine(args.engine).capabilities.spectra,
             f"--engine {args.engine}: --fig8 needs a variational spectrum")
    t_tr = sc.lyapunov.t_transient if args.t_transient is None else args.t_transient
    t_end = sc.lyapunov.t_end if args.t_end is None else args.t_end
    _require(sc.t0 <= t_tr < t_end, f"--t-transient/--t-end: need t0 <= start < end, got "
             f"{sc.t0}, {t_tr}, {t_end}")
    from . import _budget
    _budget.fig8(args, sc, args.engine, steps, t_tr, t_end)
    with _budget.command_deadline(_budget.RUN_LIMIT):
        res = studies.exponent_vs_step(sc, engine=args.engine, steps_per_period=steps,
                                       t_transient=args.t_transient, t_end=args.t_end)
    out = res.to_dict()
    if args.figure:
        from ..report.study_figures import exponent_vs_step_figure
        out["figures"] = exponent_vs_step_figure(out, args.figure)
    if args.json:
        dump_json(out)
    else:
        print(studies.exponent_vs_step_summary(res))
    return 0


def run(args) -> int:
    from mbxval.engines import ENGINES

    from .. import studies

    sc = scenario_from_args(args)
    _require(args.engine in ENGINES, f"--engine {args.engine!r}: unknown (known: {', '.join(ENGINES)})")
    check_figure(args, ("",) if args.fig8 else ("-section", "-trajectory"))
    if args.fig8:
        return _fig8(args, sc)
    t_tr = 2000.0 if args.t_transient is None else args.t_transient
    t_end = 10000.0 if args.t_end is None else args.t_end
    _require(sc.t0 <= t_tr < t_end, f"--t-transient/--t-end: need t0 <= start < end, got "
             f"{sc.t0}, {t_tr}, {t_end}")
    _require(args.exponents >= 0, f"--exponents: must be at least 0, got {args.exponents}")
    traj = None
    if args.trajectory:
        try:
            traj = tuple(float(v) for v in args.trajectory.split(":"))
        except ValueError:
            traj = ()
        _require(len(traj) == 2 and sc.t0 <= traj[0] < traj[1],
                 f"--trajectory {args.trajectory!r}: expected A:B with t0 <= A < B")
    from . import _budget
    _budget.poincare(args, sc, args.engine, t_tr, t_end, traj)
    with _budget.command_deadline(_budget.RUN_LIMIT):
        res = studies.poincare(sc, engine=args.engine, t_transient=t_tr, t_end=t_end,
                               trajectory=traj, exponent_periods=args.exponents)
    out = res.to_dict()
    figures = []
    if args.figure:
        from ..report.study_figures import poincare_figure, trajectory_figure
        figures = out["figures"] = (poincare_figure(out, args.figure + "-section")
                                    + trajectory_figure(out, args.figure + "-trajectory"))
    if args.json:
        dump_json(out)
        return 0
    print(studies.poincare_summary(res, figures))
    return 0
