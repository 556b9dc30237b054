"""Text of the work-precision study: the recommendation table (Markdown), the orders table and
the summary ``mbxval workprecision`` prints, all from the study's JSON summary."""
from __future__ import annotations

import math

__all__ = ["recommendation_table", "orders_table", "floors_table", "dynamics_table",
           "workprecision_summary",
           "workprecision_markdown", "short_settings", "refined", "recommendation_cell",
           "order_findings"]


def _fmt(v, spec=".2g") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, str):
        return v
    return format(float(v), spec)


def short_settings(settings: dict | None) -> dict:
    """The settings a reader needs (the refined one and the contact), not the fixed tolerances
    that make the reference's DOPRI5 a fixed-step scheme (shown as h)."""
    if not settings:
        return {}
    if "h0" in settings:
        out = {k: v for k, v in settings.items() if k not in ("integrator", "atol", "rtol", "h0", "hmax")}
        out["h"] = settings["h0"]
        return out
    return {k: v for k, v in settings.items() if k not in ("integrator", "atol")}


def _settings_text(settings) -> str:
    return ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in short_settings(settings).items())


def refined(entry: dict) -> str:
    """'LINE PARAM=VALUE' of a configuration or recommendation (the line names what is fixed)."""
    param, value = entry.get("param"), entry.get("value")
    if param is None:
        return str(entry.get("line"))
    v = f"{int(value)}" if param in ("steps_per_period", "steps_per_contact") else f"{value:.3g}"
    return f"{entry['line']} {param}={v}"


def recommendation_cell(r: dict) -> str:
    """One cell: 'LINE PARAM=VALUE: COST s', or 'cannot (floor F)' / 'cannot (why; F until then)'."""
    if r["reached"]:
        return f"{refined(r)}: {_fmt(r['cpu_per_time_unit'])} s"
    if r.get("reason", "floor") == "floor":
        return f"cannot (floor {_fmt(float(r['floor']))})"
    floor = math.nan if r["floor"] is None else float(r["floor"])  # JSON: "inf" or null
    if math.isfinite(floor):
        return f"cannot ({r['reason']}; {_fmt(floor)} until then)"
    return f"cannot ({r['reason']})"


