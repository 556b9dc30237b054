"""The verification report as a library: run a profile's checks (:func:`report_checks`),
collect them with the crosscheck, the errata, Table 1 and, if committed, the work-precision
study's results (:func:`workprecision_results`), and write OUT/index.html and
OUT/summary.json (:func:`build_report`, :func:`write_report`).  What the page shows, and
how scenarios are chosen, is in `mbxval report --help` (comparisons/cli/report.py).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from .figures import figure_error, figure_impacts, figure_psi, figure_spectra
from .html import render_html

__all__ = ["report_checks", "build_report", "write_report", "workprecision_results", "COMPLIANCE"]

#: the compliant walls against their stiffness (the page's section of that name): the audit of
#: each compliant engine over the setting it declares (:attr:`mbxval.engines.Engine.compliance`),
#: on the first second of unequal-rods (e = 0.8, four impacts)
COMPLIANCE = {"scenario": "unequal-rods", "set": ["run.t_end=1"]}


def compliance_lines(engines) -> list:
    """(engine, option, values) of the engines among ``engines`` that declare a compliance sweep."""
    from mbxval.engines import engine_classes
    classes = engine_classes()
    return [(e, *classes[e].compliance) for e in classes if e in engines and classes[e].compliance]


def compliance_rows(checks, *, workers=None, progress: bool = True) -> dict | None:
    """:data:`COMPLIANCE` for the compliant engines the checks run (None if they run none)."""
    from mbxval.reference import load_scenario

    from ..runs.audit import audit_sweep
    engines = {e for c in checks for e in c.engines}
    lines = compliance_lines(engines)
    if not lines:
        return None
    sc = load_scenario(COMPLIANCE["scenario"], COMPLIANCE["set"])
    timeout = checks[0].timeout if checks else None
    return {"scenario": sc.name, "set": COMPLIANCE["set"], "e": sc.params.e, "t_end": sc.run.t_end,
            "rows": audit_sweep(sc, lines, workers=workers, progress=progress, timeout=timeout)}


def workprecision_results(folder=None) -> dict | None:
    """The committed results of ``mbxval workprecision`` (``reports/workprecision/summary.json``
    and its PNG figures, from the working directory or beside the package), or None."""
    import json
    candidates = [Path(folder)] if folder else [
        Path.cwd() / "reports" / "workprecision",
        Path(__file__).resolve().parents[2] / "reports" / "workprecision"]
    for c in candidates:
        f = c / "summary.json"
        if f.is_file():
            summary = json.loads(f.read_text(encoding="utf-8"))
            try:  # shown on the page: no machine path where the checkout's one will do
                shown = str(c.resolve().relative_to(Path.cwd().resolve()))
            except ValueError:
                shown = "reports/workprecision" if c.name == "workprecision" else c.name
            return {"summary": summary, "folder": shown,
                    "figures": sorted(str(p) for p in c.glob("wp-*.png"))}
    return None


def report_checks(profile, names, *, engines=None, sets=(), spectra=None):
    """The CheckSpecs to report: the profile's, or one per SCENARIO named."""
    import dataclasses

    from mbxval.engines import available_engines
    from mbxval.reference.scenario import builtin_scenarios

    from ..runs.profiles import CheckSpec
    specs = []
    if names:
        by_scenario = {}
        for c in profile.checks:
            by_scenario.setdefault(c.scenario, c)
        timeout = profile.checks[0].timeout if profile.checks else None
        for n in names:
            if n in by_scenario:
                specs.append(by_scenario[n])
                continue
            if n not in builtin_scenarios() and not Path(n).is_file():
                raise ValueError(f"SCENARIO {n!r}: not a built-in ({', '.join(builtin_scenarios())}) "
                                 "and no such file")
            specs.append(CheckSpec(name=Path(n).stem, scenario=n, overrides=[], engines=available_engines(),
                                   reference="reference", tolerances=profile.tolerances,
                                   lambda1="auto", spectra=False, spectrum={},
                                   options=dict(profile.options), timeout=timeout, table1=None))
    else:
        specs = list(profile.checks)
    out = []
    for c in specs:
        changes = {}
        if engines is not None:
            changes["engines"] = list(engines)
        if sets:
            changes["overrides"] = list(c.overrides) + list(sets)
        if spectra is not None:
            changes["spectra"] = spectra
        out.append(dataclasses.replace(c, **changes) if changes else c)
    return out


