"""The report's figures of one scenario's comparison, as base64 PNGs: ψ(t), error growth,
impact timeline, Lyapunov spectra (with the paper's Table 1 column)."""
from __future__ import annotations

import base64
import io

import numpy as np

from mbxval.reference.geometry import LN2

from ..analysis.table1 import PAPER_TABLE1

__all__ = ["figure_psi", "figure_error", "figure_impacts", "figure_spectra", "seven_exponents",
           "png_base64"]

_COLORS = ["black", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:olive", "tab:cyan"]
_STYLES = ["-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1)), "-", "--"]
_CONSTRAINT = {1: ("O2", "tab:blue"), 2: ("O3", "tab:green"), 3: ("O4 (tip)", "tab:red")}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def png_base64(fig, dpi=80) -> str:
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
    return png_base64(fig)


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
    return png_base64(fig)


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
    return png_base64(fig)


def seven_exponents(spec):
    """(7,) exponents incl. the trivial 0 of Eq. 24 and their error bars, descending."""
    ex = np.append(spec.exponents, 0.0)
    er = np.append(spec.stderr, 0.0)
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
        ex, er = seven_exponents(spec)
        ax.errorbar(k - 0.4 + width * (i + 0.5), ex / LN2, yerr=2 * er / LN2, fmt="o", ms=4, capsize=3,
                    color=_COLORS[i % len(_COLORS)], label=f"{name} ({spec.method})")
    if table1:
        vals = np.array(PAPER_TABLE1[table1][2])
        ax.plot(k + 0.4 - width / 2, vals, "kx", ms=7, label=f"paper, Table 1 col. {table1}")
    ax.axhline(0, color="gray", lw=0.6)
    ax.set_xticks(k, [rf"$\lambda_{i}$" for i in k])
    ax.set_ylabel("bits per unit t")
    ax.set_title(r"Lyapunov spectra (7-D, Eq. 24, incl. the trivial 0; bars: $\pm 2\sigma$)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return png_base64(fig)
