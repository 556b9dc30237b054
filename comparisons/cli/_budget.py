"""One budget per command: every long-running knob in a time and memory estimate, before work.

Each function here takes a command's parsed flags (and what the command built from them: the
scenario, the engine) and refuses (``ValueError``: exit 2, one line naming the knobs to
change) a plan that cannot fit:

* **memory**: what the command will hold (samples, section points, records, states) against
  :func:`~mbxval.comparisons.runs.limits.memory_limit`;
* **time**: the least work the plan must do, from a bounded timed probe of the engine
  (:func:`~mbxval.comparisons.runs.limits.measure_cost`, at most half a second whatever the
  settings), against the command's wall-clock limit; a sweep's against
  :data:`~._common.SWEEP_TIME_LIMIT` (unless ``--allow-long``), and each of its tasks -- a
  basin cell to ``--max-periods``, a bifurcation point through ``--first-transient`` -- at
  its worst against one run's limit, so no single task runs unbounded in a worker.

The work then runs within that limit (:func:`command_deadline`, :mod:`mbxval.reference.clock`):
an estimate that was too low ends in Status.TIME_LIMIT (exit 1), a sweep's finished points
kept in its store.
"""
from __future__ import annotations

import math
import os
import sys

from ..runs.limits import (
    BYTES_PER_SAMPLE,
    RUN_LIMIT,
    TANGENT_FACTOR,
    check_memory,
    check_time,
    format_seconds,
    measure_cost,
    per_time_unit,
    sample_count,
)

__all__ = ["command_deadline", "simulate", "lyapunov", "poincare", "fig8", "crosscheck", "bench",
           "basins", "bifurcation", "continuation", "comparison", "announce"]

#: an estimate above this many seconds is printed on stderr before the work (unless --quiet)
ANNOUNCE = 30.0


def command_deadline(seconds: float | None, what: str = "the command's wall-clock limit"):
    """The block every command runs its work in: runs stop at ``seconds`` (None: no limit)."""
    from mbxval.reference import clock
    return clock.deadline(seconds, what)


def announce(args, command: str, seconds: float, how: str) -> None:
    """One line on stderr for a long estimate (the work gives no other sign on a non-terminal)."""
    if seconds > ANNOUNCE and not getattr(args, "quiet", False) and math.isfinite(seconds):
        print(f"mbxval {command}: estimated {format_seconds(seconds)} ({how})", file=sys.stderr, flush=True)


def _limit(engine) -> float:
    return float(engine.options.get("wall_clock_limit") or RUN_LIMIT)


def _settings(engine) -> str:
    """The engine's settings that set its cost, as given to it (integrator, steps, tolerances)."""
    run = engine.scenario.run
    o = {"integrator": run.integrator, "steps_per_period": run.steps_per_period, "rtol": run.rtol,
         **{k: v for k, v in engine.options.items() if v is not None}}
    keys = ["integrator", "steps_per_period"] + (["rtol"] if o["integrator"] != "rk4" else [])
    keys += [k for k in ("stiffness", "timestep", "time_step", "contact_time", "accuracy") if k in o]
    return ", ".join(f"{k} {o[k]:g}" if isinstance(o[k], float) else f"{k} {o[k]}" for k in keys)


def _unit(sc) -> str:
    return "s" if sc.units == "physical" else "time units"


# ------------------------------------------------------------------------ one run --

