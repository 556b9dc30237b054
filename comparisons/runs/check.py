"""The consistency gate: run a profile's checks on the engines and compare each with the reference.

:func:`run_profile` plans every check of a :class:`~.profiles.Profile` (all
engine runs of all checks share one process pool), :func:`check_cases` turns
the outcomes into one case per (check, engine) and :func:`junit_xml` into
JUnit XML.  The command is ``mbxval check`` (:mod:`mbxval.comparisons.cli.check`).
"""
from __future__ import annotations

import time
import xml.etree.ElementTree as ET

from .profiles import Profile

__all__ = ["run_profile", "plan_profile", "run_plans", "plan_jobs", "check_cases", "junit_xml"]


def plan_profile(profile: Profile, *, perturb: dict | None = None, only=None) -> tuple[list, list]:
    """``(checks, plans)``: the profile's checks (``only``: those named) and the
    :class:`~.compare.Plan` of each (tolerances not yet derived), every perturbation checked to
    apply somewhere."""
    from mbxval.reference import load_scenario

    from .compare import perturbation_applies, plan_scenario
    checks = [c for c in profile.checks if not only or c.name in only]
    if only:
        missing = sorted(set(only) - {c.name for c in checks})
        if missing:
            raise ValueError(f"only: {missing[0]!r} is no check of profile {profile.name} "
                             f"({', '.join(c.name for c in profile.checks)})")
    perturb = perturb or {}
    scenarios = [load_scenario(c.scenario, c.overrides) for c in checks]
    for engine, assignments in perturb.items():  # bad input before any work
        for a in assignments:
            if not any(engine in c.engines and perturbation_applies(a, sc) for c, sc in zip(checks, scenarios)):
                raise ValueError(f"perturbation {engine}:{a}: applies to no check of profile {profile.name} "
                                 f"(the engine is not run, or the key belongs to the other kind of model)")
    plans = []
    for c, sc in zip(checks, scenarios):
        plans.append(plan_scenario(sc, c.engines, reference=c.reference, sets=c.overrides,
                                   tolerances=c.tolerances, by_hand=c.by_hand,
                                   perturb=perturb, strict_perturb=False,
                                   spectra=c.spectra, spectrum_options=c.spectrum,
                                   spectrum_perturbation=c.spectrum_perturbation, lambda1=c.lambda1,
                                   engine_options=c.options, timeout=c.timeout, label=c.name,
                                   expect=c.expect))
    return checks, plans


def run_plans(profile: Profile, checks, plans, *, workers: int | None = None, progress: bool = True,
              calibration=None) -> list[dict]:
    """Derive every plan's tolerances from the calibration (default: the committed one; what it
    lacks for these checks is measured first), run the jobs of ``plans`` (one process pool for
    all) and assemble one record per check."""
    from .compare import calibrated
    from .jobs import run_jobs
    cal = calibrated(calibration, [e for p in plans for e in p.entries()], workers=workers or profile.workers,
                     progress=progress, timeout=profile.timeout)
    for p in plans:
        p.derive(cal)
    jobs = [j for p in plans for j in p.jobs]
    start = time.perf_counter()
    outcomes = run_jobs(jobs, workers=workers or profile.workers, progress=progress or None,
                        desc=f"check {profile.name}: {len(checks)} checks")
    wall = time.perf_counter() - start
    return [{"check": c, "outcome": p.assemble(outcomes, wall=wall)} for c, p in zip(checks, plans)]


def run_profile(profile: Profile, *, perturb: dict | None = None, only=None, workers: int | None = None,
                progress: bool = True, calibration=None) -> list[dict]:
    """Run the profile's checks at their derived tolerances (see :func:`run_plans`).

    Returns one record per check: {"check": CheckSpec, "outcome": ScenarioOutcome}.
    """
    checks, plans = plan_profile(profile, perturb=perturb, only=only)
    return run_plans(profile, checks, plans, workers=workers, progress=progress, calibration=calibration)


def plan_jobs(plans) -> tuple[list, dict]:
    """Every job of ``plans`` and the scenario each runs ({job key: Scenario})."""
    jobs = [j for p in plans for j in p.jobs]
    return jobs, {j.key: p.scenarios_run[j.engine] for p in plans for j in p.jobs}


def check_cases(records) -> list[dict]:
    """One testcase per (check, engine pair): name, passed, line, reasons, time."""
    from .compare import format_pair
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
