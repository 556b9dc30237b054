"""Run one scenario on several engines and compare each engine with the reference.

  mbxval compare SCENARIO [--engines a,b,c] [--json] [--out DIR] [--set KEY=VALUE]
                 [--option ENGINE:KEY=VALUE] [--spectra] [--lambda1 L] [--tol KEY=VALUE]
                 [--perturb ENGINE:KEY=VALUE]

The engines run in parallel processes (a progress bar on stderr).  Each engine is
compared with the reference (`--reference`, default "reference") on the
common output grid in non-dimensional time: the state error up to the
predictability horizon (the whole run unless the largest exponent λ1 is
positive; by default λ1 is the reference's finite-time exponent along this
very run, `--lambda1 L` gives it, `--lambda1 none` compares the whole run),
the impact sequences matched by constraint and time, the attractor statistics
beyond the horizon, and with --spectra the Lyapunov spectra (the scenario's
[lyapunov] window) in combined error bars.  The tolerances are derived from the two
engines' error laws at the options used and the calibration of this case (the same for
every command; `mbxval tolerances SCENARIO --engine E` prints each with its derivation;
a case or engine setting the committed calibration lacks is calibrated first, which takes
a few extra runs per engine).  --tol KEY=VALUE sets one by hand instead (shown as such);
--profile (default ci) gives the method's parameters and the engines' options, --option
ENGINE:KEY=VALUE adds to them.

--perturb ENGINE:KEY=VALUE gives that engine a modified scenario (same keys
as --set, e.g. `--perturb pinocchio:wall.restitution=0.9` or
`--perturb exudyn-minimal:nondimensional.e=0.9`): a deliberate fault, to see
the comparison catch it.  The results (summary.json, scenario TOML, one
JSON + NPZ per engine) go to --out, default results/compare/SCENARIO-STAMP/.
Exit status: 0 if every pair passed, 1 if one failed, 2 on bad input.
"""
from __future__ import annotations

import math

from ..analysis.tolerances import Tolerances
from ._common import (
    add_scenario_argument,
    check_output_dir,
    check_results_root,
    dump_json,
    engine_list,
    exit_code,
    name_list,
    parse_options,
    parse_perturbations,
    scenario_from_args,
    seconds,
    workers,
)

__all__ = ["add_arguments", "run", "parse_lambda1", "parse_tolerance_args"]


def parse_lambda1(text):
    """--lambda1: a number, 'auto' or 'none' (-> float | 'auto' | None)."""
    t = str(text).strip().lower()
    if t in ("auto", "none"):
        return None if t == "none" else "auto"
    try:
        v = float(t)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise ValueError(f"--lambda1: expected a finite number, auto or none, got {text!r}")
    return v


def parse_tolerance_args(items) -> dict:
    """``["KEY=VALUE", ...]`` -> {key: float}."""
    out = {}
    for item in items or ():
        key, sep, value = str(item).partition("=")
        if not sep:
            raise ValueError(f"--tol {item!r}: expected KEY=VALUE (keys: {', '.join(Tolerances.keys())})")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--tol {key.strip()}: expected a number, got {value!r}") from None
    return out


def add_arguments(parser):
    add_scenario_argument(parser)
    parser.add_argument("--engines", type=name_list,
                        help="comma-separated engine names (default: every engine available here, "
                             "see `mbxval engines`)")
    parser.add_argument("--reference", default="reference", help="the engine compared against "
                                                                 "(default: reference)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--out", help="results folder (default: results/compare/SCENARIO-STAMP)")
    parser.add_argument("--overwrite", action="store_true",
                        help="write into an --out that already holds a run")
    parser.add_argument("--spectra", action="store_true",
                        help="also compare Lyapunov spectra (the scenario's [lyapunov] times)")
    parser.add_argument("--lambda1", default="auto", metavar="L|auto|none",
                        help="largest Lyapunov exponent for the predictability horizon (default auto: "
                             "the reference's finite-time exponent along the run; none: no horizon)")
    parser.add_argument("--profile", default="ci",
                        help="take the method parameters and engine options of this check profile "
                             "(default: ci; see `mbxval check --help`)")
    parser.add_argument("--option", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="an engine option, on top of the profile's (e.g. drake:stiffness=1e8)")
    parser.add_argument("--tol", action="append", default=[], metavar="KEY=VALUE",
                        help=f"set a tolerance by hand instead of deriving it ({', '.join(Tolerances.keys())})")
    parser.add_argument("--perturb", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="give ENGINE a modified scenario, e.g. pinocchio:wall.restitution=0.9")
    parser.add_argument("--workers", type=workers, help="parallel processes (default: CPU count)")
    parser.add_argument("--timeout", type=seconds,
                        help="wall-clock limit per engine run [s] (default: the profile's)")


