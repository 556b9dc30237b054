"""Section 5's transitions as the paper gives them, as the sweep finds them, as continuation locates them.

:func:`transition_table` puts side by side, for each transition of
:data:`~mbxval.comparisons.studies._paper.PAPER_TRANSITIONS` (and the end of the 2-impact orbit, which
the paper does not give): the paper's value, the bifurcation sweep's (the
committed figures' values, :data:`COMMITTED_SWEEP`, or a sweep's
transitions), the value continuation locates on the branch of the seed the
paper's solution corresponds to, and the cause of each difference, read off
the measured branch:

* above a Neimark-Sacker point the orbit is stable but its complex pair is
  within 1 - |μ| of the unit circle, so a section converges as |μ|^n:
  *slow convergence near a Neimark-Sacker point*;
* below it the torus is born with zero size and grows like sqrt(q_NS - q):
  *a torus too small to see* when its measured section spread (with
  :func:`measure_transitions`) is under :data:`TORUS_VISIBLE`, else the slow growth
  out of the now unstable orbit (e-folding time 1 / ln|μ| periods) is again
  *slow convergence near a Neimark-Sacker point*;
* below a fold no orbit exists, but the state lingers near the fold's orbit
  for a passage time ~ π / sqrt(q_fold - q) periods before it falls onto
  another attractor: *a fold followed by a jump to another attractor*
  (the measured passage; a passage shorter than the section points a diagram
  needs to call a point periodic cannot explain a value);
* a grazing ends an orbit where its basin has shrunk to the gap margin;
* a value within the sweep's bracket: *the scan's resolution*;
* else *not explained*.

The simulations behind the causes (:func:`measure_transitions`) run on the engine the
continuation ran on (its ``engine`` and ``options``), through the engine protocol.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.params import NondimParams

from .._paper import PAPER_TRANSITIONS
from ..sections.sections import observable
from .orbits import OrbitSettings, PeriodMaps, angle_residual, with_value
from .records import ContinuationResult

__all__ = ["COMMITTED_SWEEP", "TRANSITION_ROLES", "PRINTED", "transition_table",
           "measure_transitions", "transition_table_text"]

#: the committed sweep's values (reports/figures/README.md, "Transitions"), q1 decreasing:
#: transition -> (value, bracket, how)
COMMITTED_SWEEP = {
    "red branch (periodic, impacts) vanishes": (
        0.788298, None, "the 4-impact period-1 orbit loses periodicity (bisected)"),
    "blue branch: periodic -> quasi-periodic": (
        0.78830, (0.788297, 0.788299), "bisected, down sweep"),
    "blue branch: transition to chaos": (0.771125, (0.77100, 0.77125), "155 values"),
    "blue branch: periodic domain begins": (0.769250, (0.769202, 0.769298), "400 values, down"),
    "blue branch: periodic domain ends (hyperchaos below)": (
        0.765680, (0.765632, 0.765728), "400 values, down"),
    "2-impact orbit (Figs. 6a/6d red) ends": (
        0.765197, (0.765149, 0.765246), "400 values, jump onto the chaotic attractor"),
}

#: transition -> (the seed whose branch carries it, the kinds that end or change its orbit)
TRANSITION_ROLES = {
    "red branch (periodic, impacts) vanishes": ("paper-q07885-table1-6d", ("fold", "grazing")),
    "blue branch: periodic -> quasi-periodic": ("paper-q07885-blue", ("neimark-sacker",)),
    "blue branch: transition to chaos": (None, ()),
    "blue branch: periodic domain begins": ("period-5", ("fold",)),
    "blue branch: periodic domain ends (hyperchaos below)": (
        "period-5", ("fold", "period-doubling", "grazing", "neimark-sacker")),
    "2-impact orbit (Figs. 6a/6d red) ends": ("paper-q07885-red", ("fold", "grazing",
                                                                   "period-doubling")),
}

#: the paper's values as printed in Section 5 (their last digit gives their precision)
PRINTED = {"red branch (periodic, impacts) vanishes": "0.788106",
           "blue branch: periodic -> quasi-periodic": "0.788232",
           "blue branch: transition to chaos": "0.7715",
           "blue branch: periodic domain begins": "0.7700",
           "blue branch: periodic domain ends (hyperchaos below)": "0.7659"}

#: a torus whose section spans less than this in y_O4 (units of l1; a thousandth of a rod,
#: below a pixel of a figure whose axis spans the rods' 2 l1 of Fig. 4) is "too small to see"
TORUS_VISIBLE = 1e-3

#: section points a diagram needs before it calls a point periodic (the studies' classifier,
#: :func:`~mbxval.comparisons.studies.sections.sections.run_section` ``min_samples``): a shorter passage cannot show as an orbit
MIN_SECTION_POINTS = 40


def _branch_of(result: ContinuationResult, label: str):
    """The branch a seed's orbit lies on: its own, or the one it was found a duplicate of."""
    for b in result.branches:
        if b.seed.label == label:
            return b, b.seed
    for sk in result.skipped:
        if sk["seed"]["label"] == label and sk["reason"].startswith("on branch "):
            name = sk["reason"].split()[-1]
            b = next((b for b in result.branches if b.name == name), None)
            if b is not None:
                return b, sk["seed"]
    return None, None


