"""The consistency gate: run a profile's scenarios on the engines and compare them with the reference.

  mbxval check [--profile ci|full|FILE] [--junit FILE] [--json] [--out DIR]
               [--only CHECK] [--perturb ENGINE:KEY=VALUE] [--workers N]

Prints one line per check (CHECK/ENGINE against the reference), writes JUnit
XML with --junit (one testcase per line, a failing comparison is a
<failure>), stores every run under --out (default results/check/PROFILE-STAMP/)
and exits 0 only if every check passed (1 otherwise, 2 on bad input).

The ``ci`` profile (comparisons/profiles/ci.toml) is the CI gate and takes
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
    state_tol = 1e-6               # mbxval.comparisons.compare.Tolerances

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
    timeout = 60                   # optional: this check's limit per engine run [s]
    table1 = "5b/c"                # optional: the paper's Table 1 column shown by `mbxval report`
                                   # (a key of mbxval.comparisons.table1.PAPER_TABLE1)
"""
from __future__ import annotations

import sys
import time
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from ._common import dump_json
from .compare import Tolerances

__all__ = ["PROFILE_DIR", "Profile", "CheckSpec", "load_profile", "select_engines", "run_profile",
           "junit_xml",
           "add_arguments", "run"]

PROFILE_DIR = Path(__file__).with_name("profiles")

_PROFILE_KEYS = {"description", "workers", "timeout", "tolerances", "override", "check"}
_CHECK_KEYS = {"name", "scenario", "set", "engines", "when", "reference", "tolerances", "override",
               "lambda1", "spectra", "spectrum", "spectrum_perturbation", "options", "timeout", "table1"}


@dataclass
class CheckSpec:
    """One [[check]] of a profile, validated."""

    name: str
    scenario: str
    overrides: list
    engines: list
    reference: str
    tolerances: Tolerances
    override: list
    lambda1: float | None
    spectra: object
    spectrum: dict
    options: dict
    timeout: float | None
    table1: str | None = None
    spectrum_perturbation: dict = field(default_factory=dict)


@dataclass
class Profile:
    """A profile: its checks plus the profile-wide tolerances and overrides (what `compare` uses)."""

    name: str
    description: str
    workers: int | None
    checks: list = field(default_factory=list)
    path: Path | None = None
    tolerances: Tolerances = field(default_factory=Tolerances)
    overrides: list = field(default_factory=list)


def _profile_path(profile: str) -> Path:
    path = PROFILE_DIR / f"{profile}.toml"
    if path.is_file():
        return path
    path = Path(profile)
    if path.is_file():
        return path
    known = ", ".join(sorted(p.stem for p in PROFILE_DIR.glob("*.toml")))
    raise ValueError(f"--profile {profile!r}: not a built-in profile ({known}) and no such file")


