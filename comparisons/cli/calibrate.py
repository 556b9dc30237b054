"""Measure the engines' error laws on the profiles' cases: the calibration every tolerance derives from.

  mbxval calibrate [--profile ci --profile paper] [--engines a,b] [--only CHECK]
                   [--out FILE] [--merge] [--workers N] [--json]

For every check of the profiles (default: ci and paper, the CI gate and the verification
report) each engine, and the reference at the options the check runs it with, is run at
its error law's setting and at the neighbouring values (RK4's step ×2 and ÷2, a tolerance
×10 and ÷10, a wall's stiffness ×4 and ÷4, a contact time ×2 and ÷2; see
mbxval.engines.laws) and compared with the converged reference (DOPRI5, rtol 1e-13)
exactly as a check compares; each case also gets its arithmetic floor (the reference
against its contracted build and a one-ulp shift of its initial state) and the facts of
its impacts.  The result, with the versions and the machine it was measured on, replaces
FILE (default: the calibration mbxval reads, reports/workprecision/calibration.json in a
checkout; --merge keeps what FILE has and measures only what it lacks).  Commit it: every command derives
its tolerances from it (`mbxval tolerances` shows how).  About 15 minutes on 2 cores for
ci and paper.
"""
from __future__ import annotations

import time
from pathlib import Path

from ._common import check_output_file, dump_json, name_list, positive_int

__all__ = ["add_arguments", "run"]


def add_arguments(parser):
    parser.add_argument("--profile", action="append", metavar="NAME|FILE",
                        help="a check profile whose cases to calibrate (repeatable; default: ci and paper)")
    parser.add_argument("--engines", type=name_list, help="only these engines (and the reference)")
    parser.add_argument("--only", action="append", metavar="CHECK", help="only this check (repeatable)")
    parser.add_argument("--out", help="the calibration file to write (default: the one mbxval reads)")
    parser.add_argument("--merge", action="store_true", help="keep FILE and measure only what it lacks")
    parser.add_argument("--workers", type=positive_int, help="parallel processes (default: CPU count)")
    parser.add_argument("--json", action="store_true", help="print a summary as JSON")


def run(args) -> int:
    from ..analysis.calibration import Calibration, default_calibration_path, load_calibration
    from ..runs.calibrate import calibrate, entries_of_profile
    from ..runs.profiles import load_profile
    from ..runs.results_folder import provenance
    from ._common import engine_list
    profiles = [load_profile(p) for p in (args.profile or ["ci", "paper"])]
    engines = engine_list(args.engines, "--engines") if args.engines else None
    out = Path(args.out) if args.out else default_calibration_path()
    check_output_file(str(out), "--out")
    entries = []
    for prof in profiles:
        checks = [c for c in prof.checks if not args.only or c.name in args.only]
        sub = type(prof)(**{**prof.__dict__, "checks": checks})
        entries += [e for e in entries_of_profile(sub)
                    if engines is None or e.engine in engines or e.engine == "reference"]
    if args.only and not entries:
        raise ValueError(f"--only {', '.join(args.only)}: no such check in the profiles")
    entries = list(dict.fromkeys(entries))
    # --merge: FILE's cases stay, and only what it lacks (a case, an engine's law, its setting)
    # is measured
    cal = load_calibration(out) if args.merge else Calibration(path=str(out))
    if args.merge:
        from ..runs.calibrate import missing_entries
        entries = missing_entries(entries, cal)
    start = time.perf_counter()
    calibrate(entries, workers=args.workers, progress=True, calibration=cal)
    wall = time.perf_counter() - start
    cal.data["generated"] = provenance(timings={"total": wall})
    cal.data["profiles"] = sorted({p.name for p in profiles} | set(cal.data.get("profiles", [])))
    cal.path = str(out)
    cal.write(out)
    summary = {"file": str(out), "cases": len({e.case for e in entries}), "entries": len(entries),
               "wall_time": wall}
    if args.json:
        dump_json(summary)
    else:
        print(f"calibrated {summary['entries']} engine settings on {summary['cases']} cases in "
              f"{wall:.0f} s: {out}")
    return 0