def recommendation_table(recommendations, scenario: str) -> str:
    """Markdown: engines as rows, ε as columns; each cell the cheapest configuration reaching ε
    (its line, settings and CPU seconds per time unit) or "cannot" with the engine's floor."""
    recs = [r for r in recommendations if r["scenario"] == scenario]
    if not recs:
        return ""
    eps = sorted({r["epsilon"] for r in recs}, reverse=True)
    engines = list(dict.fromkeys(r["engine"] for r in recs))
    out = ["| engine | " + " | ".join(f"ε = {e:g}" for e in eps) + " |",
           "|---|" + "---|" * len(eps)]
    for eng in engines:
        cells = []
        for e in eps:
            cells.append(recommendation_cell(next(x for x in recs if x["engine"] == eng and x["epsilon"] == e)))
        out.append(f"| {eng} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def orders_table(orders, *, expected_only: bool = True) -> str:
    """Markdown: the fitted orders (slope of log error vs log axis value, ± 95% interval)."""
    rows = [o for o in orders if o.get("expected") is not None or not expected_only]
    out = ["| engine | line | scenario | axis | order | std. error | ± 95% | theory | within 95% | matches |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    yn = lambda m: "–" if m is None else ("yes" if m else "NO")  # noqa: E731
    for o in rows:
        m = o.get("matches")
        crit = "" if o.get("criterion", "").endswith("95% interval") or m is None else f" ({o['criterion']})"
        where = o["scenario"] + (f" ({o.get('transition')})" if o.get("metric") == "dynamics" else "")
        out.append(f"| {o['engine']} | {o['line']} | {where} | {o['axis']} | "
                   f"{_fmt(o['order'], '.3f')} | {_fmt(o.get('order_stderr'), '.2g')} | "
                   f"{_fmt(o['order_ci95'], '.2g')} | {_fmt(o.get('expected'), 'g')} | "
                   f"{yn(o.get('within_ci95'))} | {yn(m)}{crit} |")
    return "\n".join(out)


def order_findings(orders) -> list[str]:
    """One line per fitted order whose 95% interval excludes its theory: the explanation."""
    return [f"{o['engine']} {o['line']} ({o['scenario']}, {o['axis']}): {o['order']:.3f} against "
            f"{o['expected']:g}: {o['explanation']}" for o in orders
            if o.get("expected") is not None and o.get("within_ci95") is False and o.get("explanation")]


def workprecision_summary(summary: dict) -> str:
    """What ``mbxval workprecision`` prints: floors, orders, recommendations, files."""
    confs = summary["configurations"]
    st = summary.get("stats", {})
    lines = [f"work-precision study ({'quick' if summary['settings']['quick'] else 'full'}): "
             f"{len(confs)} configurations, {st.get('ran', 0)} runs, {st.get('reused', 0)} from the "
             f"store, {_fmt(st.get('wall_time'), '.1f')} s on {st.get('executor', '?')}"]
    failed = [c for c in confs if c["status"] != "SUCCESS"]
    if failed:
        lines.append(f"{len(failed)} configurations did not complete (status in the summary), e.g. "
                     f"{failed[0]['engine']} {failed[0]['line']} {failed[0]['param']}="
                     f"{failed[0]['value']:g} on {failed[0]['scenario']}: {failed[0]['status']}")
    lines.append("\nyardstick floors (DOPRI5 rtol 1e-12 against 1e-13):")
    for sc, fl in summary["floors"].items():
        vals = ", ".join(f"{k} {_fmt(v)}" for k, v in fl.items()
                         if isinstance(v, (int, float)) and not math.isnan(v) and k != "cpu_per_time_unit")
        lines.append(f"  {sc}: {vals}")
    lines.append("\nconvergence orders (theory where it applies):")
    lines.append(orders_table(summary["orders"]))
    lines += [f"  {f}" for f in order_findings(summary["orders"])]
    for sc in dict.fromkeys(r["scenario"] for r in summary["recommendations"]):
        lines.append(f"\ncheapest configuration reaching an impact-time error ε, {sc} "
                     "(CPU s per time unit):")
        lines.append(recommendation_table(summary["recommendations"], sc))
    files = [summary.get("netcdf"), summary.get("summary")] + [f for f in summary.get("figures", [])
                                                              if f.endswith(".png")]
    lines.append("\nwritten: " + ", ".join(f for f in files if f))
    return "\n".join(lines)


def floors_table(floors: dict) -> str:
    """Markdown: the yardstick's floor per scenario and metric (rtol 1e-12 against 1e-13)."""
    from .errors import METRICS
    out = ["| scenario | " + " | ".join(METRICS) + " |", "|---|" + "---|" * len(METRICS)]
    for sc, fl in floors.items():
        out.append(f"| {sc} | " + " | ".join(_fmt(fl.get(m)) for m in METRICS) + " |")
    return "\n".join(out)


def dynamics_table(confs) -> str:
    """Markdown: the located transitions (the dynamics metric): per configuration its value,
    |value - the yardstick's|, the locations' floor and the CPU seconds of the location."""
    rows = [c for c in confs if c["kind"] == "dynamics"]
    if not rows:
        return ""
    out = ["| engine | line | setting | transition | value | error | floor | CPU s | status |",
           "|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(rows, key=lambda c: (c["engine"], c["line"], c["axis_value"])):
        d = c["details"]
        v = d.get("value")
        status = "ok" if c["status"] == "SUCCESS" else f"{c['status']}: {c['message'][:80]}"
        out.append(f"| {c['engine']} | {c['line']} | {c['param']} = {c['value']:g} | "
                   f"{d.get('transition', '')} | {'–' if v is None else f'{v:.10f}'} | "
                   f"{_fmt(c['errors']['dynamics'])} | {_fmt(d.get('floor'))} | "
                   f"{_fmt(c['cpu_seconds'], '.1f')} | {status} |")
    return "\n".join(out)


def workprecision_markdown(summary: dict) -> str:
    """``README.md`` of the study's output folder: how it was made, floors, orders (with the
    local slopes of the lines whose order differs from theory), recommendations, figures."""
    prov = summary.get("provenance", {})
    st = summary.get("stats", {})
    est = st.get("estimate") or {}
    lines = ["# Work-precision study (`mbxval workprecision`)", "",
             f"Made by `{prov.get('command', 'mbxval workprecision')}` in "
             f"{_fmt(st.get('wall_time'), '.0f')} s on {st.get('executor', '?')} "
             f"({len(summary['configurations'])} configurations; estimated beforehand "
             f"{_fmt(est.get('seconds'), '.0f')} s), git {(prov.get('git') or {}).get('commit', '?')[:12]}.",
             "Cost: CPU seconds (`time.process_time` of the worker) per unit of simulated "
             "non-dimensional time. Errors against the reference engine's DOPRI5 at rtol 1e-13 "
             "(non-dimensional; `inf`: the run did not reproduce what is measured).", ""]
    missing = summary.get("engines_unavailable") or {}
    if missing:
        lines += ["Not run, their libraries being unavailable where the study ran: "
                  + "; ".join(f"{e} ({why})" for e, why in missing.items()) + ".", ""]
    lines += [
             "## Yardstick floors (DOPRI5 rtol 1e-12 against 1e-13)", "", floors_table(summary["floors"]), "",
             "## Convergence orders (slope of log error against log setting, ± 95% interval)", "",
             orders_table(summary["orders"]), ""]
    found = order_findings(summary["orders"])
    if found:
        lines += ["Fits whose 95% interval excludes the theory:", ""] + [f"* {f}" for f in found] + [""]
    dyn = dynamics_table(summary["configurations"])
    if dyn:
        lines += ["## Transitions located (the dynamics metric)", "",
                  "Each configuration locates its scenario's transition of Section 5 "
                  "(`mbxval dynamics`' locator, to the study's dynamics_tol); the error is its "
                  "distance from the reference engine's value at its defaults, the floor the two "
                  "locations' precisions, the cost the CPU seconds of the whole location.", "",
                  dyn, ""]
    lines += ["## Cheapest configuration reaching an impact-time error ε (CPU s per time unit)", ""]
    for sc in dict.fromkeys(r["scenario"] for r in summary["recommendations"]):
        lines += [f"### {sc}", "", recommendation_table(summary["recommendations"], sc), ""]
    figs = [f for f in summary.get("figures", []) if f.endswith(".png")]
    if figs:
        from pathlib import Path
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figs]
    return "\n".join(lines) + "\n"
