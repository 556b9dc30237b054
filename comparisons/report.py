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
errata and the provenance.

Without SCENARIO the scenarios are the [[check]] entries of the profile
(default ``paper``: comparisons/profiles/paper.toml, the paper's cases -- edit
or extend it there, its format is that of `mbxval check` profiles plus
``table1``).  A SCENARIO named on the command line uses its profile entry if
there is one, else every engine with the profile's tolerances.
"""
from __future__ import annotations

import base64
import html
import io
import math
import sys
import time
from pathlib import Path

import numpy as np

from ._common import dump_json

__all__ = ["build_report", "render_html", "write_report", "add_arguments", "run", "LN2"]

LN2 = math.log(2.0)
_COLORS = ["black", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:olive", "tab:cyan"]
_STYLES = ["-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1)), "-", "--"]
_CONSTRAINT = {1: ("O2", "tab:blue"), 2: ("O3", "tab:green"), 3: ("O4 (tip)", "tab:red")}


# ------------------------------------------------------------------- build --

def _checks_for(profile, names, *, engines=None, sets=(), spectra=None):
    """The CheckSpecs to report: the profile's, or one per SCENARIO named."""
    import dataclasses

    from mbxval.engines import ENGINES
    from mbxval.reference.scenario import builtin_scenarios

    from .check import CheckSpec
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
                raise ValueError(f"scenario {n!r}: not a built-in ({', '.join(builtin_scenarios())}) "
                                 "and no such file")
            specs.append(CheckSpec(name=Path(n).stem, scenario=n, overrides=[], engines=list(ENGINES),
                                   reference="reference", tolerances=profile.tolerances,
                                   override=profile.overrides, lambda1="auto", spectra=False, spectrum={},
                                   options={}, timeout=timeout, table1=None))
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

    Returns {"records": [{"check", "outcome"}], "crosscheck": dict | None,
    "errata": list, "wall_time": float}.
    """
    import dataclasses

    from .check import run_profile
    start = time.perf_counter()
    sub = dataclasses.replace(profile, checks=list(checks))
    records = run_profile(sub, perturb=perturb, workers=workers, progress=progress)
    cross = None
    if crosscheck:
        from .crosscheck import run_crosscheck
        say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else None
        try:
            cross = run_crosscheck(crosscheck_states, 0, progress=say)
        except Exception as exc:  # the report still shows everything else
            cross = {"checks": [], "passed": False, "notes": [f"crosscheck failed: {type(exc).__name__}: {exc}"]}
    from mbxval.reference.errata import evaluate_errata

    from .table1 import periodic_columns
    errata = evaluate_errata()
    return {"records": records, "crosscheck": cross, "errata": errata,
            "table1_floquet": periodic_columns(), "wall_time": time.perf_counter() - start}


#: figures of the studies (made by the commands in reports/figures/README.md) shown in the report
STUDY_FIGURES = (
    ("fig4ab-bifurcation-q1-0750-07885.png", "Fig. 4a/b: bifurcation diagram q1 in (0.75, 0.7885), two largest exponents"),
    ("fig4c-bifurcation-q1-07880-07885.png", "Fig. 4c: zoom q1 in (0.7880, 0.7885)"),
    ("fig5a-basins-q0750-100x100.png", "Fig. 5a: basins at q1 = 0.75"),
    ("fig6a-basins-q07885-50x50.png", "Fig. 6a: basins at q1 = 0.7885"),
    ("fig8-exponent-vs-step-q0750.png", "Fig. 8: largest exponent vs integration step"),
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


def _studies_section() -> str:
    import base64
    from pathlib import Path

    # the repository's reports/figures: from the working directory (an installed copy has no
    # reports/ folder of its own) or beside the package in a source checkout
    candidates = [Path.cwd() / "reports" / "figures",
                  Path(__file__).resolve().parents[1] / "reports" / "figures"]
    folder = next((c for c in candidates if c.is_dir()), None)
    if folder is None:
        return ""
    parts = ["<h2 id='studies'>Section 5 studies</h2>",
             "<p class='small'>Made by <code>mbxval bifurcation</code>, <code>basins</code> and "
             "<code>poincare --fig8</code> with the commands listed in reports/figures/README.md, which "
             "also compares the transitions with the paper's.</p>"]
    for name, alt in STUDY_FIGURES:
        f = folder / name
        if f.is_file():
            parts.append(f"<h3>{_e(alt)}</h3>" + _img(base64.b64encode(f.read_bytes()).decode(), alt))
    return "\n".join(parts) if len(parts) > 2 else ""


# ----------------------------------------------------------------- figures --

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _png(fig, dpi=80) -> str:
    """The figure as a base64 PNG, quantised to a 64-colour palette (a third of the bytes)."""
    from PIL import Image  # matplotlib's own dependency

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    _plt().close(fig)
    buf.seek(0)
    small = io.BytesIO()
    Image.open(buf).convert("RGB").quantize(colors=64).save(small, format="PNG", optimize=True)
    return base64.b64encode(small.getvalue()).decode("ascii")


def _thin(t, y, n=4000):
    step = max(1, len(t) // n)
    return t[::step], y[::step]


def _style(i):
    return {"color": _COLORS[i % len(_COLORS)], "linestyle": _STYLES[i % len(_STYLES)], "lw": 1.0}


def _zoom_window(outcome) -> tuple[float, float]:
    """Five forcing periods: around the earliest horizon of a chaotic pair, else the run's last."""
    sc = outcome.scenario
    span = 5 * sc.period
    t_end = sc.run.t_end
    horizons = [p.horizon for p in outcome.pairs if hasattr(p, "horizon") and p.chaotic]
    if horizons:
        lo = max(sc.t0, min(horizons) - 2.5 * sc.period)
    else:
        lo = max(sc.t0, t_end - span)
    return lo, min(t_end, lo + span)


