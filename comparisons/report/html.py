"""The report page: one self-contained HTML document (figures embedded, styles inline).

:func:`render_html` turns the data of :func:`~.build.build_report` and the
figures (base64 PNGs) into the page: the verdict, per scenario the comparison
tables and figures, Table 1, the studies' figures, the crosscheck, the errata
and the provenance.
"""
from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from mbxval.reference.geometry import LN2

from ..analysis.table1 import PAPER_TABLE1
from .figures import seven_exponents

__all__ = ["render_html", "STUDY_FIGURES"]

#: figures of the studies (made by the commands in reports/figures/README.md) shown in the report
STUDY_FIGURES = (
    ("fig4ab-bifurcation-q1-0750-07885.png", "Fig. 4a/b: bifurcation diagram q1 in (0.75, 0.7885), two largest exponents"),
    ("fig4c-bifurcation-q1-07880-07885.png", "Fig. 4c: zoom q1 in (0.7880, 0.7885)"),
    ("fig5a-basins-q0750-100x100.png", "Fig. 5a: basins at q1 = 0.75"),
    ("fig6a-basins-q07885-50x50.png", "Fig. 6a: basins at q1 = 0.7885"),
    ("fig8-exponent-vs-step-q0750.png", "Fig. 8: largest exponent vs integration step"),
    ("map-q1-omega1-0750-07885-200x200.png",
     "The (q1, ω1) plane: attractor from the paper's initial state (mbxval map), with the 6d fold "
     "and blue's Neimark-Sacker curves (mbxval curves)"),
)


def _table1_section(rows) -> str:
    if not rows:
        return ""
    body = []
    for r in rows:
        cells = " ".join(f"{b:+.4f}" for b in r["bits"])
        printed = " ".join(f"{v:+.4f}" for v in r["printed"])
        body.append([_e(r["column"]), _e(r["scenario"]), _fmt(r["impacts_per_period"]), _e(cells),
                     _e(printed), _fmt(r["max_difference"])])
    return ("<h2 id='table1'>Table 1: periodic columns by Floquet analysis</h2>"
            "<p class='small'>Exact exponents (bits per unit time, erratum E9) from the monodromy matrix: "
            "CVODES sensitivities for impact-free orbits, shooting with Müller's saltation matrices for "
            "impacting ones. 5d differs only in λ2 = λ3 (erratum E10); 6d is a fourth periodic orbit with a "
            "tiny basin, whose λ7 differs by 0.055 (unexplained: our value is exact and satisfies the sum "
            "rule, so the printed column is not this orbit's exact spectrum).</p>"
            + _table(["column", "scenario", "impacts / period", "ours (λ1..λ7)", "printed", "max |Δ|"], body))


def _compliance_section(comp) -> str:
    """The compliant walls against their stiffness: the audit of each over one setting."""
    if not comp:
        return ""
    e = comp["e"]
    rows, slopes = [], []
    for r in comp["rows"]:
        a = r["audit"] or {}
        loss = 1.0 - a["e_eff_median"] / e if a and e > 0 else None
        rows.append([_e(r["engine"]), _e(f"{r['option']} = {r['value']:g}"),
                     _fmt(a.get("penetration_max")), _fmt(a.get("restitution_worst")),
                     _fmt(a.get("e_eff_median"), ".5g"), _fmt(loss), _fmt(a.get("impact_loss_error_max")),
                     _fmt(a.get("balance_per_time")), _e(r["error"] or a.get("status", ""))])
    for engine in dict.fromkeys(r["engine"] for r in comp["rows"]):
        line = [r for r in comp["rows"] if r["engine"] == engine and r["audit"]]
        if len(line) >= 2:
            lo, hi = line[0], line[-1]
            run = math.log(hi["value"] / lo["value"])
            rate = {k: math.log(hi["audit"][k] / lo["audit"][k]) / run
                    for k in ("penetration_max", "restitution_worst") if lo["audit"][k] > 0 and hi["audit"][k] > 0}
            slopes.append(f"{engine}: depth ∝ {lo['option']}^{rate.get('penetration_max', math.nan):.2f}, "
                          f"|e_eff − e| ∝ {lo['option']}^{rate.get('restitution_worst', math.nan):.2f}")
    return ("<h2 id='compliance'>Compliant walls against their stiffness</h2>"
            f"<p class='small'>The audit (<code>mbxval audit {_e(comp['scenario'])} --engine E --sweep KEY=...</code>, "
            f"{_e(', '.join(comp['set']))}, e = {e:g}) of each compliant wall over its setting: its deepest "
            "penetration [l1] and worst |e_eff − e| are intrinsic to its law and fall as the wall stiffens "
            "(a contact shorter, gravity and the forcing acting on it less); 1 − e_eff/e (median) is the "
            "restitution the wall loses on its own.</p>"
            + _table(["engine", "setting", "max depth", "worst |e_eff − e|", "median e_eff", "1 − e_eff/e",
                      "impact-loss error", "ΔE/t", "status"], rows, num=(2, 3, 4, 5, 6, 7))
            + ("<ul class='small'>" + "".join(f"<li>{_e(x)}</li>" for x in slopes) + "</ul>" if slopes else ""))


