"""The consistency gate: run a profile's scenarios on the engines and compare them with the reference.

  mbxval check [--profile ci|full|FILE] [--junit FILE] [--json] [--out DIR]
               [--only CHECK] [--perturb ENGINE:KEY=VALUE] [--workers N]

Prints one line per check (CHECK/ENGINE against the reference), writes JUnit
XML with --junit (one testcase per line, a failing comparison is a
<failure>), stores every run under --out (default results/check/PROFILE-STAMP/)
and exits 0 only if every check passed (1 otherwise, 2 on bad input).

The ``ci`` profile (comparisons/runs/profiles/ci.toml) is the CI gate and takes
about two minutes on two cores; ``full`` adds long chaotic runs, statistics
beyond the predictability horizon and Lyapunov spectra.  --profile also takes
the path of a profile file of one's own.

Testing the gate itself: --perturb ENGINE:KEY=VALUE hands ENGINE a modified
scenario in every check where KEY applies (scenario keys as for --set:
``wall.restitution`` in a physical scenario, ``nondimensional.e`` in a
non-dimensional one), e.g. ``mbxval check --perturb pinocchio:wall.restitution=0.9``
must fail.  A perturbation that applies to no check is an error.

The profile file format follows (``mbxval.comparisons.runs.profiles.PROFILE_FORMAT``).
"""
from __future__ import annotations

import contextlib
import time
from pathlib import Path

from ..runs.profiles import PROFILE_FORMAT
from ._common import (
    check_output_dir,
    check_output_file,
    check_results_root,
    dump_json,
    exit_code,
    parse_perturbations,
    workers,
)

__all__ = ["add_arguments", "run"]

__doc__ += "\n" + PROFILE_FORMAT


def add_arguments(parser):
    parser.add_argument("--profile", default="ci", help="ci (default), full, or a profile TOML file")
    parser.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", help="results folder (default: results/check/PROFILE-STAMP)")
    parser.add_argument("--only", action="append", metavar="CHECK", help="run only this check (repeatable)")
    parser.add_argument("--perturb", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="give ENGINE a modified scenario wherever KEY applies (tests the gate), "
                             "e.g. pinocchio:wall.restitution=0.9")
    parser.add_argument("--workers", type=workers, help="parallel processes (default: the "
                                                             "profile's, else the CPU count)")
    parser.add_argument("--overwrite", action="store_true",
                        help="write into an --out that already holds a run")


def run(args) -> int:
    from ..runs.profiles import load_profile
    from ..runs.results_folder import claim_folder, new_run_dir, refuse_reuse
    profile = load_profile(args.profile)
    perturb = parse_perturbations(args.perturb)
    known = [c.name for c in profile.checks]
    for name in args.only or ():
        if name not in known:
            raise ValueError(f"--only {name}: no such check in profile {profile.name} "
                             f"({', '.join(known)})")
    from ..runs.check import plan_jobs, plan_profile
    from ..runs.preflight import preflight_checks
    from ._budget import comparison
    preflight_checks([c for c in profile.checks if not args.only or c.name in args.only], perturb)
    checks, plans = plan_profile(profile, perturb=perturb, only=args.only)
    if args.junit:  # outputs checked before any work
        check_output_file(args.junit, "--junit")
    if args.out is not None:
        check_output_dir(args.out, "--out")
        refuse_reuse(args.out, args.overwrite)
    else:
        check_results_root("check")
    jobs, scenarios = plan_jobs(plans)
    comparison(jobs, scenarios, default_timeout=profile.timeout, what=f"check {profile.name}")
    with contextlib.ExitStack() as stack:
        if args.out is not None:
            new_run_dir("check", profile.name, args.out, overwrite=args.overwrite)
            stack.enter_context(claim_folder(args.out))
        return _run(args, profile, perturb, checks, plans)


def _run(args, profile, perturb, checks, plans) -> int:
    from ..runs.check import check_cases, junit_xml, run_plans
    from ..runs.compare import save_outcome
    from ..runs.results_folder import new_run_dir, provenance, write_json
    start = time.perf_counter()
    records = run_plans(profile, checks, plans, workers=args.workers)
    wall = time.perf_counter() - start
    cases = check_cases(records)
    crashes = [c for rec in records for c in rec["outcome"].crashes]
    passed = bool(cases) and all(c["passed"] for c in cases) and not crashes
    prov = provenance(timings={"total": wall})
    folder = new_run_dir("check", profile.name, args.out, overwrite=True)
    checks_json = []
    for rec in records:
        c, o = rec["check"], rec["outcome"]
        summary = o.to_dict()
        summary["check"] = c.name
        save_outcome(folder / c.name, o, {**summary, "provenance": prov})
        checks_json.append(summary)
    result = {"profile": profile.name, "description": profile.description, "passed": passed,
              "checks": [{k: c[k] for k in ("check", "engine", "scenario", "passed", "reasons", "time")}
                         for c in cases],
              "comparisons": checks_json, "perturbed": perturb, "wall_time": wall, "provenance": prov}
    write_json(folder / "check.json", result)
    git = prov.get("git") or {}
    props = {"profile": profile.name, **{k: v for k, v in prov["versions"].items() if v},
             "git": git.get("commit", "unknown"), "host": prov["host"]["name"],
             "perturbed": "; ".join(f"{e}:{a}" for e, v in perturb.items() for a in v) or "none"}
    xml = junit_xml(profile, cases, wall=wall, properties=props)
    (folder / "junit.xml").write_bytes(xml)
    if args.junit:
        Path(args.junit).parent.mkdir(parents=True, exist_ok=True)
        Path(args.junit).write_bytes(xml)
    if args.json:
        dump_json(result)
    else:
        for c in cases:
            print(c["line"])
        n_fail = sum(not c["passed"] for c in cases)
        verdict = "PASSED" if passed else f"FAILED ({n_fail} of {len(cases)} checks)"
        print(f"{verdict}  profile {profile.name}, {len(cases)} checks in {wall:.0f} s "
              f"(results in {folder})")
    return exit_code(crashes, passed)
