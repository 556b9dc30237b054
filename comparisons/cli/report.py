"""Write the verification report: one self-contained HTML page plus summary.json.

  mbxval report [SCENARIO ...] [--out reports/NAME] [--profile paper] [--engines a,b]
                [--spectra | --no-spectra] [--no-crosscheck] [--set KEY=VALUE]

Runs each scenario on the engines, compares them with the reference (as
`mbxval compare`), runs the model crosscheck (`mbxval crosscheck`) and the
errata checks, and writes OUT/index.html and OUT/summary.json (the engines'
raw runs go to the results folder, results/report/NAME-STAMP/).  The page
opens from disk with no network: figures are embedded PNGs, styles inline.
It shows, at the top, the verdict; per scenario the engines' ψ(t) overlaid,
the error growth against the predictability horizon, an impact timeline per
engine, the Lyapunov spectra side by side with error bars and, where the
scenario is one of the paper's, Table 1; then the crosscheck table, the
errata, the engine-choice section when reports/workprecision/ holds the
results of `mbxval workprecision` (the report never runs that study), and
the provenance.

Without SCENARIO the scenarios are the [[check]] entries of the profile
(default ``paper``: comparisons/runs/profiles/paper.toml, the paper's cases -- edit
or extend it there, its format is that of `mbxval check` profiles plus
``table1``).  A SCENARIO named on the command line uses its profile entry if
there is one, else every engine with the profile's tolerances.
"""
from __future__ import annotations

import sys
from pathlib import Path

from ._common import (
    check_output_dir,
    check_results_root,
    dump_json,
    engine_list,
    exit_code,
    name_list,
    parse_perturbations,
    positive_int,
    workers,
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    parser.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                        help="scenarios to report (default: the profile's)")
    parser.add_argument("--out", help="output folder (default: reports/PROFILE)")
    parser.add_argument("--profile", default="paper", help="profile with the scenario list and tolerances "
                                                           "(default: paper)")
    parser.add_argument("--engines", type=name_list,
                        help="comma-separated engines (default: the profile's, or all available)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of every scenario (repeatable)")
    sp = parser.add_mutually_exclusive_group()
    sp.add_argument("--spectra", dest="spectra", action="store_true", default=None,
                    help="compute Lyapunov spectra for every scenario")
    sp.add_argument("--no-spectra", dest="spectra", action="store_false", help="skip all spectra")
    parser.add_argument("--no-crosscheck", action="store_true", help="skip the model crosscheck")
    parser.add_argument("--crosscheck-states", type=positive_int, default=50, metavar="N",
                        help="random states per crosscheck (default 50)")
    parser.add_argument("--perturb", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="give ENGINE a modified scenario (see `mbxval check --help`)")
    parser.add_argument("--workers", type=workers, help="parallel processes (default: the CPU count)")
    parser.add_argument("--json", action="store_true", help="print summary.json")


def run(args) -> int:
    from ..report.build import build_report, report_checks, write_report
    from ..runs.profiles import load_profile
    from ..runs.results_folder import new_run_dir
    profile = load_profile(args.profile)
    engines = engine_list(args.engines, "--engines") if args.engines else None
    checks = report_checks(profile, args.scenarios, engines=engines, sets=args.set, spectra=args.spectra)
    perturb = parse_perturbations(args.perturb)
    import dataclasses

    from ..runs.check import plan_jobs, plan_profile
    from ..runs.preflight import preflight_checks
    from . import _budget
    preflight_checks(checks, perturb)
    _, plans = plan_profile(dataclasses.replace(profile, checks=list(checks)), perturb=perturb)
    out = Path(args.out) if args.out else Path("reports") / profile.name
    check_output_dir(out, "--out")  # outputs checked before any work
    check_results_root("report")  # the engines' raw runs go there
    jobs, scenarios = plan_jobs(plans)
    _budget.comparison(jobs, scenarios, default_timeout=profile.timeout, what=f"report {profile.name}")
    if not args.no_crosscheck:
        _budget.crosscheck(args, args.crosscheck_states, "the report's crosscheck", "--crosscheck-states")
    data = build_report(profile, checks, perturb=perturb, workers=args.workers,
                        crosscheck=not args.no_crosscheck, crosscheck_states=args.crosscheck_states)
    results = new_run_dir("report", out.name)
    summary = write_report(out, profile, data, results_dir=results)
    if args.json:
        dump_json(summary)
    size = (out / "index.html").stat().st_size
    print(f"{'PASS' if summary['passed'] else 'FAIL'}: report {out / 'index.html'} ({size / 1e6:.2f} MB), "
          f"summary {out / 'summary.json'}; runs in {results}", file=sys.stderr if args.json else sys.stdout)
    crashes = [c for rec in data["records"] for c in rec["outcome"].crashes]
    return exit_code(crashes, summary["passed"])