def run(args) -> int:
    from ..runs.profiles import load_profile
    from ..runs.results_folder import claim_folder, new_run_dir, refuse_reuse
    scenario = scenario_from_args(args)
    engines = engine_list(args.engines, "--engines")
    engine_list([args.reference], "--reference")
    profile = load_profile(args.profile)
    by_hand = {k: (v, "--tol on the command line") for k, v in parse_tolerance_args(args.tol).items()}
    Tolerances().updated({k: v for k, (v, _) in by_hand.items()}, where="--tol")
    lambda1 = parse_lambda1(args.lambda1)
    perturb = parse_perturbations(args.perturb)
    options = engine_option_args(args.option, profile.options)
    _preflight(scenario, engines, args.reference, perturb, options)
    if args.out is None:  # outputs checked before any work
        check_results_root("compare")
    else:
        check_output_dir(args.out, "--out")
        refuse_reuse(args.out, args.overwrite)
    _budget(args, scenario, engines, profile, by_hand, options, lambda1, perturb)
    if args.out is None:
        return _run(args, scenario, engines, profile, by_hand, options, lambda1, perturb)
    new_run_dir("compare", scenario.name, args.out, overwrite=args.overwrite)
    with claim_folder(args.out):
        return _run(args, scenario, engines, profile, by_hand, options, lambda1, perturb)


def engine_option_args(items, base: dict | None = None) -> dict:
    """``["ENGINE:KEY=VALUE", ...]`` on top of ``base`` -> {engine: {key: value}} (names checked)."""
    from mbxval.engines import ENGINES
    out = {e: dict(o) for e, o in (base or {}).items()}
    for item in items or ():
        engine, sep, assignment = str(item).partition(":")
        if not sep or engine not in ENGINES:
            raise ValueError(f"--option {item!r}: expected ENGINE:KEY=VALUE with a known engine "
                             f"({', '.join(ENGINES)})")
        out.setdefault(engine, {}).update(parse_options([assignment], "--option"))
    return out


def _preflight(scenario, engines, reference, perturb, options) -> None:
    """Before any run: something to compare, perturbations of engines that run, every engine
    buildable with its options on its (perturbed) scenario."""
    from ..runs.compare import perturb_scenario
    from ..runs.preflight import check_engines, check_perturbations, require_comparison
    require_comparison(engines, reference, "--engines")
    check_perturbations(perturb, engines, reference)
    for name in dict.fromkeys([reference, *engines]):
        target = perturb_scenario(scenario, perturb[name]) if name in perturb else scenario
        check_engines(target or scenario, [name], {name: options.get(name, {})}, f"engine {name}")


def _budget(args, scenario, engines, profile, by_hand, options, lambda1, perturb) -> None:
    """Every planned run within its timeout (at the reference's cost at least), the output grids
    in memory: before any run."""
    from ..runs.check import plan_jobs
    from ..runs.compare import plan_scenario
    from ._budget import comparison
    plan = plan_scenario(scenario, engines, reference=args.reference, sets=args.set,
                         tolerances=profile.tolerances, by_hand=by_hand, engine_options=options,
                         perturb=perturb, spectra=args.spectra, lambda1=lambda1,
                         timeout=args.timeout or profile.timeout)
    jobs, scenarios = plan_jobs([plan])
    comparison(jobs, scenarios, default_timeout=args.timeout or profile.timeout, what="compare")


def _run(args, scenario, engines, profile, by_hand, options, lambda1, perturb) -> int:
    from ..runs.compare import format_pair, run_scenario, save_outcome
    from ..runs.results_folder import new_run_dir, provenance
    outcome = run_scenario(scenario, engines, reference=args.reference, tolerances=profile.tolerances,
                           by_hand=by_hand, sets=args.set, engine_options=options, perturb=perturb,
                           spectra=args.spectra, lambda1=lambda1, workers=args.workers,
                           timeout=args.timeout or profile.timeout)
    summary = outcome.to_dict()
    summary["provenance"] = provenance(timings=outcome.timings)
    folder = new_run_dir("compare", scenario.name, args.out, overwrite=True)
    save_outcome(folder, outcome, summary)
    summary["results_folder"] = str(folder)
    if args.json:
        dump_json(summary)
    else:
        print(f"scenario {scenario.name}: {len(outcome.engines)} engines against {args.reference}")
        for p in summary["pairs"]:
            print(format_pair(p))
        print(f"{'PASSED' if summary['passed'] else 'FAILED'}  (results in {folder})")
    return exit_code(outcome.crashes, summary["passed"])