def _seed_s(branch, seed) -> float:
    """Arclength of the branch point nearest to the seed's orbit."""
    value = seed["value"] if isinstance(seed, dict) else seed.value
    state = np.asarray(seed["state"] if isinstance(seed, dict) else seed.state, float)
    best = min(branch.points, key=lambda p: (abs(p.value - value) > 1e-12,
                                            np.abs(angle_residual(np.asarray(p.state), state)).max()))
    return best.s


def _first_down(branch, seed, kinds):
    """The first bifurcation of ``kinds`` met from the seed's point along the direction in which
    the parameter decreases (the paper's direction)."""
    s0 = _seed_s(branch, seed)
    pts = sorted(branch.points, key=lambda p: p.s)
    i = min(range(len(pts)), key=lambda j: abs(pts[j].s - s0))
    # which way along s the parameter decreases from the seed
    if i + 1 < len(pts):
        sgn = 1.0 if pts[i + 1].value < pts[i].value else -1.0
    else:
        sgn = -1.0 if i > 0 and pts[i - 1].value < pts[i].value else 1.0
    cands = sorted((b for b in branch.bifurcations if b.kind in kinds and sgn * (b.s - s0) > 0),
                   key=lambda b: sgn * (b.s - s0))
    return cands[0] if cands else None


def _period_k_events(result, k, kinds, which):
    evs = [b for br in result.branches if br.period == k for b in br.bifurcations
           if b.kind in kinds]
    if not evs:
        return None
    return max(evs, key=lambda b: b.value) if which == "highest" else min(evs, key=lambda b: b.value)


def _modulus_at(branch, value, stable: bool) -> float | None:
    """The largest |μ| at ``value`` on the part of the branch of the given stability,
    interpolated between the two neighbouring points that bracket it (None if none do); the
    located bifurcations, where stability changes, belong to both sides."""
    items = sorted([(p.s, p.value, max(abs(complex(m)) for m in p.multipliers), p.stable)
                    for p in branch.points]
                   + [(b.s, b.value, max(abs(complex(m)) for m in b.multipliers), None)
                      for b in branch.bifurcations])
    best = None
    for (_, va, ma, sa), (_, vb, mb, sb) in zip(items, items[1:]):
        if (sa is not None and sa != stable) or (sb is not None and sb != stable) or va == vb:
            continue
        if min(va, vb) <= value <= max(va, vb):
            m = ma + (value - va) / (vb - va) * (mb - ma)
            best = m if best is None or abs(m - 1.0) < abs(best - 1.0) else best
    return best


