"""The parameter map's figure: the brute-force map as background, continued curves on top.

:func:`map_figure` draws a map (the Dataset of
:meth:`~mbxval.comparisons.studies.sweeps.parameter_map.ParameterMapResult.to_xarray`, or a
NetCDF file of it) as an image of its attractor classes (periodic ones coloured, the
non-periodic ones grey: darker when impacting), the two-parameter curves of ``mbxval curves --json``
(:func:`load_curves`: fold, Neimark-Sacker, period-doubling, grazing, with their codimension-2
points) over it, and the paper's line -- the scenario's value of the second parameter, ω1 = 1
for Fig. 4 -- with Section 5's transitions (:data:`~mbxval.comparisons.studies.PAPER_TRANSITIONS`)
marked on it; a second panel shows λ1 where the map computed it.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .study_figures import _LABELS, _plt, save

__all__ = ["load_curves", "map_figure", "CURVE_STYLES"]

#: line style of each curve kind (unknown kinds are drawn black, dash-dotted)
CURVE_STYLES = {"fold": ("tab:red", "-"), "ns": ("tab:purple", "--"),
                "neimark-sacker": ("tab:purple", "--"), "pd": ("tab:orange", "-."),
                "period-doubling": ("tab:orange", "-."), "grazing": ("black", ":")}
#: the paper's colours for its period-1 orbits (Figs. 4, 6): green none, red 2, blue 4 impacts
_PAPER_COLORS = {"P1, 0 impacts": "tab:green", "P1, 2 impacts": "tab:red",
                 "P1, 4 impacts": "tab:blue"}
_P1_OTHER = ["tab:orange", "tab:brown", "tab:olive", "tab:cyan"]
#: longer periods by period (any number of impacts): one colour each
_PERIOD_COLORS = {2: "deepskyblue", 3: "magenta", 4: "darkcyan", 5: "gold", 6: "lime",
                  7: "darkviolet", 8: "navy"}
_LONG = "black"


def load_curves(path, params) -> list[dict]:
    """The curves of a ``mbxval curves --json`` file, each as ``{"kind", "points" (n, 2),
    "codim2": [{"kind", "point"}]}`` in the order of ``params`` (a curve over the same two
    parameters the other way round is swapped); a file that cannot be used is a ValueError
    naming it and the field."""
    where = f"--curves {path}"
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{where}: cannot read it ({exc})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not JSON ({exc})") from None
    curves = data.get("curves") if isinstance(data, dict) else None
    if not isinstance(curves, list):
        raise ValueError(f"{where}: expected {{\"curves\": [...]}}")
    out = []
    for k, c in enumerate(curves):
        at = f"{where}: curves[{k}]"
        if not isinstance(c, dict) or not isinstance(c.get("kind"), str):
            raise ValueError(f"{at}.kind: expected a string")
        cp = c.get("params")
        if not isinstance(cp, list) or sorted(map(str, cp)) != sorted(params):
            raise ValueError(f"{at}.params: expected {list(params)} (the map's), got {cp!r}")
        swap = list(cp) != list(params)
        pts = _pairs(c.get("points"), f"{at}.points")
        co = []
        for m, d in enumerate(c.get("codim2") or []):
            if not isinstance(d, dict) or not isinstance(d.get("kind"), str):
                raise ValueError(f"{at}.codim2[{m}].kind: expected a string")
            co.append({"kind": d["kind"],
                       "point": _pairs([d.get("point")], f"{at}.codim2[{m}].point")[0]})
        if swap:
            pts = pts[:, ::-1]
            for d in co:
                d["point"] = d["point"][::-1]
        out.append({"kind": c["kind"], "points": pts, "codim2": co})
    return out


def _pairs(v, at: str) -> np.ndarray:
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        raise ValueError(f"{at}: expected [[v1, v2], ...] numbers") from None
    if a.ndim != 2 or a.shape[1] != 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"{at}: expected [[v1, v2], ...] finite numbers")
    return a


def _edges(ax: np.ndarray) -> np.ndarray:
    if len(ax) == 1:
        return np.array([ax[0] - 0.5, ax[0] + 0.5])
    mid = 0.5 * (ax[1:] + ax[:-1])
    return np.concatenate([[2 * ax[0] - mid[0]], mid, [2 * ax[-1] - mid[-1]]])


def _group(name: str) -> str:
    """The legend entry of a class: each period-1 class alone, longer periods by period."""
    if name.startswith("P") and not name.startswith("P1,"):
        p = int(name[1:name.index(",")])
        return f"P{p}" if p in _PERIOD_COLORS else "P9 or longer"
    return name


def _class_colors(names) -> list:
    colors, other = [], {}
    for n in names:
        g = _group(n)
        if n in _PAPER_COLORS:
            colors.append(_PAPER_COLORS[n])
        elif n.startswith("P1,"):
            colors.append(other.setdefault(n, _P1_OTHER[len(other) % len(_P1_OTHER)]))
        elif n.startswith("P"):
            colors.append(_PERIOD_COLORS.get(int(g[1:]) if g[1:].isdigit() else 0, _LONG))
        elif n == "failed":
            colors.append("black")
        elif n == "infeasible":
            colors.append("white")
        else:
            colors.append("0.55" if "no impacts" not in n else "0.8")
    return colors


def _legend_patches(names, colors, label) -> list:
    from matplotlib.patches import Patch
    groups: dict[str, list] = {}
    for k, n in enumerate(names):
        c = int(np.sum(label == k))
        if c:
            groups.setdefault(_group(n), []).append((n, c, colors[k]))
    out = []
    for g, members in groups.items():
        total = sum(c for _, c, _ in members)
        if len(members) == 1:
            text = f"{members[0][0]} ({total})"
        else:
            imp = sorted(int(n.split(", ")[1].split()[0]) for n, _, _ in members)
            text = f"{g}, {imp[0]}-{imp[-1]} impacts per cycle ({total})"
        out.append(Patch(facecolor=members[0][2], edgecolor="0.3", label=text))
    return out


def map_figure(ds, stem, *, curves=(), transitions=None, title: str | None = None) -> list[str]:
    """Draw the map ``ds`` (a Dataset or a NetCDF path) with ``curves`` (:func:`load_curves`)
    and the paper's line and ``transitions`` (default Section 5's, when the first parameter is
    q1); write ``stem.png`` and ``stem.svg``; return the paths."""
    import xarray as xr
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D

    if not isinstance(ds, xr.Dataset):
        with xr.open_dataset(ds) as f:
            ds = f.load()
    plt = _plt()
    p1, p2 = json.loads(ds.attrs["params"])
    names = json.loads(ds.attrs["label_names"])
    base = [float(v) for v in json.loads(ds.attrs["scenario_values"])]
    x, y = ds[p1].values, ds[p2].values
    label = ds["label"].values
    lam = ds["lambda1"].values
    has_lam = bool(np.isfinite(lam).any())
    fig, axes = plt.subplots(1, 2 if has_lam else 1, figsize=(13 if has_lam else 8.5, 5.6),
                             squeeze=False)
    ax = axes[0, 0]
    colors = _class_colors(names)
    xe, ye = _edges(x), _edges(y)
    ax.pcolormesh(xe, ye, label, cmap=ListedColormap(colors), vmin=-0.5,
                  vmax=len(names) - 0.5, rasterized=True, shading="flat")
    handles = _legend_patches(names, colors, label)
    seen = set()
    for c in curves:
        color, ls = CURVE_STYLES.get(c["kind"].lower(), ("black", "-."))
        lab = None if c["kind"] in seen else f"{c['kind']} curve"
        seen.add(c["kind"])
        ax.plot(c["points"][:, 0], c["points"][:, 1], color=color, ls=ls, lw=1.8, label=lab)
        for d in c["codim2"]:
            ax.plot(*d["point"], marker="*", ms=13, color=color, mec="black", ls="none")
            ax.annotate(d["kind"], d["point"], textcoords="offset points", xytext=(5, 5),
                        fontsize=8)
    curve_handles = [Line2D([], [], color=CURVE_STYLES.get(k.lower(), ("black", "-."))[0],
                            ls=CURVE_STYLES.get(k.lower(), ("black", "-."))[1], lw=1.8,
                            label=f"{k} curve") for k in dict.fromkeys(c["kind"] for c in curves)]
    if any(c["codim2"] for c in curves):
        curve_handles.append(Line2D([], [], marker="*", ms=11, color="white", mec="black",
                                    ls="none", label="codimension-2 point"))
    # the paper's line (its value of the second parameter) and Section 5's transitions on it
    ax.axhline(base[1], color="white", lw=2.6)
    ax.axhline(base[1], color="black", lw=1.0, ls="--")
    line_handles = [Line2D([], [], color="black", ls="--",
                           label=f"the paper's line, {p2} = {base[1]:g}")]
    if transitions is None and p1 == "q1":
        from ..studies import PAPER_TRANSITIONS
        transitions = PAPER_TRANSITIONS
    tr = [t for t in (transitions or ()) if x.min() <= t["value"] <= x.max()]
    if tr:
        ax.plot([t["value"] for t in tr], [base[1]] * len(tr), "v", color="yellow", mec="black",
                ms=9, ls="none")
        line_handles.append(Line2D([], [], marker="v", color="yellow", mec="black", ls="none",
                                   label="the paper's transitions (Section 5)"))
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_xlabel(_LABELS.get(p1, p1))
    ax.set_ylabel(_LABELS.get(p2, p2))
    mp = float(ds.attrs.get("mean_periods_per_point", math.nan))
    ax.set_title(title or f"{ds.attrs.get('scenario', '')}: attractor from the "
                 f"{'paper' if ds.attrs.get('start') == 'paper' else 'neighbour'}'s state, "
                 f"{len(x)}x{len(y)}, {mp:.3g} periods/point", fontsize=10)
    ax.legend(handles=handles + curve_handles + line_handles, fontsize=7, loc="upper left",
              bbox_to_anchor=(1.01, 1.0), framealpha=0.9)
    if has_lam:
        ax2 = axes[0, 1]
        vmax = max(float(np.nanmax(np.abs(lam))), 1e-3)
        m = ax2.pcolormesh(xe, ye, lam, cmap="coolwarm", vmin=-vmax, vmax=vmax, rasterized=True)
        fig.colorbar(m, ax=ax2, label=r"$\lambda_1$ (nats per unit time)")
        ax2.axhline(base[1], color="black", lw=1.0, ls="--")
        ax2.set_xlabel(_LABELS.get(p1, p1))
        ax2.set_title(r"$\lambda_1$ at the non-periodic points (blank: not computed)",
                      fontsize=10)
    fig.tight_layout()
    return save(fig, stem)
