"""Plain-text accounts of the studies' results (what the commands print without ``--json``)."""
from __future__ import annotations

import numpy as np

from ._paper import PAPER_TRANSITIONS, PAPER_WINDOWS
from ._records import StepStudy
from .sweeps.basins import BasinsResult
from .sweeps.bifurcation import BifurcationResult
from .sweeps.poincare import PoincareResult

__all__ = ["bifurcation_summary", "basins_summary", "poincare_summary",
           "exponent_vs_step_summary"]


def _store_and_figures(lines: list[str], store, figures, indent: str = "") -> None:
    if store:
        lines.append(f"store: {store} (rerun with --resume to reuse it)")
    for f in figures:
        lines.append(f"{indent}wrote {f}")


def bifurcation_summary(res: BifurcationResult, figures=()) -> str:
    """Branches (kinds per branch), transitions (refined ones if any), windows, the paper's values."""
    sw = res.sweep
    lines = [f"bifurcation of {res.scenario} in {res.param} over "
             f"[{res.lo:g}, {res.hi:g}] (engine {res.engine}): "
             f"{len(res.points)} points, {sw.ran} run, "
             f"{sw.reused} from the store, {sw.wall_time:.1f} s on {sw.executor}"]
    by: dict[str, list] = {}
    for p in res.points:
        by.setdefault(p.branch, []).append(p)
    for name, ps in sorted(by.items()):
        kinds: dict[str, int] = {}
        for p in ps:
            k = p.kind + (f"-{p.period}" if p.period else "")
            kinds[k] = kinds.get(k, 0) + 1
        lines.append(f"  {name}: " + ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())))
    trans = res.refined or res.transitions
    lines.append(f"transitions ({'refined' if res.refined else 'between neighbours'}):")
    for t in sorted(trans, key=lambda t: (t.branch, -t.value)):
        lines.append(f"  {t.branch:<10} {res.param} = {t.value:.6f} "
                     f"[{t.between[0]:.6f}, {t.between[1]:.6f}]  {t.kind}"
                     f"{' (jump)' if t.jump and t.kind != 'jump' else ''}: "
                     f"{t.from_} -> {t.to}")
    if res.windows:
        lines.append("periodic windows:")
        for w in res.windows:
            lines.append(f"  {w.branch:<10} [{w.range[0]:.5f}, {w.range[1]:.5f}] "
                         f"period {list(w.period)}")
    if res.param == "q1":
        lines.append("paper (Section 5): " + "; ".join(f"{t['what']} at {t['value']}"
                                                       for t in PAPER_TRANSITIONS)
                     + "; windows " + ", ".join(f"({a}, {b})" for a, b in PAPER_WINDOWS))
    _store_and_figures(lines, res.store, figures)
    return "\n".join(lines)


def basins_summary(res: BasinsResult, figures=()) -> str:
    """Grid, infeasible and failed cells, cost, and each attractor with its basin fraction."""
    lab = np.asarray(res.labels)
    lines = [f"basins of {res.scenario} (q1 = {res.q1}, engine {res.engine}) on "
             f"{res.grid[0]} x {res.grid[1]}, {lab.shape[0]}x{lab.shape[1]} cells: "
             f"{100 * res.infeasible_fraction:.1f} % infeasible, {res.failed} failed, "
             f"{res.mean_periods_per_cell:.0f} periods per cell on average, "
             f"{res.sweep.wall_time:.1f} s on {res.sweep.executor}"]
    for a in res.attractors:
        ex = ("" if not a.exponents else
              ", exponents " + ", ".join(f"{v:+.3f}" for v in a.exponents))
        lines.append(f"  attractor {a.id}: {a.kind}"
                     + (f" period {a.period}" if a.period else "")
                     + f", {a.impacts_per_period:.3g} impacts/period, "
                       f"{100 * a.fraction:.2f} % of feasible cells ({a.cells}){ex}; "
                       "e.g. x0 = "
                     + "[" + ", ".join(f"{v:.3f}" for v in a.example_initial_state) + "]")
    _store_and_figures(lines, res.store, figures)
    return "\n".join(lines)


def poincare_summary(res: PoincareResult, figures=()) -> str:
    """Section size and window, the attractor, its exponents."""
    c = res.classification
    lines = [f"{res.scenario} (q1 = {res.q1}, engine {res.engine}): "
             f"{len(res.section)} section points for t in ({res.t_window[0]:.0f}, "
             f"{res.t_window[1]:.0f})",
             f"  attractor: {c.kind}" + (f", period {c.period}" if c.period else "")
             + f", {res.impacts_per_period:.4g} impacts per period"]
    if res.exponents:
        lines.append("  largest exponents: " + ", ".join(f"{v:+.4f}" for v in res.exponents))
    _store_and_figures(lines, None, figures, indent="  ")
    return "\n".join(lines)


def exponent_vs_step_summary(res: StepStudy) -> str:
    """Fig. 8 as a table: λ1 per step size."""
    lines = [f"Fig. 8, {res.scenario} (q1 = {res.q1}), t in "
             f"({res.t_transient:g}, {res.t_end:g}), {res.unit}:"]
    for r in res.runs:
        lines.append(f"  {r.label:<20} lambda1 = {r.lambda1:+.5f}   ({r.wall_time:.1f} s)")
    return "\n".join(lines)
