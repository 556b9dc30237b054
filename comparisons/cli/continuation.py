"""Continuation of periodic orbits: folds, period doublings, Neimark-Sacker points, grazings.

Periodic orbits (period K forcing periods) are fixed points of the period map,
found by Newton shooting with the monodromy matrix and continued in --param over
--range by pseudo-arclength, round folds and along their unstable parts.  Every
period map runs on --engine (default: the reference) with its --option settings,
at DOPRI5 (or the engine's default integrator) with --rtol; the monodromy is the
engine's tangent map: the variational equations with Müller's saltation matrices
through every impact where the engine has them (the reference), else central
differences of restarts (--tangent-eps; it and Newton's tolerance are raised to what
the maps' noise, measured first from the scenario's x0, allows; 13 runs per map: blue's
branch over 0.7880:0.7885 takes 116 s on Pinocchio against 1.1 s on the reference, and its
budget, a branch at its worst, needs a lower --max-period or --max-points).
Along each branch: Floquet multipliers, stability, impacts per period and the
gap margin (how close a point that does not hit comes to the wall); folds
(+1), period doublings (-1, with a switch to the doubled branch),
Neimark-Sacker points (a pair through |mu| = 1) and grazings are located to
--tol in the parameter.

Seeds: the scenario's x0 (and that of each --seed-scenario, at the scenario's
parameters) after --transient periods, and, with --sweep-seeds, the periodic
points of each --sweep FILE (the JSON of `mbxval bifurcation --json`), which
is also drawn under the branches of --figure.  --table prints Section 5's
transitions as the paper, the sweep and continuation give them, with the
cause of each difference (--measure runs the simulations behind the causes).

Example (Fig. 4c redrawn):
  mbxval continuation paper-q07885-green --range 0.788:0.7885 --seed-scenario paper-q07885-red \\
      --seed-scenario paper-q07885-table1-6d --seed-scenario paper-q07885-blue --table

Example (blue's Neimark-Sacker point on Pinocchio, its perturbation tangent; ~2 min):
  mbxval continuation paper-q07885-blue --range 0.7880:0.7885 --engine pinocchio \\
      --max-period 1 --max-points 60
"""
from __future__ import annotations

import dataclasses
import json

from . import _budget
from ._common import (
    add_scenario_argument,
    check_figure,
    dump_json,
    engine_list,
    nonnegative_int,
    parse_options,
    positive_float,
    positive_int,
    scenario_from_args,
    tolerance,
)
from .bifurcation import _range


