"""Fig. 4c redrawn with continued branches: the paper's axes (q1, y_O4 on the section).

:func:`continuation_figure` takes the JSON form of
:func:`mbxval.comparisons.studies.continuation` (``ContinuationResult.to_dict()``)
and, optionally, that of a bifurcation sweep (``mbxval bifurcation --json``),
whose section points are drawn underneath as dots.  Each continued branch is
a line per section point of its period-k orbits (k lines), solid where the
orbit is stable, dashed where it is not; located bifurcations are marked
(fold ▲ F, period doubling ■ PD, Neimark-Sacker ◆ NS, grazing ✕ G) and
labelled with their value.  Written as PNG and SVG by :func:`~.study_figures.save`.
"""
from __future__ import annotations

import numpy as np

from .study_figures import _LABELS, _params_stub, _plt, save

__all__ = ["continuation_figure"]

_MARKERS = {"fold": "^", "period-doubling": "s", "neimark-sacker": "D", "grazing": "X"}
#: colour by the seed's name (the paper's colours), else by branch index
_SEED_COLORS = (("green", "tab:green"), ("table1-6d", "tab:purple"), ("blue", "tab:blue"),
                ("red", "tab:red"))
_OTHER = ["tab:orange", "tab:cyan", "tab:brown", "tab:pink", "tab:olive", "black"]


_SHORT = {"fold": "F", "period-doubling": "PD", "neimark-sacker": "NS", "grazing": "G"}


def _colors(branches: list[dict]) -> list[str]:
    """The paper's colour for a seed named after it, the other colours in turn for the rest."""
    out, k = [], 0
    for br in branches:
        label = br["seed"]["label"]
        c = next((c for key, c in _SEED_COLORS if key in label), None)
        if c is None:
            c = _OTHER[k % len(_OTHER)]
            k += 1
        out.append(c)
    return out


def _runs(items: list[tuple[float, float, bool | None]]):
    """Split (x, y, stable) items ordered by arclength into runs of one stability; a
    bifurcation (stable None) joins both neighbouring runs."""
    runs, cur, cur_st = [], [], None
    for x, y, st in items:
        if st is None:
            cur.append((x, y))
            continue
        if cur_st is None or st == cur_st:
            cur.append((x, y))
            cur_st = st
        else:
            runs.append((cur_st, cur))
            cur = [cur[-1], (x, y)] if cur else [(x, y)]
            cur_st = st
    if cur:
        runs.append((cur_st, cur))
    return runs


def _draw(ax, result, sweep, observable, xlim, par, obs, annotate):
    if sweep:
        pts = [p for p in sweep.get("points", []) if p.get("status") == "ok" and p.get("section")]
        xs, ys = [], []
        for p in pts:
            if xlim and not (xlim[0] <= p["value"] <= xlim[1]):
                continue
            sec = np.asarray(p["section"], float)
            ys.append(obs(observable, sec, par))
            xs.append(np.full(len(sec), p["value"]))
        if xs:
            ax.scatter(np.concatenate(xs), np.concatenate(ys), s=2.0, lw=0, color="0.55",
                       alpha=0.6, rasterized=True, label="sweep (section points)")
    marked = set()
    for br, color in zip(result["branches"], _colors(result["branches"])):
        k = int(br["period"])
        items = [(p["s"], p["value"], np.asarray(p["section"], float), p["stable"])
                 for p in br["points"]]
        if k == 1:  # a located bifurcation joins the lines of its two sides
            items += [(b["s"], b["value"], np.asarray(b["state"], float)[None, :], None)
                      for b in br["bifurcations"]]
        items.sort(key=lambda it: it[0])
        label = f"{br['name']}: period {k}, seed {br['seed']['label']}"
        first = True
        for j in range(k):
            seq = [(v, float(obs(observable, sec[j], par)), st) for _, v, sec, st in items]
            for stable, run in _runs(seq):
                xy = np.asarray(run)
                ax.plot(xy[:, 0], xy[:, 1], color=color, lw=1.4,
                        ls="-" if stable else (0, (4, 2)), label=label if first else None)
                first = False
        for b in br["bifurcations"]:
            if xlim and not (xlim[0] <= b["value"] <= xlim[1]):
                continue
            y = float(obs(observable, np.asarray(b["state"], float), par))
            kind = b["kind"]
            ax.plot([b["value"]], [y], _MARKERS.get(kind, "o"), color="k", ms=6, mfc=color,
                    label=kind if kind not in marked else None, zorder=5)
            marked.add(kind)
            if annotate:
                ax.annotate(f"{_SHORT.get(kind, kind)} {b['value']:.7f}", (b["value"], y),
                            textcoords="offset points", xytext=(4, 6), fontsize=7)
    if xlim:
        ax.set_xlim(*xlim)


def _detail_ylim(result, observable, xlim, par, obs):
    """The y range of the branches that carry bifurcations (within xlim), padded by 15 %."""
    ys = []
    for br in result["branches"]:
        if not br["bifurcations"]:
            continue
        for p in br["points"]:
            if xlim and not (xlim[0] <= p["value"] <= xlim[1]):
                continue
            ys.extend(np.atleast_1d(obs(observable, np.asarray(p["section"], float), par)))
    if not ys:
        return None
    lo, hi = float(min(ys)), float(max(ys))
    pad = 0.15 * max(hi - lo, 1e-3)
    return lo - pad, hi + pad


def continuation_figure(result: dict, stem, *, sweep: dict | None = None,
                        observable: str = "yO4", xlim=None, detail: bool = True,
                        title: str | None = None) -> list[str]:
    """Draw the continued branches of ``result`` over the points of ``sweep``; write stem.png/.svg.

    ``xlim``: the parameter axis (Fig. 4c: (0.7880, 0.7885)); ``detail``: add a
    second panel zoomed onto the branches that carry bifurcations.  Returns the paths.
    """
    from mbxval.comparisons.studies import observable as obs

    plt = _plt()
    par = _params_stub(result)
    ylim = _detail_ylim(result, observable, xlim, par, obs) if detail else None
    n = 2 if ylim else 1
    fig, axs = plt.subplots(n, 1, figsize=(8.5, 4.6 * n), squeeze=False)
    ylab = _LABELS.get(observable, observable) + " on the section"
    for i in range(n):
        ax = axs[i, 0]
        _draw(ax, result, sweep, observable, xlim, par, obs, annotate=(i == n - 1))
        ax.set_ylabel(ylab)
        ax.set_xlabel(_LABELS.get(result.get("param", "q1"), result.get("param", "q1")))
        if i == 1:
            ax.set_ylim(*ylim)
            ax.set_title("detail: the impacting branches", fontsize=9)
        ax.ticklabel_format(axis="x", useOffset=False)
    axs[0, 0].set_title(title or (f"Continuation ({result.get('scenario', '')}): periodic "
                                  "orbits, stable solid, unstable dashed"), fontsize=10)
    axs[0, 0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return save(fig, stem)
