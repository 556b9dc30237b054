"""Matplotlib figures of the paper's studies (Figs. 4-8), written as PNG and SVG.

Each function takes the JSON form of the matching study's result in
:mod:`mbxval.comparisons.studies` (its ``to_dict()``, or the same read back
from a ``--json`` file), draws the paper's axes and writes ``<stem>.png``
and ``<stem>.svg``; it returns the paths.  Dense point clouds
are rasterised inside the SVG so the files stay small.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["bifurcation_figure", "poincare_figure", "trajectory_figure", "basins_figure",
           "exponent_vs_step_figure", "save"]

_LABELS = {"psi1": r"$\psi_1$", "psi2": r"$\psi_2$", "psi3": r"$\psi_3$",
           "dpsi1": r"$\dot\psi_1$", "dpsi2": r"$\dot\psi_2$", "dpsi3": r"$\dot\psi_3$",
           "yO2": r"$y_{O2}$", "yO3": r"$y_{O3}$", "yO4": r"$y_{O4}$", "xO4": r"$x_{O4}$",
           "q1": r"$q_1$"}
# seed 0 (the scenario's own state, e.g. the paper's green orbit), then the paper's blue, red
_COLORS = ["tab:green", "tab:blue", "tab:red", "tab:orange", "tab:purple", "tab:brown",
           "tab:pink", "tab:olive", "tab:cyan", "tab:gray"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, stem) -> list[str]:
    """Write ``stem.png`` (100 dpi, 128 colours) and ``stem.svg`` (text as text, point
    clouds rasterised); close the figure; return the paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    import matplotlib
    for ext, kw in (("png", {"dpi": 100}), ("svg", {"dpi": 72})):
        p = stem.with_suffix("." + ext)
        with matplotlib.rc_context({"svg.fonttype": "none"}):  # text as text: small files
            fig.savefig(p, bbox_inches="tight", **kw)
        if ext == "png":
            _shrink_png(p)
        paths.append(str(p))
    _plt().close(fig)
    return paths


def _shrink_png(path):
    """Re-save a PNG with a 128-colour palette (plots have few colours): files 3-4x smaller."""
    try:
        from PIL import Image
    except ImportError:  # Pillow comes with matplotlib; without it the PNG stays as written
        return
    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)


def _params_stub(result):
    class P:  # the identical rods of Section 5 unless the result says otherwise
        lambda2 = result.get("lambda2", 1.0)
        lambda3 = result.get("lambda3", 1.0)
        eta = result.get("eta", 2.5)
    return P


def bifurcation_figure(result: dict, stem, *, observable: str = "yO4", xlim=None,
                       branches=None, exponents_branch=None) -> list[str]:
    """Fig. 4a/c (section observable vs the parameter) and, with exponents, Fig. 4b.

    result: :func:`~mbxval.comparisons.studies.bifurcation` output as a dict
    (``BifurcationResult.to_dict()``); branches:
    names to draw (default all), one colour per branch; ``xlim`` zooms
    (Fig. 4c: (0.7880, 0.7885)).  Transitions where a periodic branch begins
    or ends (refined ones if present) are dotted lines.  The exponent panel
    shows ``exponents_branch`` (default: the branch with the largest mean λ1,
    the paper's 'blue' route to hyperchaos).
    """
    from ..studies import observable as obs

    plt = _plt()
    pts = [p for p in result["points"] if p.get("status") == "ok" and p.get("section")]
    names = sorted({p["branch"] for p in pts}) if branches is None else list(branches)
    has_exp = any(p.get("exponents") for p in pts)
    nrows = 2 if has_exp else 1
    fig, axs = plt.subplots(nrows, 1, figsize=(7.5, 4.2 * nrows), sharex=True, squeeze=False)
    ax = axs[0, 0]
    par = _params_stub(result)
    seeds = result.get("seeds") or []
    n_dots = sum(len(p["section"]) for p in pts) or 1
    size = float(np.clip(3e4 / n_dots, 0.3, 4.0))
    # up-sweeps first, so that the down-sweeps (the paper's direction) are drawn on top,
    # and the first seeds last (on top)
    def order(n):
        seed = n[1:].partition("-")[0]
        return (not n.endswith("-up"), -(int(seed) if seed.isdigit() else 0))

    for name in sorted(names, key=order):
        xs, ys = [], []
        for p in pts:
            if p["branch"] != name:
                continue
            if xlim and not (xlim[0] <= p["value"] <= xlim[1]):
                continue
            sec = np.asarray(p["section"], float)
            ys.append(obs(observable, sec, par))
            xs.append(np.full(len(sec), p["value"]))
        if not xs:
            continue
        seed, _, direction = name[1:].partition("-")
        k = int(seed) if seed.isdigit() else 0
        label = name
        if k < len(seeds) and seeds[k].get("kind"):
            sd = seeds[k]
            label += (f" (seed: {sd['kind']}" + (f"-{sd['period']}" if sd.get("period") else "")
                      + f", {sd['impacts_per_period']:.3g} impacts/T)")
        ax.scatter(np.concatenate(xs), np.concatenate(ys), s=size, lw=0,
                   alpha=0.8 if direction != "up" else 0.45, color=_COLORS[k % len(_COLORS)],
                   marker="o" if direction != "up" else "s", label=label, rasterized=True)
    ax.set_ylabel(_LABELS.get(observable, observable))
    ax.set_title(f"Bifurcation diagram ({result.get('scenario', '')}, "
                 f"{result.get('engine', '')}): Poincaré section, one point per period")
    trans = result.get("refined") or result.get("transitions") or []
    for t in trans:
        # only where a periodic branch begins or ends (chaotic kinds change too often)
        if not (t["from"].startswith("period-") or t["to"].startswith("period-")):
            continue
        if xlim and not (xlim[0] <= t["value"] <= xlim[1]):
            continue
        ax.axvline(t["value"], color="0.6", lw=0.4, ls=":")
    if names:
        ax.legend(markerscale=max(1.0, 6.0 / size), fontsize=7, loc="best")
    if has_exp:
        ax2 = axs[1, 0]
        sel = exponents_branch or _most_chaotic(pts, names)
        rs = sorted((p for p in pts if p["branch"] == sel and p.get("exponents")),
                    key=lambda p: p["value"])
        if xlim:
            rs = [p for p in rs if xlim[0] <= p["value"] <= xlim[1]]
        v = [p["value"] for p in rs]
        for i, style in enumerate(("-", "--")):
            ax2.plot(v, [p["exponents"][i] if len(p["exponents"]) > i else np.nan for p in rs],
                     style, lw=0.8, color="k", label=rf"$\lambda_{i + 1}$")
        ax2.axhline(0.0, color="0.5", lw=0.5)
        ax2.set_ylabel("largest exponents [nats / unit time]")
        ax2.set_title(f"Two largest non-trivial exponents, branch {sel}", fontsize=9)
        ax2.legend(fontsize=8)
    axs[-1, 0].set_xlabel(_LABELS.get(result.get("param"), result.get("param", "")))
    if xlim:
        axs[-1, 0].set_xlim(*xlim)
    return save(fig, stem)