def _cause(kind, located, value, bracket, measured, branch=None, bif=None,
           printed: str | None = None) -> str:
    """Why ``value`` (the paper's or the sweep's) differs from the located one.

    bracket: the sweep's neighbouring values around its transition; printed:
    the paper's value as printed (half a unit of its last digit is its precision).
    """
    if value is None or located is None:
        return ""
    d = value - located
    if bracket is not None and min(bracket) <= located <= max(bracket):
        return "agrees: within the scan's resolution (the sweep's bracket holds it)"
    if printed is not None and "." in printed:
        half = 0.5 * 10.0 ** -len(printed.split(".")[1])
        if abs(d) <= half:
            return f"agrees to the printed digits (|difference| {abs(d):.1g} <= {half:g})"
    if kind == "neimark-sacker":
        if d > 0:
            mu = _modulus_at(branch, value, True) if branch is not None else None
            extra = (f": at {value:.6g} the orbit is stable with |μ| = {mu:.5f}, a deviation "
                     f"decays by 1/e in {1.0 / -math.log(mu):.0f} periods") if mu else ""
            return "slow convergence near a Neimark-Sacker point" + extra
        t = measured.get(("torus", value))
        mu = _modulus_at(branch, value, False) if branch is not None else None
        grow = math.log(mu) if mu else None
        growth = (f"the torus grows out of the orbit by a factor e in {1.0 / grow:.0f} periods "
                  f"at {value:.6g}") if grow and grow > 0 else ""
        if t is None:
            return ("a torus too small to see or slow convergence near a Neimark-Sacker point "
                    f"(the torus's size is measured with --measure){': ' + growth if growth else ''}")
        if t < TORUS_VISIBLE:
            return (f"a torus too small to see: at {value:.6g} its section spans {t:.2g} in "
                    f"y_O4 (below {TORUS_VISIBLE:g} l1)" + (f"; {growth}" if growth else ""))
        return (f"slow convergence near a Neimark-Sacker point: {growth or 'the torus grows slowly'}"
                f"; fully grown it spans {t:.2g} in y_O4, large enough to see")
    if kind == "fold":
        if d * (bif.sides[0]["value"] - located if bif else -1.0) > 0:
            return (f"a jump from another attractor (hysteresis): the orbit exists from its "
                    f"fold at {located:.7f} on, and a sweep that comes from the other side "
                    "stays on a coexisting attractor until that one ends")
        n = measured.get(("passage", value))
        if n is None:
            return ("a fold followed by a jump to another attractor (the passage time past "
                    "the fold is measured with --measure)")
        if n < MIN_SECTION_POINTS:
            return (f"not explained: past the fold at {located:.7f} the state stays near its "
                    f"orbit for only {n} periods at {value:.6g} before it falls onto another "
                    f"attractor, fewer than the {MIN_SECTION_POINTS} section points a diagram "
                    "needs to show a periodic point")
        return (f"a fold followed by a jump to another attractor: the slow passage lasts {n} "
                f"periods at {value:.6g}")
    if kind == "grazing":
        g = measured.get(("margin", value))
        if d * (bif.sides[0]["value"] - located if bif else 1.0) < 0:
            return "not explained: the value lies beyond the grazing, where the orbit is gone"
        held = measured.get(("hold", value))
        if held is not None and not held[0]:
            return (f"a grazing ends the orbit at {located:.7f}; just above it the basin "
                    f"shrinks with the gap margin ({g:.2g} at {value:.6g}): one sweep step "
                    f"(from {held[1]:.6g}) moves the orbit by {held[2]:.2g}, and the state "
                    "started there hits the wall and leaves (the scan's resolution)")
        extra = f" (gap margin {g:.2g} at {value:.6g})" if g is not None else ""
        return ("not explained: a grazing ends the orbit at "
                f"{located:.7f}, below the value; the orbit exists there{extra}")
    return "not explained"