def _studies_section() -> str:
    # the repository's reports/figures: from the working directory (an installed copy has no
    # reports/ folder of its own) or beside the package in a source checkout
    candidates = [Path.cwd() / "reports" / "figures",
                  Path(__file__).resolve().parents[2] / "reports" / "figures"]
    folder = next((c for c in candidates if c.is_dir()), None)
    if folder is None:
        return ""
    parts = ["<h2 id='studies'>Section 5 studies</h2>",
             "<p class='small'>Made by <code>mbxval bifurcation</code>, <code>basins</code>, <code>map</code> and "
             "<code>poincare --fig8</code> with the commands listed in reports/figures/README.md, which "
             "also compares the transitions with the paper's.</p>"]
    for name, alt in STUDY_FIGURES:
        f = folder / name
        if f.is_file():
            parts.append(f"<h3>{_e(alt)}</h3>" + _img(base64.b64encode(f.read_bytes()).decode(), alt))
    return "\n".join(parts) if len(parts) > 2 else ""


def _reports_folder() -> Path | None:
    """The checkout's reports/ folder: from the working directory (an installed copy has none of
    its own) or beside the package in a source checkout."""
    candidates = [Path.cwd() / "reports", Path(__file__).resolve().parents[2] / "reports"]
    return next((c for c in candidates if c.is_dir()), None)


def _dynamics_section() -> str:
    """The committed results of `mbxval dynamics` (reports/dynamics/summary.json): the engine ×
    transition matrix, each cell the located value and its difference from the reference's, or
    why there is none; the study is not run here."""
    folder = _reports_folder()
    f = folder / "dynamics" / "summary.json" if folder else None
    if f is None or not f.is_file():
        return ""
    d = json.loads(f.read_text())
    names = list(d.get("reference_values", {}))
    rows = []
    for engine, e in d.get("engines", {}).items():
        by_name = {t.get("transition"): t for t in e.get("transitions", [])}
        cells = [_e(engine), _e((e.get("settings") or {}).get("method", ""))]
        for n in names:
            t = by_name.get(n)
            if t is None:
                cells.append("not run")
            elif t.get("value") is None:
                cells.append(_e(t.get("reason") or t.get("status") or "no value"))
            else:
                diff = t.get("difference")
                text = f"{t['value']:.9f}" + ("" if diff is None else f" ({diff:+.1e})")
                order = t.get("order") or {}
                if isinstance(order, dict) and order.get("order") is not None:
                    ci = order.get("order_ci95")
                    text += f"; order {order['order']:.3f}" + (f" ± {ci:.3f}" if ci == ci and ci is not None else "")
                cells.append(_e(text))
        rows.append(cells)
    parts = ["<h2 id='dynamics'>Dynamics per engine: Section 5's transitions</h2>",
             f"<p class='small'>Made by <code>{_e(d.get('command', 'mbxval dynamics'))}</code> "
             "(reports/dynamics/): each transition located on each engine (continuation, or the "
             "bifurcation sweep on stepped engines; a compliant wall at its stiffest setting, with the "
             "order of convergence against contact time), its difference from the reference's value "
             "by the same method (a sweep engine's from the reference's own sweep).</p>",
             _table(["engine", "method", *names], rows)]
    left = d.get("left_out") or []
    if left:
        parts.append("<ul class='small'>" + "".join(f"<li>left out: {_e(x)}</li>" for x in left) + "</ul>")
    fig = folder / "figures" / "dynamics-transitions.png"
    if fig.is_file():
        parts.append(_img(base64.b64encode(fig.read_bytes()).decode(),
                          "Fig. 4a/4c per engine: the transitions each engine locates over the reference's"))
    return "\n".join(parts)