def _most_chaotic(pts, names):
    """The branch whose largest exponent is largest on average (Fig. 4b shows the 'blue' one)."""
    best, score = None, -math.inf
    for n in names:
        v = [p["exponents"][0] for p in pts if p["branch"] == n and p.get("exponents")]
        if v and float(np.mean(v)) > score:
            best, score = n, float(np.mean(v))
    return best


def _kind(result) -> str:
    c = result.get("classification") or {}
    if not c.get("kind"):
        return ""
    per = f" {c['period']}" if c.get("period") else ""
    imp = result.get("impacts_per_period")
    return f" ({c['kind']}{per}" + (f", {imp:.3g} impacts/T)" if imp is not None else ")")


def poincare_figure(result: dict, stem, *, pairs=(("psi1", "dpsi1"), ("psi2", "dpsi2"),
                                                  ("psi3", "dpsi3"))) -> list[str]:
    """Poincaré map projections (Figs. 5c, 7b, 7c): section points in (ψi, ψ̇i) planes."""
    from ..studies import observable as obs

    plt = _plt()
    sec = np.asarray(result["section"], float)
    par = _params_stub(result)
    fig, axs = plt.subplots(1, len(pairs), figsize=(3.4 * len(pairs), 3.2), squeeze=False)
    for ax, (a, b) in zip(axs[0], pairs):
        ax.scatter(obs(a, sec, par), obs(b, sec, par), s=0.8, lw=0, color="tab:blue",
                   rasterized=True)
        ax.set_xlabel(_LABELS.get(a, a))
        ax.set_ylabel(_LABELS.get(b, b))
    w = result.get("t_window", [None, None])
    fig.suptitle(f"Poincaré map{_kind(result)}, {result.get('scenario', '')}: "
                 f"q1 = {result.get('q1')}, "
                 f"t in ({w[0]:.0f}, {w[1]:.0f}), {len(sec)} points", fontsize=10)
    fig.tight_layout()
    return save(fig, stem)


def trajectory_figure(result: dict, stem) -> list[str]:
    """Phase trajectories (Figs. 5b, 5d, 6b-d, 7a): (ψi, ψ̇i), i = 1..3, over the window."""
    plt = _plt()
    tr = result["trajectory"]
    x = np.asarray(tr["x"], float)
    fig, axs = plt.subplots(1, 3, figsize=(10, 3.2))
    for i, ax in enumerate(axs):
        ax.plot(x[:, i], x[:, 3 + i], lw=0.5, color="tab:blue", rasterized=True)
        ax.set_xlabel(_LABELS[f"psi{i + 1}"])
        ax.set_ylabel(_LABELS[f"dpsi{i + 1}"])
    w = tr.get("window", [tr["t"][0], tr["t"][-1]])
    fig.suptitle(f"Phase trajectory{_kind(result)}, {result.get('scenario', '')}: "
                 f"q1 = {result.get('q1')}, "
                 f"t in ({w[0]:.0f}, {w[1]:.0f})", fontsize=10)
    fig.tight_layout()
    return save(fig, stem)