def _unknown(where: str, table: dict, allowed: set):
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table, got {table!r}")
    extra = sorted(set(table) - allowed)
    if extra:
        raise ValueError(f"{where}.{extra[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _overrides(where: str, items) -> list:
    if not isinstance(items, list):
        raise ValueError(f"{where}: expected a list of {{when, tolerances}} tables")
    import dataclasses

    from mbxval.engines import Capabilities
    caps = [f.name for f in dataclasses.fields(Capabilities)]
    for k, ov in enumerate(items):
        _unknown(f"{where}[{k}]", ov, {"when", "tolerances"})
        if not isinstance(ov.get("when", {}), dict) or not ov.get("when"):
            raise ValueError(f"{where}[{k}].when: expected a table of capability = value")
        for key in ov["when"]:
            if key not in caps:
                raise ValueError(f"{where}[{k}].when.{key}: not a capability (known: {', '.join(caps)})")
        Tolerances().updated(ov.get("tolerances", {}), where=f"{where}[{k}].tolerances")
    return items


def _timeout(where: str, v):
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
        raise ValueError(f"{where}: expected a positive number of seconds, got {v!r}")
    return float(v)


def load_profile(profile: str) -> Profile:
    """A profile by built-in name (``ci``, ``full``) or path, validated (errors name the key)."""
    from mbxval.engines import ENGINES
    from mbxval.reference.scenario import builtin_scenarios
    path = _profile_path(profile)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"profile {path.name}: invalid TOML: {exc}") from None
    _unknown("profile", data, _PROFILE_KEYS)
    base = Tolerances().updated(data.get("tolerances", {}), where="tolerances")
    overrides = _overrides("override", data.get("override", []))
    timeout = _timeout("timeout", data.get("timeout"))
    workers = data.get("workers")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    checks = data.get("check", [])
    if not isinstance(checks, list) or not checks:
        raise ValueError("check: a profile needs at least one [[check]]")
    out = Profile(name=path.stem, description=str(data.get("description", "")), workers=workers, path=path,
                  tolerances=base, overrides=overrides)
    seen = set()
    for i, c in enumerate(checks):
        where = f"check[{i}]"
        _unknown(where, c, _CHECK_KEYS)
        for key in ("name", "scenario", "engines"):
            if key not in c:
                raise ValueError(f"{where}.{key}: missing")
        name = str(c["name"])
        if name in seen or "/" in name or "|" in name:
            raise ValueError(f"{where}.name: {name!r} is repeated or contains '/' or '|'")
        seen.add(name)
        scen = str(c["scenario"])
        if scen not in builtin_scenarios():
            rel = (path.parent / scen)
            if not rel.is_file():
                raise ValueError(f"{where}.scenario: {scen!r} is not a built-in scenario "
                                 f"({', '.join(builtin_scenarios())}) and no such file")
            scen = str(rel)
        engines = c["engines"]
        if engines == "all":
            engines = list(ENGINES)
        if not isinstance(engines, list) or not all(isinstance(e, str) for e in engines):
            raise ValueError(f"{where}.engines: expected a list of engine names or \"all\"")
        reference = str(c.get("reference", "reference"))
        for e in engines + [reference]:
            if e not in ENGINES:
                raise ValueError(f"{where}.engines: unknown engine {e!r} (known: {', '.join(ENGINES)})")
        if "when" in c:
            engines = select_engines(engines, c["when"], f"{where}.when")
        sets = c.get("set", [])
        if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
            raise ValueError(f"{where}.set: expected a list of \"KEY=VALUE\" strings")
        lam = c.get("lambda1", "auto")
        if isinstance(lam, str) and lam in ("auto", "none"):
            lam = None if lam == "none" else "auto"
        elif isinstance(lam, bool) or not isinstance(lam, (int, float)):
            raise ValueError(f"{where}.lambda1: expected a number, \"auto\" or \"none\", got {lam!r}")
        else:
            lam = float(lam)
        table1 = c.get("table1")
        if table1 is not None:
            from .table1 import PAPER_TABLE1
            if table1 not in PAPER_TABLE1:
                raise ValueError(f"{where}.table1: {table1!r} is not a column of Table 1 "
                                 f"({', '.join(PAPER_TABLE1)})")
        options = c.get("options", {})
        _unknown(f"{where}.options", options, set(ENGINES))
        spectrum = c.get("spectrum", {})
        sp_pert = c.get("spectrum_perturbation", {})
        for key, val in (("spectrum", spectrum), ("spectrum_perturbation", sp_pert)):
            if not isinstance(val, dict):
                raise ValueError(f"{where}.{key}: expected a table of spectrum options")
        spectra = c.get("spectra", False)
        if isinstance(spectra, list):
            bad = [e for e in spectra if e not in engines + [reference]]
            if bad:
                raise ValueError(f"{where}.spectra: {bad[0]!r} is not an engine of this check")
        elif not isinstance(spectra, bool):
            raise ValueError(f"{where}.spectra: expected true, false or a list of engines")
        out.checks.append(CheckSpec(
            name=name, scenario=scen, overrides=sets, engines=engines, reference=reference,
            tolerances=base.updated(c.get("tolerances", {}), where=f"{where}.tolerances"),
            override=overrides + _overrides(f"{where}.override", c.get("override", [])),
            lambda1=lam, spectra=spectra, spectrum=spectrum, spectrum_perturbation=sp_pert, options=options,
            timeout=_timeout(f"{where}.timeout", c.get("timeout", timeout)), table1=table1))
    return out


def select_engines(engines: list, when: dict, where: str = "when") -> list:
    """The engines among ``engines`` whose capabilities match ``when`` (see ``tolerances_for``)."""
    from mbxval.engines import get_engine

    from .compare_cmd import _matches
    if not isinstance(when, dict) or not when:
        raise ValueError(f"{where}: expected a table of capability = value")
    keep = []
    for e in engines:
        try:
            caps = get_engine(e).capabilities
        except ImportError:
            keep.append(e)  # cannot tell: run it, and let the run report the missing library
            continue
        if _matches(caps, when, where.rsplit(".when", 1)[0]):
            keep.append(e)
    return keep


# --------------------------------------------------------------------- run --