def simulate(args, sc, engine) -> float:
    """simulate: the output grid (t_end, dt_out) in memory; t_end at the engine's measured cost
    (its steps_per_period, tolerances, stiffness, timestep ... all in the probe) within the
    engine's wall_clock_limit.  Returns the estimate [s]."""
    span = sc.run.t_end - sc.t0
    n = sample_count(sc.t0, sc.run.t_end, sc.run.dt_out)
    check_memory(n * BYTES_PER_SAMPLE, f"the output grid ({n:.3g} samples)",
                 "raise --dt-out (run.dt_out) or shorten --t-end (run.t_end)")
    cost = measure_cost(engine, span=min(span, 2.0 * sc.period))
    seconds = cost * span
    how = f"{per_time_unit(cost)} with {_settings(engine)}, measured on a short run"
    check_time(seconds, _limit(engine), f"{engine.name} over {span / sc.time_scale:.4g} {_unit(sc)}", how,
               "shorten --t-end (run.t_end), use a cheaper setting (--option, run.*), or allow more "
               "with --option wall_clock_limit=SECONDS")
    announce(args, "simulate", seconds, how)
    return seconds


def lyapunov(args, sc, engine, t_transient: float, t_end: float, method: str) -> float:
    """lyapunov: the transient at the state's cost, the window at the tangent map's (7x: the
    state and six columns; central differences 13x), within the engine's wall_clock_limit."""
    if not (sc.t0 <= t_transient < t_end):
        raise ValueError(f"--t-transient/--t-end: need t0 <= start < end, got {sc.t0:g}, "
                         f"{t_transient:g}, {t_end:g}")
    cost = measure_cost(engine)
    factor = TANGENT_FACTOR if method in ("variational", "perturbation") else 1.0
    seconds = cost * ((t_transient - sc.t0) + factor * (t_end - t_transient))
    how = f"{per_time_unit(cost)} for the state, {factor:g}x over the window for the tangent map"
    check_time(seconds, _limit(engine), f"the {method} spectrum over t in [{t_transient:g}, {t_end:g}]", how,
               "shorten --t-end or --t-transient, or allow more with --option wall_clock_limit=SECONDS")
    announce(args, "lyapunov", seconds, how)
    return seconds


def poincare(args, sc, engine_name: str, t_transient: float, t_end: float, trajectory=None) -> float:
    """poincare: a section point per period to t_end and the phase trajectory (--trajectory A:B,
    T/200 apart) in memory, the run to t_end, the trajectory's run to B and the exponents'
    window (--exponents periods at the tangent map's cost) within the run limit."""
    from mbxval.engines import make_engine
    n = (t_end - sc.t0) / sc.period
    w0, w1 = trajectory or (max(t_end - 50.0, t_transient), t_end)
    n_traj = (w1 - w0 + sc.period) / (sc.period / 200.0)
    check_memory((n + n_traj) * BYTES_PER_SAMPLE, f"a section of {n:.3g} points and a trajectory of "
                 f"{n_traj:.3g} samples", "shorten --t-end or --trajectory")
    eng = make_engine(engine_name, sc)
    cost = measure_cost(eng)
    periods = getattr(args, "exponents", 0) or 0
    seconds = cost * ((t_end - sc.t0) + (w1 - sc.t0) + TANGENT_FACTOR * periods * sc.period)
    how = f"{per_time_unit(cost)} over the first two forcing periods"
    check_time(seconds, _limit(eng), f"{engine_name} over t = {t_end - sc.t0:.4g}"
               + (f" and {periods} periods of exponents" if periods else ""), how,
               "shorten --t-end" + (" or lower --exponents" if periods else ""))
    announce(args, "poincare", seconds, how)
    return seconds


def fig8(args, sc, engine_name: str, steps, t_transient: float, t_end: float) -> float:
    """poincare --fig8: a variational spectrum per --steps N (RK4's cost measured once at the
    scenario's N and scaled by N: a fixed step's cost is per step) and one adaptive, over the
    window, within the run limit."""
    from mbxval.engines import make_engine
    n_ref = sc.run.steps_per_period
    window = (t_transient - sc.t0) + TANGENT_FACTOR * (t_end - t_transient)
    rk4 = measure_cost(make_engine(engine_name, sc.with_run(integrator="rk4", steps_per_period=n_ref)))
    adaptive = measure_cost(make_engine(engine_name, sc.with_run(integrator="dopri5")))
    parts = {f"--steps {n}": rk4 * n / n_ref * window for n in dict.fromkeys(int(n) for n in steps)}
    parts["adaptive"] = adaptive * window
    seconds = sum(parts.values())
    dearest = max(parts, key=parts.get)
    check_time(seconds, RUN_LIMIT, f"Fig. 8 ({len(parts)} spectra over [{t_transient:g}, {t_end:g}])",
               f"RK4 at {per_time_unit(rk4)} for N = {n_ref}, scaled by N; the dearest: {dearest}, "
               f"{format_seconds(parts[dearest])}", "use fewer or smaller --steps, or shorten --t-end")
    announce(args, "poincare", seconds, "Fig. 8, RK4's cost scaled by its steps per period")
    return seconds