def _attractor_colors(atts, n) -> list[str]:
    """Colours by attractor id, the paper's where they apply: green for the impact-free
    solution, blue for the (hyper)chaotic one or else the periodic one with impacts and
    the largest basin, red for the next one, then the rest of the palette."""
    colours: dict[int, str] = {}
    palette = ["tab:blue", "tab:red"]
    for a in atts:
        if a["impacts_per_period"] == 0 and "tab:green" not in colours.values():
            colours[a["id"]] = "tab:green"
    for a in atts:
        if a["kind"] != "periodic" and a["id"] not in colours and palette:
            colours[a["id"]] = palette.pop(0)
    for a in sorted(atts, key=lambda a: (-a.get("cells", 0), a["id"])):
        if a["id"] not in colours and palette:
            colours[a["id"]] = palette.pop(0)
    rest = [c for c in _COLORS + ["0.3", "0.5", "0.7"] if c not in colours.values()]
    return [colours.get(k) or rest.pop(0) for k in range(n)]


def basins_figure(result: dict, stem) -> list[str]:
    """Basins of attraction (Figs. 5a, 6a): one colour per attractor, infeasible states grey."""
    plt = _plt()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    g0, g1 = result["grid"]
    a0, a1 = np.asarray(result["axes"][g0]), np.asarray(result["axes"][g1])
    lab = np.asarray(result["labels"], int)  # lab[i, j]: g0[i], g1[j]
    atts = result["attractors"]
    n = max([a["id"] for a in atts] + [-1]) + 1
    colors = ["0.85", "black"] + _attractor_colors(atts, n)
    cmap = ListedColormap(colors)
    img = np.where(lab == -1, 0, np.where(lab == -2, 1, lab + 2))
    d0 = (a0[1] - a0[0]) if len(a0) > 1 else 1.0
    d1 = (a1[1] - a1[0]) if len(a1) > 1 else 1.0
    fig, ax = plt.subplots(figsize=(5.6, 5.0))
    ax.imshow(img.T, origin="lower", cmap=cmap, vmin=-0.5, vmax=len(colors) - 0.5,
              extent=(a0[0] - d0 / 2, a0[-1] + d0 / 2, a1[0] - d1 / 2, a1[-1] + d1 / 2),
              interpolation="nearest", aspect="auto")
    handles = [Patch(color=colors[a["id"] + 2],
                     label=f"{a['id']}: {a['kind']}"
                           + (f" p={a['period']}" if a.get("period") else "")
                           + f", {a['impacts_per_period']:.2g} imp./T, {100 * a['fraction']:.0f} %")
               for a in atts]
    handles.append(Patch(color=colors[0], label="infeasible (penetrates the wall)"))
    if np.any(lab == -2):
        handles.append(Patch(color=colors[1], label="failed"))
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12),
              ncol=1, frameon=False)
    ax.set_xlabel(_LABELS.get(g0, g0) + "(0)")
    ax.set_ylabel(_LABELS.get(g1, g1) + "(0)")
    if g0.startswith("psi") and g1.startswith("psi"):
        ticks = [-math.pi, -math.pi / 2, 0, math.pi / 2, math.pi]
        names = [r"$-\pi$", r"$-\pi/2$", "0", r"$\pi/2$", r"$\pi$"]
        ax.set_xticks(ticks, names)
        ax.set_yticks(ticks, names)
    ax.set_title(f"Basins of attraction, q1 = {result.get('q1')} "
                 f"({lab.shape[0]}x{lab.shape[1]})", fontsize=10)
    return save(fig, stem)


def exponent_vs_step_figure(result: dict, stem) -> list[str]:
    """Fig. 8: the running estimate of the largest exponent for each step size (and adaptive)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, r in enumerate(result["runs"]):
        h = r.get("history")
        if h and h.get("t"):
            ax.plot(h["t"], h["lambda1"], lw=0.8, color=_COLORS[k % len(_COLORS)],
                    label=f"{r['label']}: {r['lambda1']:.4f}", rasterized=True)
        else:
            ax.axhline(r["lambda1"], lw=0.8, color=_COLORS[k % len(_COLORS)],
                       label=f"{r['label']}: {r['lambda1']:.4f}")
    ax.set_xlabel("t")
    ax.set_ylabel(r"$\lambda_1$ [nats / unit time]")
    ax.set_title(f"Largest exponent vs integration step, {result.get('scenario', '')} "
                 f"(q1 = {result.get('q1')})", fontsize=10)
    ax.legend(fontsize=8)
    return save(fig, stem)