def _workprecision_section(wp) -> str:
    """The engine-choice study's committed results: recommendation tables, orders, figures."""
    if not wp:
        return ""
    from ..studies import recommendation_cell
    s = wp["summary"]
    cmd = (s.get("provenance") or {}).get("command") or "mbxval workprecision"
    parts = ["<h2 id='workprecision'>Engine choice: work-precision</h2>",
             f"<p class='small'>Made by <code>{_e(cmd)}</code> (results in {_e(wp['folder'])}): CPU seconds "
             "per simulated time unit against errors measured from the reference engine's DOPRI5 at rtol "
             "1e-13. Each cell: the cheapest configuration of the engine reaching an impact-time error ε, "
             "or <i>cannot</i> with its floor (its smallest error).</p>"]
    recs = s.get("recommendations", [])
    for sc in dict.fromkeys(r["scenario"] for r in recs):
        rs = [r for r in recs if r["scenario"] == sc]
        eps = sorted({r["epsilon"] for r in rs}, reverse=True)
        rows = []
        for eng in dict.fromkeys(r["engine"] for r in rs):
            cells = [_e(eng)]
            for e in eps:
                r = next(x for x in rs if x["engine"] == eng and x["epsilon"] == e)
                cells.append(_e(recommendation_cell(r)))
            rows.append(cells)
        parts.append(f"<h3>{_e(sc)}</h3>" + _table(["engine"] + [f"ε = {e:g}" for e in eps], rows))
    from ..studies import order_findings
    orders = [o for o in s.get("orders", []) if o.get("expected") is not None]
    parts.append("<h3>Convergence orders</h3><p class='small'>Slope of log error against log setting "
                 "(least squares, standard error and 95% interval); <i>matches</i>: within the 95% "
                 "interval, for the compliant walls' k^(-1/2) within 0.05.</p>")
    parts.append(_table(["engine", "line", "scenario", "axis", "order", "std. error", "± 95%", "theory",
                         "within 95%", "matches"],
                        [[_e(o["engine"]), _e(o["line"]), _e(o["scenario"]), _e(o["axis"]),
                          _fmt(o["order"], ".3f"), _fmt(o.get("order_stderr"), ".2g"),
                          _fmt(o.get("order_ci95"), ".2g"), _fmt(o["expected"]),
                          _fmt(o.get("within_ci95")), _fmt(o.get("matches"))] for o in orders],
                        num=(4, 5, 6, 7)))
    found = order_findings(orders)
    if found:
        parts.append("<ul class='small'>" + "".join(f"<li>{_e(f)}</li>" for f in found) + "</ul>")
    for i, f in enumerate(wp.get("figures", []), start=1):  # numbered like the studies' figures
        parts.append(_img(base64.b64encode(Path(f).read_bytes()).decode(), f"Fig. WP{i}: {Path(f).stem}"))
    return "\n".join(parts)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1100px;