# ------------------------------------------------------------------------- checks --

#: memory of one crosscheck state (its reference values and every probe's errors), measured
#: with tracemalloc: 12.5 KB per state at 25 states, rounded up
CROSSCHECK_BYTES_PER_STATE = 16 * 2**10


def crosscheck(args, states: int, what: str = "the crosscheck", flag: str = "--states") -> float:
    """crosscheck: ``states`` random states per parameter set in memory, and at the cost per
    state of a timed crosscheck of two states, within the run limit."""
    import time

    from ..analysis.crosscheck import run_crosscheck
    check_memory(states * CROSSCHECK_BYTES_PER_STATE, f"{what} of {states:.3g} states", f"lower {flag}")
    if states <= 8:
        return 0.0
    run_crosscheck(1, 0)  # warm-up: the engine libraries and their probes load once
    start = time.perf_counter()
    run_crosscheck(2, 0)
    per_state = (time.perf_counter() - start) / 2
    seconds = per_state * states
    how = f"{per_state:.3g} s per state, timed on two"
    check_time(seconds, RUN_LIMIT, f"{what} of {states:.3g} states", how, f"lower {flag}")
    announce(args, "crosscheck", seconds, how)
    return seconds


def bench(args) -> float:
    """bench: the run section's span (--t-run, RK4 and DOPRI5), the spectrum's (--t-lyapunov,
    at the tangent map's cost) on the reference, within the run limit (the engines' and the
    studies' sections are of fixed size)."""
    from mbxval.engines import make_engine
    from mbxval.reference.scenario import MAX_TIME

    from ..bench.reference import hyperchaotic_scenario
    quick = args.quick
    t_run = args.t_run or (1e4 if quick else 1e5)
    t_ly = 0.0 if args.skip_lyapunov else (args.t_lyapunov or (1e4 if quick else 1e5))
    for flag, value in (("--t-run", t_run), ("--t-lyapunov", t_ly)):
        if value > MAX_TIME:
            raise ValueError(f"{flag}: {value:g} is beyond {MAX_TIME:g} (non-dimensional), where a double no "
                             "longer resolves the integration steps")
    sc = hyperchaotic_scenario(min(t_run, 100.0))
    cost = measure_cost(make_engine("reference", sc))
    seconds = cost * (2.0 * t_run + TANGENT_FACTOR * t_ly)
    how = f"the reference at {per_time_unit(cost)}, RK4 and DOPRI5 over --t-run, 7x over --t-lyapunov"
    check_time(seconds, RUN_LIMIT, "the benchmark's run and spectrum sections", how,
               "shorten --t-run or --t-lyapunov (or --skip-lyapunov)")
    announce(args, "bench", seconds, how)
    return seconds