def transition_table(result: ContinuationResult, *, sweep=None, measured: dict | None = None,
                     roles: dict | None = None) -> list[dict]:
    """One row per transition: the paper's value, the sweep's, the located one, and the causes.

    sweep: None for the committed sweep (:data:`COMMITTED_SWEEP`), else a dict
    {transition: (value, bracket, how)} of another sweep's values; measured:
    from :func:`measure_transitions` (torus sizes, passage times, margins);
    roles: overrides of :data:`TRANSITION_ROLES`.  A row whose seed's branch
    is not in ``result`` (e.g. no period-5 seed) has no located value.
    """
    sweep = COMMITTED_SWEEP if sweep is None else sweep
    measured = measured or {}
    roles = {**TRANSITION_ROLES, **(roles or {})}
    paper = {t["what"]: t["value"] for t in PAPER_TRANSITIONS}
    names = [t["what"] for t in PAPER_TRANSITIONS] + [
        n for n in roles if n not in paper]
    rows = []
    for name in names:
        seed, kinds = roles.get(name, (None, ()))
        bif, branch = None, None
        if seed and seed.startswith("period-"):
            k = int(seed.split("-")[1])
            which = "highest" if "begins" in name else "lowest"
            bif = _period_k_events(result, k, kinds, which)
            branch = next((b for b in result.branches if bif in b.bifurcations), None)
        elif seed:
            branch, sd = _branch_of(result, seed)
            if branch is not None:
                bif = _first_down(branch, sd, kinds)
        sw = sweep.get(name)
        row = {"transition": name, "paper": paper.get(name),
               "sweep": sw[0] if sw else None, "sweep_bracket": list(sw[1]) if sw and sw[1] else None,
               "sweep_how": sw[2] if sw else "", "branch": branch.name if branch else None,
               "kind": bif.kind if bif else None, "continuation": bif.value if bif else None,
               "precision": bif.precision if bif else None,
               "multipliers": ([[float(complex(m).real), float(complex(m).imag)]
                                for m in bif.multipliers] if bif else None),
               "critical": (None if bif is None or bif.critical is None
                            else abs(complex(bif.critical)))}
        if bif is None:
            why = ("not a bifurcation of a periodic orbit: the torus breaks up, continuation "
                   "has nothing to locate") if not seed else \
                  f"not located: no continued branch for {seed}"
            row["cause_paper"] = row["cause_sweep"] = why
        else:
            row["cause_paper"] = _cause(bif.kind, bif.value, row["paper"], None, measured,
                                        branch, bif, printed=PRINTED.get(name))
            row["cause_sweep"] = _cause(bif.kind, bif.value, row["sweep"], sw[1] if sw else None,
                                        measured, branch, bif)
        rows.append(row)
    return rows


# ---------------------------------------------------------- measurements ----

def _engine_at(maps: PeriodMaps, params, param, value, rtol):
    """The engine of ``maps`` at ``param`` = ``value``, DOPRI5 at ``rtol`` (atol rtol / 10)."""
    return maps.at(with_value(params, param, value), OrbitSettings(rtol=rtol))


def _passage(params, param, x, value, *, leave=0.02, max_periods=5000, rtol=1e-10,
             maps: PeriodMaps | None = None) -> int:
    """Periods until the section x(nT) at ``value`` leaves the ``leave`` neighbourhood of x."""
    eng = _engine_at(maps or PeriodMaps(), params, param, value, rtol)
    f = eng.flow(x, 0.0)
    T = eng.scenario.period
    for n in range(1, max_periods + 1):
        f.advance(n * T)
        if np.abs(angle_residual(f.x, x)).max() > leave:
            return n
    return max_periods


def _torus_spread(params, param, x, value, *, transient, periods=400, rtol=1e-10,
                  maps: PeriodMaps | None = None) -> float:
    """y_O4 range of the section at ``value`` after ``transient`` periods from x."""
    eng = _engine_at(maps or PeriodMaps(), params, param, value, rtol)
    p = eng.scenario.params
    f = eng.flow(x, 0.0)
    T = eng.scenario.period
    f.advance(transient * T)
    span = f.advance((transient + periods) * T, t_out=T * np.arange(transient + 1,
                                                                     transient + periods + 1))
    y = observable("yO4", np.asarray(span.x), p)
    return float(np.ptp(y))