def build_report(profile, checks, *, perturb=None, workers=None, crosscheck: bool = True,
                 crosscheck_states: int = 50, progress: bool = True) -> dict:
    """Run ``checks`` (CheckSpecs) and collect everything the page shows.

    Returns {"records": [{"check", "outcome", "audits"}], "crosscheck": dict | None,
    "errata": list, "wall_time": float}; "audits": {engine: the physics audit of its run,
    :func:`mbxval.comparisons.runs.audit.audit_records`}.
    """
    import dataclasses

    from ..runs.check import run_profile
    start = time.perf_counter()
    sub = dataclasses.replace(profile, checks=list(checks))
    records = run_profile(sub, perturb=perturb, workers=workers, progress=progress)
    from ..runs.audit import audit_records
    t_audit = time.perf_counter()
    audits = audit_records(records, workers=workers, progress=progress)
    for rec in records:
        rec["audits"] = audits.get(rec["check"].name, {})
    t_compliance = time.perf_counter()
    compliance = compliance_rows(checks, workers=workers, progress=progress)
    audit_timings = {"audit": t_compliance - t_audit, "audit: compliant walls against stiffness":
                     time.perf_counter() - t_compliance}
    cross = None
    if crosscheck:
        from ..analysis.crosscheck import run_crosscheck
        say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else None
        try:
            cross = run_crosscheck(crosscheck_states, 0, progress=say)
        except Exception as exc:  # the report still shows everything else
            cross = {"checks": [], "passed": False, "notes": [f"crosscheck failed: {type(exc).__name__}: {exc}"]}
    from mbxval.reference.errata import evaluate_errata

    from ..analysis.table1 import periodic_columns
    errata = evaluate_errata()
    return {"records": records, "crosscheck": cross, "errata": errata,
            "table1_floquet": periodic_columns(), "workprecision": workprecision_results(),
            "compliance": compliance, "audit_timings": audit_timings,
            "wall_time": time.perf_counter() - start}


def _summary(profile, data, prov) -> dict:
    scenarios = []
    engines = []
    for rec in data["records"]:
        c, o = rec["check"], rec["outcome"]
        d = o.to_dict()
        d["check"] = c.name
        d["table1"] = c.table1
        d["audits"] = {name: _audit_entry(a) for name, a in rec.get("audits", {}).items()}
        scenarios.append(d)
        engines += [e for e in o.engines if e not in engines]
    cross = data["crosscheck"]
    passed = bool(scenarios) and all(s["passed"] for s in scenarios) and (cross is None or bool(cross.get("passed")))
    from mbxval.engines import ENGINES, unavailable_reason
    skipped = {e: why for e in ENGINES for why in [unavailable_reason(e)] if why}
    return {"passed": passed, "profile": profile.name, "description": profile.description,
            "engines": engines, "engines_unavailable": skipped,
            "scenarios": scenarios, "crosscheck": cross, "errata": data["errata"],
            "table1_floquet": data.get("table1_floquet"),
            "workprecision": _workprecision_summary(data.get("workprecision")),
            "compliance": data.get("compliance"),
            "provenance": prov}


def _audit_entry(a: dict) -> dict:
    """An engine's audit in summary.json: its headline numbers, where its samples came from."""
    out = {"source": a.get("source"), "error": a.get("error")}
    if a.get("audit") is not None:
        out.update(a["audit"].summary())
    return out


def _workprecision_summary(wp) -> dict | None:
    """What summary.json says of the work-precision section: where its results are, which
    commit made them, and the fitted orders (the recommendations are in its own summary)."""
    if not wp:
        return None
    s = wp["summary"]
    return {"folder": wp["folder"], "made_at": (s.get("provenance") or {}).get("git"),
            "orders": s.get("orders")}


def write_report(out, profile, data: dict, *, results_dir=None) -> dict:
    """Figures, index.html and summary.json into ``out``; returns the summary."""
    from ..runs.compare import save_outcome
    from ..runs.results_folder import provenance, write_json
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings = {"total": data["wall_time"], **data.get("audit_timings", {})}
    for rec in data["records"]:
        for k, v in rec["outcome"].timings.items():
            if k != "total":
                timings[f"{rec['check'].name}: {k}"] = v
    if data["crosscheck"] is not None and "wall_time" in data["crosscheck"]:
        timings["crosscheck"] = data["crosscheck"]["wall_time"]
    prov = provenance(timings=timings)
    summary = _summary(profile, data, prov)
    figures = {}
    for rec in data["records"]:
        o = rec["outcome"]
        figures[rec["check"].name] = {"psi": figure_psi(o), "error": figure_error(o),
                                      "impacts": figure_impacts(o),
                                      "spectra": figure_spectra(o, rec["check"].table1)}
    page = render_html(profile, data, figures, summary)
    (out / "index.html").write_text(page, encoding="utf-8")
    write_json(out / "summary.json", summary)
    if results_dir is not None:
        for rec in data["records"]:
            o = rec["outcome"]
            save_outcome(Path(results_dir) / rec["check"].name, o, {**o.to_dict(), "provenance": prov})
    return summary
