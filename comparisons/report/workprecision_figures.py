"""Figures of the work-precision study (``mbxval workprecision``), written as PNG and SVG.

Each function takes the study's JSON summary (:meth:`WorkPrecisionResult.to_dict`, or the
same read back from ``summary.json``):

* :func:`work_precision_figure`: one scenario, one panel per error metric: log error against
  log CPU seconds per simulated time unit, one line per engine and setting axis (points in
  the order of the refined setting), the Pareto front as a black step line, the yardstick's
  floor as a grey band; configurations that did not reproduce what is measured (error inf)
  are marked along the top edge;
* :func:`orders_figure`: error against the refined setting for the lines with a theoretical
  order, each with its fitted slope and the theory;
* :func:`workprecision_figures`: all of them into a folder (``wp-SCENARIO``, ``wp-orders``,
  ``wp-SCENARIO-dynamics`` where the study located a transition: its error against the CPU
  seconds of the location, and ``headline-blue-impact_time``: the blue orbit's impact-time
  panel alone, the README's figure), returning the paths.
"""
from __future__ import annotations

import math
from pathlib import Path

from .study_figures import save

__all__ = ["work_precision_figure", "orders_figure", "workprecision_figures", "PANELS", "SHORT"]

#: the metrics drawn per scenario (the first is the scenario's primary error)
PANELS = {
    "smooth": ("state", "energy"),
    "paper-q07885-blue": ("impact_time", "state", "restitution"),
    "unequal-rods-collapse": ("impact_time", "contact_start", "state"),
    "paper-q0750-hyperchaotic": ("statistics", "spectrum", "impact_time"),
}
#: short names of the scenarios for file names and titles
SHORT = {"smooth": "smooth", "paper-q07885-blue": "blue", "unequal-rods-collapse": "collapse",
         "paper-q0750-hyperchaotic": "hyperchaotic"}
_LABEL = {"state": "state error at t_s", "impact_time": "impact-time error (first N impacts)",
          "restitution": "|e_eff - e|", "contact_start": "contact-phase start error",
          "contact_end": "contact-phase end error", "energy": "energy-balance residual (max over time)",
          "penetration": "max penetration [l1]",
          "statistics": "KS distance of the section (max over coordinates)",
          "spectrum": "spectrum error / combined std. error",
          "dynamics": "|q1* - q1*_ref| of the located transition"}
#: the configurations' kind and cost of a metric's panel (default: timed runs, per time unit)
_KIND = {"spectrum": "spectrum", "dynamics": "dynamics"}
_COST = {"dynamics": ("cpu_seconds", "CPU seconds of the location")}
_PER_UNIT = ("cpu_per_time_unit", "CPU seconds per simulated time unit")


def _color(engine: str) -> str:
    """The engine's colour (:attr:`mbxval.engines.Engine.color`; gray for one not installed here)."""
    from mbxval.engines import get_engine
    try:
        return get_engine(engine).color
    except (ImportError, ValueError):
        return "gray"

_MARKERS = "os^vD<>pP*hX"


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _num(v) -> float:
    if v is None:
        return math.nan
    return float(v)


def _lines(confs, scenario, kind):
    out: dict = {}
    for c in confs:
        if c["scenario"] == scenario and c["kind"] == kind:
            out.setdefault((c["engine"], c["line"]), []).append(c)
    return {k: sorted(v, key=lambda c: c["axis_value"]) for k, v in out.items()}


def _panel(ax, summary, scenario, metric):
    confs = summary["configurations"]
    kind = _KIND.get(metric, "run")
    cost, cost_label = _COST.get(metric, _PER_UNIT)
    groups = _lines(confs, scenario, kind)
    seen: dict = {}
    failed = []
    for (engine, label), cs in groups.items():
        k = seen.setdefault(engine, 0)
        seen[engine] += 1
        xs = [_num(c[cost]) for c in cs]
        ys = [_num(c["errors"][metric]) for c in cs]
        ok = [(x, y) for x, y, c in zip(xs, ys, cs) if math.isfinite(x) and math.isfinite(y) and y > 0
              and c["status"] == "SUCCESS"]
        failed += [(x, engine) for x, y, c in zip(xs, ys, cs) if math.isfinite(x)
                   and (math.isinf(y) or (c["status"] != "SUCCESS" and math.isfinite(y)))]
        if not ok:
            continue
        ax.plot([p[0] for p in ok], [p[1] for p in ok], marker=_MARKERS[k % len(_MARKERS)], ms=4,
                lw=1.0, color=_color(engine), label=f"{engine}: {cs[0]['axis']} ({label})")
    front = (summary.get("pareto", {}).get(scenario, {}) or {}).get(metric)
    if front:
        pts = sorted((_num(confs[i][cost]), _num(confs[i]["errors"][metric])) for i in front)
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        ax.step(xs, ys, where="post", color="k", lw=2.2, alpha=0.35, zorder=0, label="Pareto front")
        ax.plot(xs, ys, "o", mfc="none", mec="k", ms=8, zorder=0)
    floor = _num((summary.get("floors", {}).get(scenario) or {}).get(metric))
    if math.isfinite(floor) and floor > 0:
        ax.axhspan(1e-300, floor, color="0.85", zorder=-1, label="yardstick floor")
    ax.set_xscale("log")
    ax.set_yscale("log")
    if failed:
        ax.plot([f[0] for f in failed], [0.98] * len(failed), "x", transform=ax.get_xaxis_transform(),
                color="0.4", ms=5, label="not reproduced (inf) / run stopped")
    ax.set_xlabel(cost_label)
    ax.set_ylabel(_LABEL.get(metric, metric))
    ax.grid(True, which="major", alpha=0.3)
    ys_all = [_num(c["errors"][metric]) for cs in groups.values() for c in cs]
    finite = [y for y in ys_all if math.isfinite(y) and y > 0]
    if finite:
        ax.set_ylim(max(min(finite) / 3, 1e-16), max(finite) * 3)


