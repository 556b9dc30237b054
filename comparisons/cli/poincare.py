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

from ._common import add_scenario_argument, dump_json, scenario_from_args


def add_arguments(p):
    add_scenario_argument(p)
    p.add_argument("--t-transient", type=float, default=None,
                   help="start of the sampled window (default 2000; --fig8: the scenario's)")
    p.add_argument("--t-end", type=float, default=None,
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


def run(args) -> int:
    from ..studies import studies

    sc = scenario_from_args(args)
    if args.fig8:
        steps = [int(s) for s in args.steps.split(",") if s.strip()]
        res = studies.exponent_vs_step(sc, engine=args.engine, steps_per_period=steps,
                                       t_transient=args.t_transient, t_end=args.t_end)
        if args.figure:
            from ..report.study_figures import exponent_vs_step_figure
            res["figures"] = exponent_vs_step_figure(res, args.figure)
        if args.json:
            dump_json(res)
        else:
            print(f"Fig. 8, {res['scenario']} (q1 = {res['q1']}), t in "
                  f"({res['t_transient']:g}, {res['t_end']:g}), {res['unit']}:")
            for r in res["runs"]:
                print(f"  {r['label']:<20} lambda1 = {r['lambda1']:+.5f}   "
                      f"({r['wall_time']:.1f} s)")
        return 0
    traj = None
    if args.trajectory:
        try:
            traj = tuple(float(v) for v in args.trajectory.split(":"))
            assert len(traj) == 2
        except (ValueError, AssertionError):
            raise ValueError(f"--trajectory {args.trajectory!r}: expected A:B") from None
    res = studies.poincare(sc, engine=args.engine,
                           t_transient=2000.0 if args.t_transient is None else args.t_transient,
                           t_end=10000.0 if args.t_end is None else args.t_end,
                           trajectory=traj, exponent_periods=args.exponents)
    if args.figure:
        from ..report.study_figures import poincare_figure, trajectory_figure
        res["figures"] = (poincare_figure(res, args.figure + "-section")
                          + trajectory_figure(res, args.figure + "-trajectory"))
    if args.json:
        dump_json(res)
        return 0
    c = res["classification"]
    print(f"{res['scenario']} (q1 = {res['q1']}, engine {res['engine']}): "
          f"{len(res['section'])} section points for t in ({res['t_window'][0]:.0f}, "
          f"{res['t_window'][1]:.0f})")
    print(f"  attractor: {c['kind']}" + (f", period {c['period']}" if c.get("period") else "")
          + f", {res['impacts_per_period']:.4g} impacts per period")
    if res.get("exponents"):
        print("  largest exponents: " + ", ".join(f"{v:+.4f}" for v in res["exponents"]))
    for f in res.get("figures", []):
        print(f"  wrote {f}")
    return 0