def _hold(params, param, branch, v_from, v_to, *, periods=300, rtol=1e-10,
          maps: PeriodMaps | None = None):
    """Does a sweep step from v_from to v_to keep the orbit?  (held, v_from, moved): the state
    of the branch's orbit at v_from, run at v_to; held if it ends within 1e-3 of the orbit
    at v_to (both interpolated from the branch's stable points), moved: their distance."""
    from .arclength import Problem

    maps = maps or PeriodMaps()
    pts = sorted((p for p in branch.points if p.stable), key=lambda p: p.value)
    if len(pts) < 2:
        return (True, v_from, 0.0)

    def orbit_at(v):
        near = min(pts, key=lambda p: abs(p.value - v))
        prob = Problem(with_value(params, param, v), param, branch.period,
                       settings=OrbitSettings(), step=1.0, max_state_step=1.0, maps=maps)
        pt = prob.at_value(np.asarray(near.state, float), v)
        return None if pt is None else pt.x

    xa, xb = orbit_at(v_from), orbit_at(v_to)
    if xa is None or xb is None:
        return (True, v_from, 0.0)
    eng = _engine_at(maps, params, param, v_to, rtol)
    f = eng.flow(xa, 0.0)
    f.advance(periods * branch.period * eng.scenario.period)
    held = bool(np.abs(angle_residual(f.x, xb)).max() < 1e-3)
    return (held, float(v_from), float(np.abs(angle_residual(xa, xb)).max()))


def measure_transitions(result: ContinuationResult, scenario, rows: list[dict], *,
                        max_transient: int = 20000, engine: str | None = None,
                        options: dict | None = None) -> dict:
    """The simulations behind the table's causes, at the paper's and the sweep's values.

    For a fold: the passage time (periods) from the fold's orbit until the section moves
    0.02 away; for a Neimark-Sacker point below it: the torus's y_O4 spread after a
    transient of 10 growth times 1 / ln|μ| (at most ``max_transient`` periods) from the
    NS orbit nudged by 1e-4; for a grazing: the gap margin of the branch point nearest the
    value, and whether one step of the sweep (its bracket, upper to lower end) keeps the
    orbit (:func:`_hold`).  ``scenario``: the continuation's scenario (or its parameters
    alone); engine, options: what runs the simulations (default: the continuation's own,
    ``result.engine`` and ``result.options``).
    """
    if isinstance(scenario, NondimParams):
        params, base = scenario, None
    else:
        params, base = scenario.params, scenario
    maps = PeriodMaps(base, result.engine if engine is None else engine,
                      result.options if options is None else options)
    out = {}
    for row in rows:
        bif = next((b for br in result.branches for b in br.bifurcations
                    if row["continuation"] is not None and b.value == row["continuation"]
                    and b.kind == row["kind"]), None)
        if bif is None:
            continue
        branch = next(b for b in result.branches if bif in b.bifurcations)
        x = np.asarray(bif.state, float)
        for value in (row["paper"], row["sweep"]):
            if value is None:
                continue
            if bif.kind == "fold" and (value - bif.value) * (bif.sides[0]["value"] - bif.value) < 0:
                out[("passage", value)] = _passage(params, result.param, x, value, maps=maps)
            elif bif.kind == "neimark-sacker" and value < bif.value:
                mu = _modulus_at(branch, value, False)
                grow = math.log(mu) if mu else None
                n = int(min(max_transient, 10.0 / grow)) if grow and grow > 0 else max_transient
                out[("torus", value)] = _torus_spread(params, result.param, x + 1e-4, value,
                                                      transient=n, maps=maps)
            elif bif.kind == "grazing":
                p = min(branch.points, key=lambda p: abs(p.value - value))
                out[("margin", value)] = p.gap_margin
        br = row.get("sweep_bracket")
        if bif.kind == "grazing" and br:
            out[("hold", row["sweep"])] = _hold(params, result.param, branch, max(br), min(br),
                                                maps=maps)
    return out


def transition_table_text(rows: list[dict]) -> str:
    """The table as text (what ``mbxval continuation --table`` prints)."""
    def f(v, d=7):
        return "-" if v is None else f"{v:.{d}f}"

    lines = ["transition | paper | sweep | continuation (kind, |critical μ|) | cause (paper) | "
             "cause (sweep)"]
    for r in rows:
        cont = ("-" if r["continuation"] is None else
                f"{r['continuation']:.8f} ({r['kind']}"
                + (f", |μ| = {r['critical']:.6f}" if r["critical"] is not None else "") + ")")
        lines.append(f"{r['transition']} | {f(r['paper'], 6)} | {f(r['sweep'], 6)} | {cont} | "
                     f"{r['cause_paper']} | {r['cause_sweep']}")
    return "\n".join(lines)