def comparison(jobs: list, scenarios: dict, *, default_timeout: float | None, what: str) -> None:
    """compare / check / report: every planned job at least at the reference's cost on its
    scenario (its span; 7x for a spectrum or the finite-time exponent) within its timeout, and
    every engine's output grid in memory.  ``scenarios``: job key -> Scenario it runs."""
    from mbxval.engines import make_engine
    total_bytes = 0.0
    costs: dict = {}
    for job in jobs:
        sc = scenarios[job.key]
        n = sample_count(sc.t0, sc.run.t_end, sc.run.dt_out)
        if job.kind == "simulate":
            total_bytes += n * BYTES_PER_SAMPLE
        ident = id(sc)
        if ident not in costs:
            costs[ident] = measure_cost(make_engine("reference", sc))
        cost = costs[ident]
        if job.kind == "simulate":
            work = sc.run.t_end - sc.t0
        else:  # a spectrum, or the finite-time exponent along the run: the tangent map's cost
            o = job.spectrum_options
            t_tr = o.get("t_transient", sc.lyapunov.t_transient)
            work = (t_tr - sc.t0) + TANGENT_FACTOR * (o.get("t_end", sc.lyapunov.t_end) - t_tr)
        limit = job.timeout or default_timeout or RUN_LIMIT
        check_time(cost * work, limit, f"{what}: the {job.kind} run of {job.engine} on {sc.name!r}",
                   f"at the reference's {per_time_unit(cost)} at least", "shorten the scenario's "
                   "run.t_end (or its [lyapunov] window), or allow a longer timeout")
    check_memory(total_bytes, f"{what}'s output grids", "raise run.dt_out or shorten run.t_end")


# ------------------------------------------------------------------------- sweeps --

def _sweep_cost(args, scenario) -> tuple[float, int]:
    """(seconds per forcing period of the sweep's engine, workers)."""
    from mbxval.engines import make_engine
    engine = make_engine(args.engine, scenario)
    return measure_cost(engine) * scenario.period, (args.workers or os.cpu_count() or 1)


def _sweep(args, *, command: str, tasks: float, periods_least: float, serial_periods: float,
           task_worst: float, bytes_per_task: float, what: str, advice: str, worst_what: str,
           worst_advice: str, scenario) -> float:
    from ._common import SWEEP_TIME_LIMIT
    check_memory(tasks * bytes_per_task, f"{what} ({tasks:.3g} tasks)", advice)
    per_period, workers = _sweep_cost(args, scenario)
    worst = task_worst * per_period
    check_time(worst, RUN_LIMIT, f"one task of {what} at its worst ({worst_what})",
               f"{per_period:.3g} s per period on {args.engine}", worst_advice)
    seconds = (tasks * periods_least / workers + serial_periods) * per_period
    how = (f"{periods_least:.3g} periods per task at least, {per_period:.3g} s per period on "
           f"{args.engine}, {workers} workers")
    if not args.allow_long:
        check_time(seconds, SWEEP_TIME_LIMIT, what, how, advice + ", or pass --allow-long")
    announce(args, command, seconds, how)
    return seconds


def basins(args, scenario, *, resolution, settings) -> float:
    """basins: every cell at least to its first confirmed classification (--min-periods,
    --chunk; --settle-periods for a non-periodic one, bounded by --max-periods), each cell at
    its worst to --max-periods, each attractor's exponents (--exponent-periods)."""
    s = settings
    first = min(s.max_periods, math.ceil(s.min_periods / s.chunk) * s.chunk)
    least = min(s.max_periods, first + s.chunk, max(s.settle_periods, s.window))
    if s.recurrence:  # cells after the first wave may be recognised sooner
        least = min(least, 12)
    worst = max(s.max_periods, TANGENT_FACTOR * s.exponent_periods)
    return _sweep(args, command="basins", tasks=resolution[0] * resolution[1], periods_least=least,
                  serial_periods=0.0, task_worst=worst, bytes_per_task=2048 + 6 * 8 * 4 * s.window,
                  what=f"the {resolution[0]}x{resolution[1]} grid", advice="lower --resolution",
                  worst_what=f"{s.max_periods} periods (--max-periods)"
                  + (f", exponents over {s.exponent_periods}" if s.exponent_periods else ""),
                  worst_advice="lower --max-periods or --exponent-periods", scenario=scenario)