padding:1em 2em;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
h3{margin-top:1.4em}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em} th,td{border:1px solid #ccc;padding:.25em .5em;
text-align:left;vertical-align:top} th{background:#f3f3f3} td.num{text-align:right;font-family:monospace}
.pass{color:#0a7d24;font-weight:bold} .fail{color:#b00020;font-weight:bold}
.finding{color:#8a5a00;font-weight:bold}
.verdict{font-size:1.3em;padding:.6em 1em;border-radius:6px;margin:1em 0}
.verdict.pass{background:#e5f6e9;border:1px solid #0a7d24} .verdict.fail{background:#fde8ec;border:1px solid #b00020}
img{max-width:100%;display:block;margin:.4em 0} pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.8em}
.small{font-size:.85em;color:#555} #broken{background:#fde8ec;padding:.5em;border:1px solid #b00020}
"""

_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++; }
  document.body.setAttribute('data-figures-loaded', ok + '/' + imgs.length);
  if (ok < imgs.length) {
    var b = document.getElementById('broken');
    b.textContent = (imgs.length - ok) + ' of ' + imgs.length + ' figures failed to load';
    b.hidden = false;
  }
});
"""


def _e(v) -> str:
    return html.escape(str(v))


def _fmt(v, spec=".3g") -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, (float, np.floating)):
        return "–" if math.isnan(v) else format(float(v), spec)
    return _e(v)


def _verdict(ok: bool) -> str:
    return f'<span class="{"pass" if ok else "fail"}">{"PASS" if ok else "FAIL"}</span>'


def _pair_verdict(p: dict) -> str:
    """PASS / FAIL, or a stated finding (known limitation, expected divergence), never as PASS."""
    v = p.get("verdict") or ("PASS" if p["passed"] else "FAIL")
    if v in ("PASS", "FAIL"):
        return _verdict(v == "PASS")
    return f'<span class="finding" title="{_e((p.get("finding") or {}).get("reason", ""))}">{_e(v)}</span>'


def _audit_cell(entry) -> str:
    """The audit column: deepest penetration, worst |e_eff − e|, energy residual per unit time
    (mbxval audit), with how the samples were taken in the tooltip."""
    a = (entry or {}).get("audit")
    if a is None:
        return _e((entry or {}).get("error") or "–")
    s = a.summary()
    seen = (f"{s['min_samples_per_contact']} or more samples inside each contact (depth within "
            f"{_fmt(100 * s['underestimate_bound'], '.2g')}%)" if s["wall"] == "compliant"
            else f"samples {_fmt(s['max_step'])} apart: a dip between them of at most {_fmt(s['flight_bound'])}")
    tip = (f"{entry['source']}; {seen}; tension {_fmt(s['tension_max'])}, λ·gap {_fmt(s['complementarity_max'])}, "
           f"impact-loss error {_fmt(s['impact_loss_error_max'])}, median e_eff {_fmt(s['e_eff_median'], '.6g')}")
    text = (f"depth {_fmt(s['penetration_max'], '.2g')}<br>|e<sub>eff</sub>−e| {_fmt(s['restitution_worst'], '.2g')}"
            f"<br>ΔE/t {_fmt(s['balance_per_time'], '.2g')}")
    return f'<span title="{_e(tip)}">{text}</span>'


def _table(headers, rows, num=()) -> str:
    out = ["<table><tr>" + "".join(f"<th>{_e(h)}</th>" for h in headers) + "</tr>"]
    for row in rows:
        cells = []
        for k, v in enumerate(row):
            cls = ' class="num"' if k in num else ""
            cells.append(f"<td{cls}>{v}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(b64: str | None, alt: str) -> str:
    if not b64:
        return ""
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{b64}">'


#: the derived tolerances the report explains (the method's parameters are listed once, below)
_DERIVED = ("state_tol", "impact_time_tol", "contact_time_tol", "contact_force_tol", "match_window",
            "impact_exclusion", "impact_speed_floor")


def _derivation_details(pairs) -> str:
    """Every pair's derived tolerances with their derivation (law, constant, source, floor)."""
    rows = []
    for p in pairs:
        der = (p.get("derivation") or {}).get("derivations") or {}
        for key in _DERIVED:
            d = der.get(key)
            if not d:
                continue
            terms = "; ".join(
                f"{t['role']} {t['engine']} {t['line']}: C = {_fmt(t['constant'])} from {t['points']} points "
                f"(fitted order {_fmt(t['fitted_order'])}, declared {_fmt(t['order'])})"
                for t in d.get("terms", []) if t.get("constant") is not None)
            rows.append([_e(p["engine"]), _e(key), _fmt(d["value"]), _e(d["kind"]),
                         _e(d["text"]) + (f"<br><span class='small'>{_e(terms)}</span>" if terms else "")])
    if not rows:
        return ""
    t_valid = [p.get("t_valid") for p in pairs if p.get("t_valid") is not None]
    note = (f" The state tolerances' laws were measured up to t = {_fmt(min(t_valid), '.4g')}: the pointwise "
            "comparison stops there at the latest." if t_valid else "")
    return ("<details><summary>how each tolerance was derived</summary><p class='small'>"
            "tolerance = SAFETY × (engine's law + reference's law at the options used) + FLOOR_SAFETY × the "
            "case's arithmetic floor; constants measured by <code>mbxval calibrate</code> on this case "
            "(mbxval.comparisons.analysis.derivation)." + _e(note) + "</p>"
            + _table(["engine", "tolerance", "value", "kind", "derivation"], rows, num=(2,)) + "</details>")


def _scenario_section(rec, figures: dict) -> str:
    c, o = rec["check"], rec["outcome"]
    sc = o.scenario
    pairs = o.pair_dicts()
    parts = [f'<h2 id="{_e(c.name)}">{_e(c.name)} {_verdict(o.passed)}</h2>',
             f"<p>{_e(sc.description)}</p>",
             f'<p class="small">scenario <code>{_e(sc.name)}</code> ({_e(sc.units)} units), '
             f"t ∈ [{_fmt(sc.t0)}, {_fmt(sc.run.t_end)}] non-dimensional, forcing period {_fmt(sc.period)}; "
             f"λ1 for the horizon: {_fmt(o.lambda1)} ({_e(o.lambda1_source)})</p>"]
    rows = []
    for p in pairs:
        stats = p.get("statistics") or {}
        stat = "–" if not stats else ("not evaluated" if not stats.get("evaluated") else
                                      _verdict(stats.get("passed", False)))
        cp = p.get("contact_phases") or {}
        contacts = "–" if not cp else (f"{cp['matched']} ({cp['missed']} missed, {cp['spurious']} spurious); "
                                       f"|Δt| {_fmt(cp['max_time_error'])}, force {_fmt(cp['max_force_error'])}")
        notes = [_e(r) for r in p.get("reasons", [])]
        finding = p.get("finding")
        if finding:
            m = finding.get("measured")
            notes.insert(0, "<b>stated</b>: " + _e(finding["reason"]) + (
                f" (measured growth {m['rate']:.3g} ± {m['rate_stderr']:.2g} per unit time)" if m else ""))
        rows.append([_e(p["engine"]), _pair_verdict(p), _audit_cell(rec.get("audits", {}).get(p["engine"])),
                     _fmt(p.get("max_state_error")),
                     _fmt(p.get("tolerances", {}).get("state_tol")),
                     _fmt(p.get("horizon"), ".4g") + (" (chaotic)" if p.get("chaotic") else ""),
                     f"{p['impacts_matched']}/{p.get('impacts_reference_in_horizon', '–')}",
                     _fmt(p["impacts_missed"]), _fmt(p["impacts_spurious"]),
                     _fmt(p.get("max_impact_time_error")), contacts, stat, _fmt(p.get("spectrum_max_sigma")),
                     "<br>".join(notes)])
    parts.append(_table(["engine", "verdict", "audit", "max |Δx|", "state_tol", "horizon",
                         "impacts matched (to the horizon)", "missed", "spurious", "max |Δt| impact", "contact phases",
                         "statistics", "spectrum σ", "reasons"],
                        rows, num=(3, 4, 5, 6, 7, 8, 9, 12)))
    ref_audit = rec.get("audits", {}).get(o.reference)
    if ref_audit is not None:
        parts.append(f"<p class='small'>audit (<code>mbxval audit</code>, no reference needed: deepest "
                     f"penetration [l1], worst |e_eff − e|, energy-balance residual per unit time) of "
                     f"{_e(o.reference)}: {_audit_cell(ref_audit).replace('<br>', '; ')}</p>")
    parts.append(_derivation_details(pairs))
    runs = o.to_dict()["runs"]
    parts.append(_table(["engine", "version", "status", "impacts", "contact phases", "samples", "wall [s]",
                         "perturbed"],
                        [[_e(n), _e(r.get("version", "–")), _e(r["status"]) + (
                            f"<br><span class='small'>{_e(r['message'])}</span>" if r["status"] != "SUCCESS" else ""),
                          _fmt(r.get("impacts")), _fmt(r.get("contact_phases")), _fmt(r.get("samples")),
                          _fmt(r.get("wall_time"), ".2f"), _e(", ".join(r.get("perturbed", [])) or "–")]
                         for n, r in runs.items()], num=(3, 4, 5, 6)))
    parts.append(_img(figures.get("psi"), f"{c.name}: psi(t) of every engine"))
    parts.append(_img(figures.get("error"), f"{c.name}: error growth"))
    parts.append(_img(figures.get("impacts"), f"{c.name}: impact timeline"))
    stat_rows = []
    for p in pairs:
        st = p.get("statistics") or {}
        for name, test in (st.get("tests") or {}).items():
            stat_rows.append([_e(p["engine"]), _e(name), _e(test["test"]), _fmt(test.get("statistic")),
                              _fmt(test["p"]), _fmt(st["alpha_per_test"]), _verdict(test["passed"])])
    if stat_rows:
        parts.append("<h3>Attractor statistics beyond the predictability horizon</h3>")
        parts.append("<p class='small'>Poincaré section at the forcing phase of t0; one family of eight tests "
                     "at level α, each at α/8 (Bonferroni).</p>")
        parts.append(_table(["engine", "quantity", "test", "statistic", "p", "α per test", "verdict"],
                            stat_rows, num=(3, 4, 5)))
    if o.spectra or o.spectrum_errors:
        parts.append("<h3>Lyapunov spectra</h3>")
        parts.append(_img(figures.get("spectra"), f"{c.name}: Lyapunov spectra"))
        parts.append(_spectra_table(o, c.table1))
        for name, err in o.spectrum_errors.items():
            parts.append(f"<p class='small'>{_e(name)}: spectrum not computed: {_e(err)}</p>")
    parts.append(f"<details><summary>scenario as run (TOML)</summary><pre>{_e(sc.to_toml())}</pre></details>")
    return "\n".join(parts)


def _spectra_table(o, table1) -> str:
    headers = ["exponent"]
    cols = []
    for name in o.engines:
        spec = o.spectra.get(name)
        if spec is None:
            continue
        ex, er = seven_exponents(spec)
        headers.append(f"{name} [bits/t]")
        cols.append([f"{v / LN2:.4f} ± {s / LN2:.4f}" for v, s in zip(ex, er)])
    if table1:
        q1, what, vals = PAPER_TABLE1[table1]
        headers.append(f"Table 1, {table1} (q1 = {q1}, {what})")
        cols.append([f"{v:g}" for v in vals])
    rows = [[f"λ{i + 1}"] + [col[i] for col in cols] for i in range(7)]
    note = ("<p class='small'>mbxval's exponents are computed in nats per unit non-dimensional time and "
            "shown in bits (λ / ln 2), the unit in which the paper's Table 1 agrees with the Floquet "
            "exponents of its impact-free orbits (see comparisons/analysis/table1.py and the errata); ± one "
            "standard error (batch means). The trivial exponent 0 of the phase ω1 t (Eq. 24) is included.</p>")
    return _table(headers, rows, num=tuple(range(1, len(headers)))) + note


def _crosscheck_section(cross) -> str:
    if cross is None:
        return "<h2 id='crosscheck'>Model crosscheck</h2><p>not run (--no-crosscheck)</p>"
    rows = [[_e(c.get("name")), _e(c.get("rods", "")), _fmt(c.get("states")), _fmt(c.get("max_abs_error")),
             _fmt(c.get("max_rel_error")), _fmt(c.get("tolerance")), _verdict(c.get("passed", False))]
            for c in cross.get("checks", [])]
    notes = "".join(f"<p class='small'>note: {_e(n)}</p>" for n in cross.get("notes", []))
    return (f"<h2 id='crosscheck'>Model crosscheck {_verdict(cross.get('passed', False))}</h2>"
            "<p>The hand-derived model (Eq. 2-8, 20-23, 32-36) against the generic Lagrangian derivation, "
            "Pinocchio and Exudyn at random states (worst case per check).</p>"
            + _table(["check", "rods", "states", "max abs", "max rel", "tolerance", "verdict"], rows,
                     num=(2, 3, 4, 5)) + notes)


def _errata_section(errata) -> str:
    rows = []
    for e in errata:
        disc = e.get("discrepancy")
        d = "–" if not disc else "<br>".join(f"{_e(k)}: {_fmt(v)}" for k, v in disc.items())
        rows.append([_e(e["id"]), _e(e["where"]), _e(e["printed"]), _e(e["used"]), _e(e["reason"]),
                     _e(e["revealed_by"]), d])
    return ("<h2 id='errata'>Errata of the paper</h2><p class='small'>discrepancy: relative error of the "
            "printed reading against the Lagrangian derivation (identical / unequal rods).</p>"
            + _table(["id", "where", "printed", "used", "why", "revealed by", "discrepancy"], rows))


def _provenance_section(prov, profile) -> str:
    v = prov.get("versions", {})
    git = prov.get("git") or {}
    rows = [[_e(k), _e(val)] for k, val in v.items()]
    rows += [["git", _e(f"{git.get('commit', 'unknown')}{' (modified)' if git.get('dirty') else ''}")],
             ["host", _e(f"{prov['host']['name']} — {prov['host']['platform']}, {prov['host']['cpus']} CPUs")],
             ["created", _e(prov.get("created"))], ["command", f"<code>{_e(prov.get('command'))}</code>"],
             ["profile", _e(f"{profile.name}: {profile.description}")]]
    timing = [[_e(k), _fmt(val, ".2f")] for k, val in prov.get("timings", {}).items()]
    return ("<h2 id='provenance'>Provenance</h2>" + _table(["", ""], rows)
            + "<details><summary>timings [s]</summary>" + _table(["", "wall [s]"], timing, num=(1,))
            + "</details>")


def render_html(profile, data: dict, figures: dict, summary: dict) -> str:
    """The report page (a str) from :func:`build_report` data and the figures (base64 PNGs)."""
    records = data["records"]
    cross = data["crosscheck"]
    passed = summary["passed"]
    pairs = [p for r in records for p in r["outcome"].pair_dicts()]
    verdicts = {v: sum(p.get("verdict") == v for p in pairs)
                for v in ("PASS", "KNOWN LIMITATION", "EXPECTED DIVERGENCE", "FAIL")}
    stated = verdicts["KNOWN LIMITATION"] + verdicts["EXPECTED DIVERGENCE"]
    # a stated finding is never counted as agreement: it is reproduced, or it fails
    line = (f"{'PASS' if passed else 'FAIL'}: {verdicts['PASS']} of {len(pairs)} engine comparisons "
            f"agree with the reference on {len(records)} scenarios")
    if stated:
        line += (f"; {stated} stated findings reproduced ({verdicts['KNOWN LIMITATION']} known "
                 f"limitations, {verdicts['EXPECTED DIVERGENCE']} expected divergences)")
    if verdicts["FAIL"]:
        line += f"; {verdicts['FAIL']} failed"
    lines = [line]
    if cross is not None:
        lines.append(f"model crosscheck {'passed' if cross.get('passed') else 'FAILED'} "
                     f"({len(cross.get('checks', []))} checks)")
    toc = "".join(f"<li><a href='#{_e(r['check'].name)}'>{_e(r['check'].name)}</a> "
                  f"{_verdict(r['outcome'].passed)}</li>" for r in records)
    overview = _table(["scenario"] + [e for e in summary["engines"]],
                      [[f"<a href='#{_e(r['check'].name)}'>{_e(r['check'].name)}</a>"] +
                       [(_pair_verdict(p) if p else ("reference" if e == r["outcome"].reference else "–"))
                        for e in summary["engines"]
                        for p in [next((q for q in r["outcome"].pair_dicts() if q["engine"] == e), None)]]
                       for r in records])
    body = ["<h1>mbxval verification report</h1>",
            "<p class='small'>Cross-validation of multibody engines on the damped, forced triple physical "
            "pendulum with a rigid wall of Awrejcewicz, Kudra &amp; Lamarque (DETC2001/VIB-21451). "
            "All times non-dimensional, t = α1 τ (Eq. 16).</p>",
            f"<div class='verdict {'pass' if passed else 'fail'}'>" + "<br>".join(_e(x) for x in lines) + "</div>",
            "<div id='broken' hidden></div>",
            overview,
            f"<ul>{toc}<li><a href='#crosscheck'>model crosscheck</a></li><li><a href='#errata'>errata</a></li>"
            "<li><a href='#provenance'>provenance</a></li></ul>"]
    for rec in records:
        body.append(_scenario_section(rec, figures.get(rec["check"].name, {})))
    body.append(_compliance_section(data.get("compliance")))
    body.append(_table1_section(data.get("table1_floquet")))
    body.append(_studies_section())
    body.append(_dynamics_section())
    body.append(_workprecision_section(data.get("workprecision")))
    body.append(_crosscheck_section(cross))
    body.append(_errata_section(data["errata"]))
    skipped = summary.get("engines_unavailable") or {}
    if skipped:  # registered engines whose library is missing here: skipped, never dropped silently
        body.append("<h2 id='unavailable'>Engines not run here</h2>"
                    + _table(["engine", "why (and how to install)"],
                             [[_e(k), _e(v)] for k, v in skipped.items()]))
    body.append(_provenance_section(summary["provenance"], profile))
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>mbxval report — {'PASS' if passed else 'FAIL'}</title><style>{_CSS}</style></head>\n"
            f"<body>\n{chr(10).join(body)}\n<script>{_SCRIPT}</script>\n</body></html>\n")