def figure_psi(outcome) -> str:
    """ψ1, ψ2, ψ3 against t, one line per engine: the whole run and a five-period zoom."""
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(10, 5.4), sharex="col", gridspec_kw={"width_ratios": [2, 1]})
    lo, hi = _zoom_window(outcome)
    for i, name in enumerate(outcome.engines):
        r = outcome.results.get(name)
        if r is None or r.t.size == 0:
            continue
        z = (r.t >= lo) & (r.t <= hi)
        for j in range(3):
            t, y = _thin(r.t, r.psi[:, j])
            axes[j, 0].plot(t, y, label=name, **_style(i))
            axes[j, 1].plot(r.t[z], r.psi[z, j], **_style(i))
    for j in range(3):
        axes[j, 0].set_ylabel(rf"$\psi_{j + 1}$ [rad]")
        for ax in axes[j]:
            ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel(r"non-dimensional time $t = \alpha_1 \tau$")
    axes[-1, 1].set_xlabel(f"zoom: t ∈ [{lo:.4g}, {hi:.4g}]")
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[0, 0].set_title(f"{outcome.scenario.name}: angles of every engine", fontsize=10)
    return _png(fig)


def figure_error(outcome) -> str:
    """State error of each engine against the reference, with horizon and the δ0 e^{λ1 t} envelope."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.6))
    drawn = False
    for i, p in enumerate(outcome.pairs, start=1):
        if not hasattr(p, "error") or p.error.t.size == 0:
            continue
        e = p.error
        y = np.where(e.excluded | (e.err <= 0), np.nan, e.err)   # log axis: no zeros
        t, y = _thin(e.t, y)
        st = _style(i)
        ax.semilogy(t, y, label=f"{p.engine}", **st)
        if p.chaotic:
            ax.axvline(p.horizon, color=st["color"], lw=0.8, ls=":")
            t_s = outcome.scenario.t0 + p.tolerances.initial_periods * outcome.scenario.period
            tt = np.linspace(t_s, p.t_end, 400)
            if p.growth is not None:
                g = np.interp(tt, *p.growth)
                rise = g - np.interp(t_s, *p.growth)
            else:
                rise = p.lambda1 * (tt - t_s)
            env = p.delta0 * np.exp(rise)
            ax.semilogy(tt[env < 10], env[env < 10], color=st["color"], lw=0.6, alpha=0.6)
        drawn = True
    tols = {p.tolerances.state_tol for p in outcome.pairs if hasattr(p, "tolerances")}
    for tol in sorted(tols):
        ax.axhline(tol, color="gray", lw=0.8, ls="--")
    ax.set_xlabel("t")
    ax.set_ylabel(r"max$_j |\Delta x_j|$")
    lam = outcome.lambda1
    ax.set_title("error against the reference (dashed: state_tol; dotted: horizon; thin: "
                 r"$\delta_0 e^{G(t) - G(t_s)}$" + (f", λ1 = {lam:.3g}" if lam is not None else "") + ")",
                 fontsize=9)
    ax.grid(alpha=0.3, which="both")
    if drawn:
        ax.legend(fontsize=7, ncol=4, loc="lower right")
    return _png(fig)


def figure_impacts(outcome) -> str:
    """Impact times per engine (one row each), coloured by constraint; contact phases as bars."""
    plt = _plt()
    names = outcome.engines
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(names) + 1.3))
    seen = set()
    for row, name in enumerate(names):
        r = outcome.results.get(name)
        if r is None:
            continue
        for c, (label, color) in _CONSTRAINT.items():
            times = [i.t for i in r.impacts if i.constraint == c]
            if times:
                ax.plot(times, np.full(len(times), row), "|", color=color, ms=10, mew=1.2,
                        label=None if c in seen else f"impact at {label}")
                seen.add(c)
        for ph in r.contacts:
            ax.plot([ph.t_start, ph.t_end], [row, row], color=_CONSTRAINT[ph.constraint][1], lw=5, alpha=0.5)
    if not seen and not any(outcome.results.get(n) and outcome.results[n].contacts for n in names):
        ax.text(0.5, 0.5, "no impacts", transform=ax.transAxes, ha="center", va="center", color="gray")
        t_end = outcome.scenario.run.t_end
        ax.set_xlim(outcome.scenario.t0, t_end)
    ax.set_yticks(range(len(names)), names)
    ax.set_ylim(-0.7, len(names) - 0.3)
    ax.invert_yaxis()
    ax.set_xlabel("t")
    ax.set_title("impacts (bars: persistent contact)", fontsize=9)
    ax.grid(alpha=0.3, axis="x")
    if seen:
        ax.legend(fontsize=7, ncol=3, loc="upper right")
    return _png(fig)


def _seven(spec):
    """(7,) exponents incl. the trivial 0 of Eq. 24 and their error bars, descending."""
    ex = np.append(spec.exponents, 0.0)
    er = np.append(spec.errors, 0.0)
    order = np.argsort(-ex, kind="stable")
    return ex[order], er[order]


def figure_spectra(outcome, table1: str | None) -> str | None:
    """Each engine's 7 exponents (bits per unit t) with error bars, and the paper's Table 1 column."""
    if not outcome.spectra:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.6))
    k = np.arange(1, 8)
    n = len(outcome.spectra) + (1 if table1 else 0)
    width = 0.8 / max(n, 1)
    for i, name in enumerate(outcome.engines):
        spec = outcome.spectra.get(name)
        if spec is None:
            continue
        ex, er = _seven(spec)
        ax.errorbar(k - 0.4 + width * (i + 0.5), ex / LN2, yerr=2 * er / LN2, fmt="o", ms=4, capsize=3,
                    color=_COLORS[i % len(_COLORS)], label=f"{name} ({spec.method})")
    if table1:
        from .table1 import PAPER_TABLE1
        vals = np.array(PAPER_TABLE1[table1][2])
        ax.plot(k + 0.4 - width / 2, vals, "kx", ms=7, label=f"paper, Table 1 col. {table1}")
    ax.axhline(0, color="gray", lw=0.6)
    ax.set_xticks(k, [rf"$\lambda_{i}$" for i in k])
    ax.set_ylabel("bits per unit t")
    ax.set_title(r"Lyapunov spectra (7-D, Eq. 24, incl. the trivial 0; bars: $\pm 2\sigma$)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _png(fig)


# -------------------------------------------------------------------- html --

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1100px;
padding:1em 2em;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
h3{margin-top:1.4em}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em} th,td{border:1px solid #ccc;padding:.25em .5em;
text-align:left;vertical-align:top} th{background:#f3f3f3} td.num{text-align:right;font-family:monospace}
.pass{color:#0a7d24;font-weight:bold} .fail{color:#b00020;font-weight:bold}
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
        rows.append([_e(p["engine"]), _verdict(p["passed"]), _fmt(p.get("max_state_error")),
                     _fmt(p.get("tolerances", {}).get("state_tol")),
                     _fmt(p.get("horizon"), ".4g") + (" (chaotic)" if p.get("chaotic") else ""),
                     f"{p['impacts_matched']}/{p.get('impacts_reference_in_horizon', '–')}",
                     _fmt(p["impacts_missed"]), _fmt(p["impacts_spurious"]),
                     _fmt(p.get("max_impact_time_error")), stat, _fmt(p.get("spectrum_max_sigma")),
                     "<br>".join(_e(r) for r in p.get("reasons", []))])
    parts.append(_table(["engine", "verdict", "max |Δx|", "state_tol", "horizon", "impacts matched (to the horizon)",
                         "missed", "spurious", "max |Δt| impact", "statistics", "spectrum σ", "reasons"],
                        rows, num=(2, 3, 4, 5, 6, 7, 8, 10)))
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
        ex, er = _seven(spec)
        headers.append(f"{name} [bits/t]")
        cols.append([f"{v / LN2:.4f} ± {s / LN2:.4f}" for v, s in zip(ex, er)])
    if table1:
        from .table1 import PAPER_TABLE1
        q1, what, vals = PAPER_TABLE1[table1]
        headers.append(f"Table 1, {table1} (q1 = {q1}, {what})")
        cols.append([f"{v:g}" for v in vals])
    rows = [[f"λ{i + 1}"] + [col[i] for col in cols] for i in range(7)]
    note = ("<p class='small'>mbxval's exponents are computed in nats per unit non-dimensional time and "
            "shown in bits (λ / ln 2), the unit in which the paper's Table 1 agrees with the Floquet "
            "exponents of its impact-free orbits (see comparisons/table1.py and the errata); ± one "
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
    n_pairs = sum(len(r["outcome"].pairs) for r in records)
    n_fail = sum(not p["passed"] for r in records for p in r["outcome"].pair_dicts())
    lines = [f"{'PASS' if passed else 'FAIL'}: {n_pairs - n_fail} of {n_pairs} engine comparisons agree "
             f"with the reference on {len(records)} scenarios"]
    if cross is not None:
        lines.append(f"model crosscheck {'passed' if cross.get('passed') else 'FAILED'} "
                     f"({len(cross.get('checks', []))} checks)")
    toc = "".join(f"<li><a href='#{_e(r['check'].name)}'>{_e(r['check'].name)}</a> "
                  f"{_verdict(r['outcome'].passed)}</li>" for r in records)
    overview = _table(["scenario"] + [e for e in summary["engines"]],
                      [[f"<a href='#{_e(r['check'].name)}'>{_e(r['check'].name)}</a>"] +
                       [(_verdict(p["passed"]) if p else ("reference" if e == r["outcome"].reference else "–"))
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
    body.append(_table1_section(data.get("table1_floquet")))
    body.append(_studies_section())
    body.append(_crosscheck_section(cross))
    body.append(_errata_section(data["errata"]))
    body.append(_provenance_section(summary["provenance"], profile))
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>mbxval report — {'PASS' if passed else 'FAIL'}</title><style>{_CSS}</style></head>\n"
            f"<body>\n{chr(10).join(body)}\n<script>{_SCRIPT}</script>\n</body></html>\n")


def _summary(profile, data, prov) -> dict:
    scenarios = []
    engines = []
    for rec in data["records"]:
        c, o = rec["check"], rec["outcome"]
        d = o.to_dict()
        d["check"] = c.name
        d["table1"] = c.table1
        scenarios.append(d)
        engines += [e for e in o.engines if e not in engines]
    cross = data["crosscheck"]
    passed = bool(scenarios) and all(s["passed"] for s in scenarios) and (cross is None or bool(cross.get("passed")))
    return {"passed": passed, "profile": profile.name, "description": profile.description,
            "engines": engines, "scenarios": scenarios, "crosscheck": cross, "errata": data["errata"],
            "table1_floquet": data.get("table1_floquet"),
            "provenance": prov}


def write_report(out, profile, data: dict, *, results_dir=None) -> dict:
    """Figures, index.html and summary.json into ``out``; returns the summary."""
    from .compare_cmd import save_outcome
    from .store import provenance
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings = {"total": data["wall_time"]}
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
    with open(out / "summary.json", "w") as fh:
        dump_json(summary, fh)
    if results_dir is not None:
        for rec in data["records"]:
            o = rec["outcome"]
            save_outcome(Path(results_dir) / rec["check"].name, o, {**o.to_dict(), "provenance": prov})
    return summary


# --------------------------------------------------------------------- CLI --

def add_arguments(parser):
    parser.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                        help="scenarios to report (default: the profile's)")
    parser.add_argument("--out", help="output folder (default: reports/PROFILE)")
    parser.add_argument("--profile", default="paper", help="profile with the scenario list and tolerances "
                                                           "(default: paper)")
    parser.add_argument("--engines", help="comma-separated engines (default: the profile's, or all)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field of every scenario (repeatable)")
    sp = parser.add_mutually_exclusive_group()
    sp.add_argument("--spectra", dest="spectra", action="store_true", default=None,
                    help="compute Lyapunov spectra for every scenario")
    sp.add_argument("--no-spectra", dest="spectra", action="store_false", help="skip all spectra")
    parser.add_argument("--no-crosscheck", action="store_true", help="skip the model crosscheck")
    parser.add_argument("--crosscheck-states", type=int, default=50, metavar="N",
                        help="random states per crosscheck (default 50)")
    parser.add_argument("--perturb", action="append", default=[], metavar="ENGINE:KEY=VALUE",
                        help="give ENGINE a modified scenario (see `mbxval check --help`)")
    parser.add_argument("--workers", type=int, help="parallel processes (default: the CPU count)")
    parser.add_argument("--json", action="store_true", help="print summary.json")


def run(args) -> int:
    from mbxval.engines import ENGINES

    from .check import load_profile
    from .compare_cmd import parse_perturbations
    from .store import new_run_dir
    if args.crosscheck_states < 1:
        raise ValueError(f"--crosscheck-states: must be a positive integer, got {args.crosscheck_states}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: must be at least 1, got {args.workers}")
    profile = load_profile(args.profile)
    engines = None
    if args.engines:
        engines = [e.strip() for e in args.engines.split(",") if e.strip()]
        for e in engines:
            if e not in ENGINES:
                raise ValueError(f"--engines: unknown engine {e!r} (known: {', '.join(ENGINES)})")
    checks = _checks_for(profile, args.scenarios, engines=engines, sets=args.set, spectra=args.spectra)
    data = build_report(profile, checks, perturb=parse_perturbations(args.perturb), workers=args.workers,
                        crosscheck=not args.no_crosscheck, crosscheck_states=args.crosscheck_states)
    out = Path(args.out) if args.out else Path("reports") / profile.name
    results = new_run_dir("report", out.name)
    summary = write_report(out, profile, data, results_dir=results)
    if args.json:
        dump_json(summary)
    size = (out / "index.html").stat().st_size
    print(f"{'PASS' if summary['passed'] else 'FAIL'}: report {out / 'index.html'} ({size / 1e6:.2f} MB), "
          f"summary {out / 'summary.json'}; runs in {results}", file=sys.stderr if args.json else sys.stdout)
    return 0 if summary["passed"] else 1