def bifurcation(args, scenario, *, chains: int, points: int, seeds_to_find: int) -> float:
    """bifurcation: every point's --transient and (at least 20 of) --periods, each chain's
    --first-transient, the seeds still to find (basin cells, in this process), each point at
    its worst with --exponents; --refine adds log2(spacing / TOL) bisections per transition."""
    spacing = None
    least = args.transient + min(args.periods, 20)
    worst = max(args.first_transient, args.transient) + args.periods + TANGENT_FACTOR * args.exponents
    bisections = 0
    if args.refine:
        lo, hi = (float(v) for v in args.range.split(":"))
        spacing = (hi - lo) / max(points - 1, 1)
        bisections = max(0, math.ceil(math.log2(spacing / args.refine)))
    return _sweep(args, command="bifurcation", tasks=points * chains,
                  periods_least=least + args.first_transient / points, serial_periods=60.0 * seeds_to_find,
                  task_worst=worst, bytes_per_task=(args.periods + 1) * 6 * 8 * 4 + 4096,
                  what=f"the bifurcation sweep ({points} values x {chains} chains"
                  + (f", up to {bisections} bisections per transition" if bisections else "") + ")",
                  advice="use fewer --points, --branches or --periods, or shorter --transient/--first-transient",
                  worst_what=f"{max(args.first_transient, args.transient)} transient periods "
                  f"(--first-transient, --transient) and {args.periods} (--periods)"
                  + (f", exponents over {args.exponents} (--exponents)" if args.exponents else ""),
                  worst_advice="lower --first-transient, --transient, --periods or --exponents",
                  scenario=scenario)


#: a corrector step of the continuation: the period map with its variational matrix (7x) and
#: two more for the central difference in the parameter
CORRECTOR_FACTOR = TANGENT_FACTOR + 2.0


def tangent_runs(method: str, scheme: str = "central") -> float:
    """Cost of a period map with its tangent map relative to the state alone: the variational
    equations (:data:`TANGENT_FACTOR`), or the perturbation tangent's runs (the nominal one and
    a perturbed one per state component, two with central differences)."""
    if method == "perturbation":
        return 1.0 + (12.0 if scheme == "central" else 6.0)
    return TANGENT_FACTOR


def continuation(args, scenario, *, seeds: int, scenario_seeds: int, directions: int, settings,
                 engine=None) -> float:
    """continuation: each scenario seed's --transient and period search (--max-period periods)
    and at least one corrector step per seed and direction, by the engine (default the
    reference) at its run options (DOPRI5 at --rtol), within the run limit; a branch at its
    worst (--max-points points of corrector_max steps of --max-period periods) too.  A
    corrector step is a period map with its tangent map (:func:`tangent_runs`) and two more
    for the parameter derivative."""
    from mbxval.engines import make_engine, spectrum_method
    eng = engine or make_engine("reference", scenario.with_run(**settings.orbit.run_options()))
    cost = measure_cost(eng) * scenario.period
    method = settings.orbit.tangent or spectrum_method(eng.capabilities)
    corrector = tangent_runs(method, settings.orbit.tangent_scheme) + 2.0
    k_max = settings.max_period
    search = 0 if args.period else k_max * (k_max + 1) / 2
    least = (scenario_seeds * (settings.transient + search)
             + seeds * directions * corrector * (args.period or 1)) * cost
    how = (f"{cost:.3g} s per period on {eng.name} ({_settings(eng)}), a corrector step "
           f"{corrector:g} periods' runs ({method} tangent), {seeds} seeds")
    check_time(least, RUN_LIMIT, f"the continuation ({settings.transient} transient periods per scenario "
               f"seed, periods up to {k_max})", how, "lower --transient or --max-period")
    branch = settings.max_points * settings.corrector_max * corrector * k_max * cost
    check_time(branch, RUN_LIMIT, f"a branch at its worst (--max-points {settings.max_points} points of "
               f"{settings.corrector_max} corrector steps of up to {k_max} periods)", how,
               "lower --max-points or --max-period")
    announce(args, "continuation", least, how)
    return least