def work_precision_figure(summary: dict, scenario: str, stem, metrics=None) -> list[str]:
    """The work-precision diagrams of ``scenario`` (one panel per metric) -> the paths."""
    plt = _plt()
    metrics = tuple(metrics or PANELS.get(scenario, ("impact_time", "state")))
    fig, axes = plt.subplots(1, len(metrics), figsize=(6.0 * len(metrics) + 3.0, 5.6 if len(metrics) > 1 else 6.0),
                             squeeze=False)
    for ax, m in zip(axes[0], metrics):
        _panel(ax, summary, scenario, m)
        ax.set_title(f"{SHORT.get(scenario, scenario)}: {m}", fontsize=10)
    handles, labels = {}, []
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    fig.legend([handles[lab] for lab in labels], labels, loc="center left", bbox_to_anchor=(1.0, 0.5),
               fontsize=8, frameon=False, ncol=1 if len(labels) <= 28 else 2)
    against = ("the reference engine's value of the transition" if metrics == ("dynamics",)
               else "the reference's DOPRI5 at rtol 1e-13")
    fig.suptitle(f"work-precision, {scenario} (errors against {against})", fontsize=10)
    fig.tight_layout()
    return save(fig, stem)


def orders_figure(summary: dict, stem) -> list[str]:
    """Error against the refined setting for the lines with a theoretical order -> the paths."""
    plt = _plt()
    orders = [o for o in summary["orders"] if o.get("expected") is not None and o["errors"]]
    axes_names = list(dict.fromkeys(o["axis"] for o in orders))
    if not axes_names:
        return []
    fig, axes = plt.subplots(1, len(axes_names), figsize=(5.6 * len(axes_names), 5.2), squeeze=False)
    for ax, name in zip(axes[0], axes_names):
        k = 0
        for o in orders:
            if o["axis"] != name:
                continue
            ci = o.get("order_ci95")
            fit = f"{o['order']:.2f}" + (f" ± {ci:.2f}" if ci is not None and math.isfinite(_num(ci)) else "")
            what = SHORT.get(o["scenario"], o["scenario"])
            if o.get("metric") == "dynamics":
                what += f", {o.get('transition')}"
            ax.plot(o["axis_values"], o["errors"], marker=_MARKERS[k % len(_MARKERS)], ms=4,
                    color=_color(o["engine"]), ls="--" if o.get("metric") == "dynamics" else "-",
                    label=f"{o['engine']} {o['line']} ({what}): {fit} (theory {o['expected']:g})")
            k += 1
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(name)
        ax.set_ylabel("error (the scenario's primary metric; dashed: a transition's value)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("convergence orders: slope of log error against log setting (95% interval)", fontsize=10)
    fig.tight_layout()
    return save(fig, stem)


def workprecision_figures(summary: dict, out) -> list[str]:
    """Every figure of the study into folder ``out``; returns the paths (PNG and SVG)."""
    out = Path(out)
    scenarios = list(dict.fromkeys(c["scenario"] for c in summary["configurations"]))
    paths = []
    kinds = {(c["scenario"], c["kind"]) for c in summary["configurations"]}
    for sc in scenarios:
        if (sc, "run") in kinds or (sc, "spectrum") in kinds:
            paths += work_precision_figure(summary, sc, out / f"wp-{SHORT.get(sc, sc)}")
        if (sc, "dynamics") in kinds:
            paths += work_precision_figure(summary, sc, out / f"wp-{SHORT.get(sc, sc)}-dynamics",
                                           metrics=("dynamics",))
    paths += orders_figure(summary, out / "wp-orders")
    if (("paper-q07885-blue", "run")) in kinds:
        paths += work_precision_figure(summary, "paper-q07885-blue", out / "headline-blue-impact_time",
                                       metrics=("impact_time",))
    return paths
