"""Fig. 4a/4c's transitions on every engine, over the reference's (``mbxval dynamics --figure``).

:func:`dynamics_figure` takes the JSON form of :func:`mbxval.comparisons.studies.dynamics.
dynamics` (``DynamicsResult.to_dict()``): for Fig. 4a's range q1 ∈ [0.75, 0.7885] and Fig. 4c's
[0.7880, 0.7885], one row per engine; the reference's located transitions are vertical lines
(fold ▲, Neimark-Sacker ◆, grazing ✕, Section 5), each engine's located values its markers
(a compliant wall's at each stiffness, lighter where softer), a cell without a value a grey
circle at the reference's value.  A third panel gives |value - reference| per engine and
transition (log scale), the matrix's differences.
"""
from __future__ import annotations

from .study_figures import _plt, save

__all__ = ["dynamics_figure"]

_MARKERS = {"fold": "^", "period-doubling": "s", "neimark-sacker": "D", "grazing": "X"}


def _color(engine: str) -> str:
    try:
        from mbxval.engines import get_engine
        return get_engine(engine).color
    except Exception:  # a plug-in engine missing here: its colour only
        return "gray"


def dynamics_figure(result: dict, stem) -> list[str]:
    """Write ``stem.png`` and ``stem.svg``; return their paths."""
    plt = _plt()
    engines = list(result["engines"])
    refs = result.get("reference_values", {})
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.45 * len(engines) + 2.2),
                             gridspec_kw={"width_ratios": [3, 2, 2]})
    for ax, (lo, hi), title in ((axes[0], (0.75, 0.7885), "Fig. 4a: q1 ∈ [0.75, 0.7885]"),
                                (axes[1], (0.7880, 0.7885), "Fig. 4c: q1 ∈ [0.7880, 0.7885]")):
        for i, e in enumerate(engines):
            for c in result["engines"][e]["transitions"]:
                ref = c.get("reference_value")
                if ref is not None and lo <= ref <= hi:
                    ax.axvline(ref, color="0.8", lw=0.8, zorder=0)
                settings = c.get("settings") or [{"transition": c["value"]}]
                n = len(settings)
                for j, s in enumerate(settings):
                    v = s["transition"]
                    if v is None or not lo <= v <= hi:
                        continue
                    ax.plot(v, i, _MARKERS.get(c["kind"], "o"), color=_color(e),
                            alpha=(j + 1) / n, ms=7)
                if c["value"] is None and ref is not None and lo <= ref <= hi:
                    ax.plot(ref, i, "o", mfc="none", mec="0.6", ms=6)
        ax.set_xlim(lo - 0.01 * (hi - lo), hi + 0.01 * (hi - lo))
        ax.set_yticks(range(len(engines)))
        ax.set_yticklabels(engines)
        ax.invert_yaxis()
        ax.set_xlabel("q1")
        ax.set_title(title, fontsize=10)
    ax = axes[2]
    keys = list(refs)
    for i, e in enumerate(engines):
        for k, c in enumerate(result["engines"][e]["transitions"]):
            d = c.get("difference")
            if d is None or c["transition"] not in keys:
                continue
            y = max(abs(d), 1e-16)
            ax.plot(y, i + 0.08 * (k - len(keys) / 2), _MARKERS.get(c["kind"], "o"),
                    color=_color(e), ms=6)
    ax.set_xscale("log")
    ax.set_yticks(range(len(engines)))
    ax.set_yticklabels([])
    ax.invert_yaxis()
    ax.axvline(1e-6, color="0.6", ls=":", lw=0.8)
    ax.set_xlabel("|value - reference by the same method| (1e-16: equal)")
    ax.set_title("differences from the reference", fontsize=10)
    note = "  ".join(f"{m} {k}" for k, m in (("fold", "▲"), ("Neimark-Sacker", "◆"),
                                             ("grazing", "✕")))
    fig.suptitle(f"Section 5's transitions per engine ({note}; lines: the reference)"
                 + (" — quick" if result.get("quick") else ""), fontsize=11)
    fig.tight_layout()
    return save(fig, stem)