def add_arguments(p):
    add_scenario_argument(p)
    p.add_argument("--param", default="q1", help="non-dimensional parameter (default q1)")
    p.add_argument("--range", required=True, metavar="LO:HI", help="parameter interval")
    p.add_argument("--seed-scenario", action="append", default=[], metavar="NAME",
                   help="also seed from this scenario's x0, at SCENARIO's parameters (repeatable)")
    p.add_argument("--no-scenario-seed", action="store_true",
                   help="do not seed from SCENARIO's own x0 (only --seed-scenario, --sweep-seeds)")
    p.add_argument("--sweep", action="append", default=[], metavar="FILE",
                   help="a `mbxval bifurcation --json` output: drawn under the branches "
                        "(repeatable)")
    p.add_argument("--sweep-seeds", action="store_true",
                   help="seed from the periodic points of each --sweep too (one per periodic run)")
    p.add_argument("--period", type=positive_int, default=None, metavar="K",
                   help="period of the scenario seeds in forcing periods (default: detected)")
    p.add_argument("--transient", type=nonnegative_int, default=300, metavar="PERIODS",
                   help="periods before the shooting of a scenario seed (default 300)")
    p.add_argument("--directions", default="down,up", help="down, up or down,up (default)")
    p.add_argument("--step", type=positive_float, default=None, metavar="DP",
                   help="largest parameter change per step (default: a fortieth of the range)")
    p.add_argument("--max-state-step", type=positive_float, default=0.02, metavar="DX",
                   help="largest state change per step (default 0.02)")
    p.add_argument("--max-points", type=positive_int, default=300, metavar="N",
                   help="points per branch and direction at most (default 300)")
    p.add_argument("--tol", type=tolerance, default=1e-8,
                   help="parameter precision of located bifurcations (default 1e-8)")
    p.add_argument("--rtol", type=tolerance, default=1e-12,
                   help="relative tolerance of every period map (DOPRI5, or the engine's "
                        "default integrator; default 1e-12)")
    p.add_argument("--engine", default="reference",
                   help="engine of every period map (default: reference; see `mbxval engines`)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="engine option, e.g. --option integrator=radau (repeatable; overrides "
                        "the run options --rtol sets)")
    p.add_argument("--tangent-eps", type=positive_float, default=None, metavar="EPS",
                   help="step of the perturbation tangent's central differences, on an engine "
                        "without variational equations (default 1e-5)")
    p.add_argument("--max-period", type=positive_int, default=8, metavar="K",
                   help="switch branches at period doublings up to this period (default 8)")
    p.add_argument("--no-switch", action="store_true",
                   help="do not start the doubled branch at period doublings")
    p.add_argument("--table", action="store_true",
                   help="print Section 5's transitions: paper, sweep, continuation, causes")
    p.add_argument("--measure", action="store_true",
                   help="with --table: run the simulations behind the causes (torus sizes, "
                        "passage times past folds; up to a minute)")
    p.add_argument("--figure", default=None, metavar="STEM",
                   help="write STEM.png and STEM.svg (Fig. 4c's axes)")
    p.add_argument("--observable", default="yO4", help="figure ordinate (default yO4, Fig. 4)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def _engine(args, sc, orbit):
    """--engine and --option checked before any work: the engine built on the scenario at the
    period maps' run options (so every option is validated) and its tangent map there."""
    from mbxval.engines import make_engine, spectrum_method
    engine_list([args.engine], "--engine")
    eng = make_engine(args.engine, sc.with_run(**orbit.run_options()), **parse_options(args.option))
    caps = eng.capabilities
    method = spectrum_method(caps)
    _require(method is not None, f"--engine {args.engine}: offers no tangent map (spectra: "
             f"{', '.join(caps.spectra) or 'none'}, restart: {caps.restart}), which the shooting "
             "needs for its monodromy matrix")
    _require(args.tangent_eps is None or method == "perturbation",
             f"--tangent-eps: engine {args.engine} has variational equations; the perturbation "
             "tangent's step does not apply")
    return eng


def run(args) -> int:
    from mbxval.reference import load_scenario
    from mbxval.reference.geometry import gaps
    from mbxval.reference.params import NONDIM_FIELDS

    from .. import studies

    sc = scenario_from_args(args)
    _require(args.param in NONDIM_FIELDS, f"--param {args.param!r}: not a non-dimensional "
             f"parameter (one of {', '.join(NONDIM_FIELDS)})")
    _require(sc.units == "nondimensional", f"--param {args.param}: scenario {sc.name!r} is "
             "physical; continuation changes non-dimensional parameters")
    _require(args.observable in studies.OBSERVABLES, f"--observable {args.observable!r}: "
             f"unknown (known: {', '.join(studies.OBSERVABLES)})")
    lo, hi = _range(args.range, "--range")
    dirs = tuple(d.strip() for d in args.directions.split(",") if d.strip())
    _require(bool(dirs) and set(dirs) <= {"down", "up"},
             f"--directions: expected up and/or down, got {args.directions!r}")
    _require(not args.sweep_seeds or args.sweep, "--sweep-seeds: needs --sweep FILE")
    _require(not args.measure or args.table, "--measure: needs --table")
    _require(not args.table or args.param == "q1", f"--table: Section 5's transitions are in q1, not "
             f"{args.param}")
    check_figure(args)
    sweeps = []
    for path in args.sweep:
        try:
            with open(path) as fh:
                sweeps.append(json.load(fh))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--sweep {path}: cannot read it as JSON ({exc})") from None
        _require(isinstance(sweeps[-1], dict) and isinstance(sweeps[-1].get("points"), list),
                 f"--sweep {path}: not the JSON of `mbxval bifurcation --json` (no 'points')")
    # the figure draws the points of every sweep
    sweep = {"points": [p for sw in sweeps for p in sw["points"]]} if sweeps else None
    orbit = studies.OrbitSettings(rtol=args.rtol, **(
        {"tangent_eps": args.tangent_eps} if args.tangent_eps is not None else {}))
    engine = _engine(args, sc, orbit)
    settings = studies.ContinuationSettings(
        orbit=orbit, step=args.step, max_state_step=args.max_state_step,
        max_points=args.max_points, locate_tol=args.tol, transient=args.transient,
        switch_period_doubling=not args.no_switch, max_period=args.max_period)
    starts = [] if args.no_scenario_seed else [(None, None)]
    for name in args.seed_scenario:
        x0 = load_scenario(name).x0
        _require(not (sc.params.has_wall and (gaps(sc.params, x0) < 0).any()),
                 f"--seed-scenario {name}: its x0 penetrates the wall (Eq. 36)")
        starts.append((name, x0))
    found = [s for sw in sweeps for s in studies.sweep_seeds(sw, lo=lo, hi=hi)] if args.sweep_seeds else []
    _require(bool(starts or found), "--no-scenario-seed: no other seed (give --seed-scenario or "
             "--sweep-seeds)")
    _budget.continuation(args, sc, seeds=len(starts) + len(found), scenario_seeds=len(starts),
                         directions=len(dirs), settings=settings, engine=engine)
    options = parse_options(args.option)
    with _budget.command_deadline(_budget.RUN_LIMIT):
        maps = studies.PeriodMaps(sc, args.engine, options)
        # a perturbation tangent's maps: their noise, measured once, sets what every shooting asks
        orbit, noise = studies.probed_settings(orbit, sc.params, sc.x0, args.period or 1,
                                               maps=maps)
        settings = dataclasses.replace(settings, orbit=orbit, noise=noise)
        seeds = [studies.scenario_seed(sc, param=args.param, x0=x0, label=name, period=args.period,
                                       transient=args.transient, settings=orbit,
                                       max_period=args.max_period, maps=maps)
                 for name, x0 in starts] + found
        res = studies.continuation(sc, param=args.param, lo=lo, hi=hi, seeds=seeds,
                                   directions=dirs, engine=args.engine, options=options,
                                   settings=settings)
        rows = None
        if args.table:
            rows = studies.transition_table(res)
            if args.measure:
                measured = studies.measure_transitions(res, sc, rows)
                rows = studies.transition_table(res, measured=measured)
    out = res.to_dict()
    if rows is not None:
        out["table"] = rows
    if args.figure:
        from ..report.continuation_figures import continuation_figure
        out["figures"] = continuation_figure(out, args.figure, sweep=sweep,
                                             observable=args.observable, xlim=(lo, hi))
    if args.json:
        dump_json(out)
        return 0
    print(studies.continuation_summary(res, out.get("figures", ())))
    if rows is not None:
        print()
        print(studies.transition_table_text(rows))
    return 0