def run_profile(profile: Profile, *, perturb: dict | None = None, only=None, workers: int | None = None,
                progress: bool = True) -> list[dict]:
    """Run the profile's checks (all engine runs of all checks share one process pool).

    Returns one record per check: {"check": CheckSpec, "outcome": ScenarioOutcome}.
    """
    from mbxval.reference import load_scenario

    from .compare_cmd import _applies, plan_scenario, run_jobs, stderr_progress
    checks = [c for c in profile.checks if not only or c.name in only]
    if only:
        missing = sorted(set(only) - {c.name for c in checks})
        if missing:
            raise ValueError(f"--only {missing[0]}: no such check in profile {profile.name} "
                             f"({', '.join(c.name for c in profile.checks)})")
    perturb = perturb or {}
    plans = []
    for c in checks:
        sc = load_scenario(c.scenario, c.overrides)
        plans.append(plan_scenario(sc, c.engines, reference=c.reference, tolerances=c.tolerances,
                                   overrides=c.override, perturb=perturb, strict_perturb=False,
                                   spectra=c.spectra, spectrum_options=c.spectrum,
                                   spectrum_perturbation=c.spectrum_perturbation, lambda1=c.lambda1,
                                   engine_options=c.options, timeout=c.timeout, label=c.name))
    for engine, assignments in perturb.items():
        for a in assignments:
            if not any(engine in p.engines and _applies(a, p.scenario) for p in plans):
                raise ValueError(f"--perturb {engine}:{a}: applies to no check of profile {profile.name} "
                                 f"(the engine is not run, or the key belongs to the other kind of model)")
    jobs = [j for p in plans for j in p.jobs]
    if progress:
        print(f"mbxval check: profile {profile.name}, {len(checks)} checks, {len(jobs)} engine runs",
              file=sys.stderr, flush=True)
    start = time.perf_counter()
    outcomes = run_jobs(jobs, workers=workers or profile.workers,
                        progress=stderr_progress("check") if progress else None)
    wall = time.perf_counter() - start
    return [{"check": c, "outcome": p.assemble(outcomes, wall=wall)} for c, p in zip(checks, plans)]


def _cases(records) -> list[dict]:
    """One testcase per (check, engine pair): name, passed, line, reasons, time."""
    from .compare_cmd import format_pair
    cases = []
    width = max([len(f"{r['check'].name}/{p['engine']}") for r in records for p in r["outcome"].pair_dicts()],
                default=17)
    for rec in records:
        c, o = rec["check"], rec["outcome"]
        for p in o.pair_dicts():
            t = o.timings.get(f"simulate {p['engine']}", 0.0)
            t += o.timings.get(f"spectrum {p['engine']}", 0.0)
            perturbed = o.perturbed.get(p["engine"])
            line = format_pair(p, f"{c.name}/{p['engine']}", width)
            if perturbed:
                line = line.replace("\n", f"  [perturbed: {', '.join(perturbed)}]\n", 1) \
                    if "\n" in line else line + f"  [perturbed: {', '.join(perturbed)}]"
            cases.append({"check": c.name, "engine": p["engine"], "scenario": o.scenario.name,
                          "passed": p["passed"], "reasons": p.get("reasons", []), "line": line,
                          "time": float(t), "pair": p})
    return cases


def junit_xml(profile: Profile, cases: list[dict], *, wall: float, properties: dict | None = None) -> bytes:
    """JUnit XML: one <testsuite> for the profile, one <testcase> per check line."""
    failures = sum(not c["passed"] for c in cases)
    suites = ET.Element("testsuites", name="mbxval check", tests=str(len(cases)), failures=str(failures),
                        errors="0", time=f"{wall:.3f}")
    suite = ET.SubElement(suites, "testsuite", name=f"mbxval check {profile.name}", tests=str(len(cases)),
                          failures=str(failures), errors="0", skipped="0", time=f"{wall:.3f}")
    props = ET.SubElement(suite, "properties")
    for key, value in (properties or {}).items():
        ET.SubElement(props, "property", name=str(key), value=str(value))
    for c in cases:
        tc = ET.SubElement(suite, "testcase", classname=f"mbxval.check.{c['check']}", name=c["engine"],
                           time=f"{c['time']:.3f}")
        if not c["passed"]:
            reasons = c["reasons"] or ["failed"]
            fail = ET.SubElement(tc, "failure", message=reasons[0], type="ComparisonFailure")
            fail.text = "\n".join(reasons)
        out = ET.SubElement(tc, "system-out")
        out.text = c["line"]
    ET.indent(suites)
    return ET.tostring(suites, encoding="utf-8", xml_declaration=True)


# --------------------------------------------------------------------- CLI --

def add_arguments(parser):
    parser.add_argument("--profile", default="ci", help="ci (default), full, or a profile TOML file")
    parser.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", help="results folder (default: results/check/PROFILE-STAMP)")
    parser.add_argument("--only", action="append", metavar="CHECK", help="run only this check (repeatable)")
    parser.add_argument("--perturb", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="give ENGINE a modified scenario wherever KEY applies (tests the gate), "
                             "e.g. pinocchio:wall.restitution=0.9")
    parser.add_argument("--workers", type=int, help="parallel processes (default: the profile's, "
                                                    "else the CPU count)")


def run(args) -> int:
    from .compare_cmd import parse_perturbations, save_outcome
    from .store import new_run_dir, provenance
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: must be at least 1, got {args.workers}")
    profile = load_profile(args.profile)
    perturb = parse_perturbations(args.perturb)
    start = time.perf_counter()
    records = run_profile(profile, perturb=perturb, only=args.only, workers=args.workers)
    wall = time.perf_counter() - start
    cases = _cases(records)
    passed = bool(cases) and all(c["passed"] for c in cases)
    prov = provenance(timings={"total": wall})
    folder = new_run_dir("check", profile.name, args.out)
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
    with open(folder / "check.json", "w") as fh:
        dump_json(result, fh)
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
    return 0 if passed else 1
