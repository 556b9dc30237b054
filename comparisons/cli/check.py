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

Profile file (TOML), every key documented::

    description = "..."            # one line, shown in the report
    workers = 2                    # optional: processes (default: the CPU count)
    timeout = 120                  # optional: wall-clock limit per engine run [s]

    [tolerances]                   # defaults of every check: the fields of
    state_tol = 1e-6               # mbxval.comparisons.analysis.tolerances.Tolerances

    [options]                      # optional: engine options of every check (a check's own
    drake = { stiffness = 1e8 }    # options table adds to them)

    [[override]]                   # tolerance changes for engines that declare a capability
    when = { contact = "penalty" } # capability = value (tuple capabilities: contains it)
    tolerances = { state_tol = 0.05 }

    [[check]]
    name = "smooth"                # unique; the testcases are CHECK/ENGINE
    scenario = "smooth"            # built-in name, or a TOML file relative to the profile
    set = ["run.t_end=20"]         # optional: --set overrides of the scenario
    engines = ["pinocchio"]        # engines compared with the reference, or "all"
    when = { persistent_contact = true }   # optional: keep only engines declaring these
                                   # capabilities (same matching as [[override]].when)
    reference = "reference"        # optional
    tolerances = { ... }           # optional: this check's tolerance changes
    override = [ { when = {...}, tolerances = {...} } ]   # optional, after the profile's
    lambda1 = 0.06                 # optional: largest exponent for the horizon, or "auto"
                                   # (default: the reference's finite-time exponent along
                                   # the run) or "none" (no horizon: the whole run pointwise)
    spectra = false                # optional: also compare Lyapunov spectra (true: of every
                                   # engine; or a list of engines)
    spectrum = { t_transient = 100.0, t_end = 1000.0 }    # optional: spectrum options (default:
                                   # the scenario's [lyapunov] window; also stop_stderr, blocks)
    spectrum_perturbation = { t_end = 300.0 }   # optional: changes for engines whose spectrum
                                   # is by perturbation (7 runs per period: a shorter window)
    options = { pinocchio = { integrator = "rk45" } }     # optional: engine options
    expect = { exudyn-penalty = { kind = "divergence", growth_rate = [0.1, 0.5],
               window = [2.6, 7.9], reason = "..." } }  # optional: stated findings (kind
                                   # "limitation" or "divergence", with its optional time window:
                                   # shown as KNOWN LIMITATION / EXPECTED DIVERGENCE, never PASS;
                                   # see mbxval.comparisons.analysis.expectations)
    timeout = 60                   # optional: this check's limit per engine run [s]
    table1 = "5b/c"                # optional: the paper's Table 1 column shown by `mbxval report`
                                   # (a key of mbxval.comparisons.analysis.table1.PAPER_TABLE1)
"""
from __future__ import annotations

import contextlib
import time
from pathlib import Path

from ._common import check_output_dir, check_output_file, dump_json, exit_code, parse_perturbations, positive_int

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    parser.add_argument("--profile", default="ci", help="ci (default), full, or a profile TOML file")
    parser.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", help="results folder (default: results/check/PROFILE-STAMP)")
    parser.add_argument("--only", action="append", metavar="CHECK", help="run only this check (repeatable)")
    parser.add_argument("--perturb", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="give ENGINE a modified scenario wherever KEY applies (tests the gate), "
                             "e.g. pinocchio:wall.restitution=0.9")
    parser.add_argument("--workers", type=positive_int, help="parallel processes (default: the "
                                                             "profile's, else the CPU count)")
    parser.add_argument("--overwrite", action="store_true",
                        help="write into an --out that already holds a run")


def run(args) -> int:
    from ..runs.profiles import load_profile
    from ..runs.store import claim_folder, new_run_dir
    profile = load_profile(args.profile)
    perturb = parse_perturbations(args.perturb)
    known = [c.name for c in profile.checks]
    for name in args.only or ():
        if name not in known:
            raise ValueError(f"--only {name}: no such check in profile {profile.name} "
                             f"({', '.join(known)})")
    if args.junit:
        check_output_file(args.junit, "--junit")
    with contextlib.ExitStack() as stack:
        if args.out is not None:
            check_output_dir(args.out, "--out")
            new_run_dir("check", profile.name, args.out, overwrite=args.overwrite)
            stack.enter_context(claim_folder(args.out))
        return _run(args, profile, perturb)


def _run(args, profile, perturb) -> int:
    from ..runs.check import check_cases, junit_xml, run_profile
    from ..runs.compare import save_outcome
    from ..runs.store import new_run_dir, provenance, write_json
    start = time.perf_counter()
    records = run_profile(profile, perturb=perturb, only=args.only, workers=args.workers)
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
    props = {"profile": profile.name, "mbxval": prov["versions"].get("mbxval"),
             "exudyn": prov["versions"].get("exudyn"), "pinocchio": prov["versions"].get("pinocchio"),
             "casadi": prov["versions"].get("casadi"), "numpy": prov["versions"].get("numpy"),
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
