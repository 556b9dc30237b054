"""Benchmark the engines and the studies: ns per RK4 step, ratio to solve_ivp, every engine's cost
relative to the reference, the studies' throughput (numbers and ratios, measured in one process)."""
from __future__ import annotations

from ._common import dump_json, engine_list, name_list, positive_float

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    parser.add_argument("--quick", action="store_true",
                        help="short spans (t = 1e4 instead of 1e5; numbers are scaled)")
    parser.add_argument("--t-run", type=positive_float, default=None,
                        help="span of the run section (1e5)")
    parser.add_argument("--t-lyapunov", type=positive_float, default=None,
                        help="span of the spectrum (1e5)")
    parser.add_argument("--skip-lyapunov", action="store_true")
    parser.add_argument("--studies", choices=["quick", "full", "skip"], default="quick",
                        help="studies benchmark: quick (per point/cell, extrapolated), full (Fig. 4a "
                             "at 400 points and a 100x100 basin, ~20 min on 2 cores), or skip")
    parser.add_argument("--engines", type=name_list, default=None,
                        help="comma-separated engines for the cost comparison (default: all)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def run(args) -> int:
    from ..bench.reference import run_sections
    from . import _budget
    if args.engines:
        engine_list(args.engines, "--engines")
    _budget.bench(args)
    with _budget.command_deadline(_budget.RUN_LIMIT):
        results = run_sections(quick=args.quick, t_run=args.t_run, t_lyapunov=args.t_lyapunov,
                               skip_lyapunov=args.skip_lyapunov, studies=args.studies,
                               engines=args.engines, quiet=args.quiet)
    if args.json:
        dump_json(results)
    else:
        print("mbxval bench (reference engine; CPU time)")
        for key in ("rk4_ns_per_step", "rk4_variational_ns_per_step", "run_1e5_seconds",
                    "speedup_vs_solve_ivp", "speedup_rk4_vs_solve_ivp", "lyapunov_1e5_seconds"):
            if key in results:
                print(f"  {key:32s} {results[key]:.4g}")
        from mbxval.engines import get_engine
        for name, ratio in results.get("engine_cost_ratio_to_reference", {}).items():
            cost = results["engine_cost_per_time_unit"][name]
            share = results.get("engine_library_share", {}).get(name, float("nan"))
            print(f"  engine {name:18s} {cost * 1e3:10.4g} ms per time unit  x{ratio:8.1f} reference"
                  f"  {100 * share:5.1f} % in its library{'  ' + get_engine(name).bench_note if get_engine(name).bench_note else ''}")
        st = results.get("studies")
        if st:
            from ..bench.studies import summary_lines
            for line in summary_lines(st):
                print("  studies:", line)
        if "max_state_error" in results:
            print(f"  max state error over t <= {results['accuracy_window']:g}: {results['max_state_error']}")
    return 0
