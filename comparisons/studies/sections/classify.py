"""Attractor identification on the Poincaré section, the same for bifurcation diagrams and basins.

1. *Period detection on the section* (:func:`detect_period`).  The
   trajectory has period p (in forcing periods) if the last ``repeats`` cycles
   repeat, |x_k - x_{k-p}| < ``tol`` (max-norm, angles compared modulo 2π),
   or if the p-th return map, fitted as an affine map to the last
   ``fit_points`` returns of each phase, contracts (multipliers inside
   ``max_multiplier``) to a fixed point within ``linear_radius`` whose
   position is certain to ``max_residual`` (:func:`linear_fixed_point`): this
   extrapolation recognises weakly stable orbits long before they converge
   (the blue orbit at q1 = 0.7885 spirals in by 0.7 % per period).  The
   smallest such p <= ``max_period`` is taken.
2. *Impact rate*: impacts (and persistent-contact phases) per forcing
   period over the analysed window; a periodic attractor has an integer
   number of impacts per cycle.
3. *Largest exponents, when needed*: a trajectory with no period is
   non-periodic; if exponents are computed (the engine's spectrum, the two
   largest of the six non-trivial ones, nats per unit time) it is
   ``quasi-periodic`` (λ1 < ``chaos_eps``), ``chaotic`` (λ1 >= eps > λ2) or
   ``hyperchaotic`` (λ2 >= eps); otherwise plain ``non-periodic``
   (:func:`kind_from_exponents`).

Early stopping: a run is checked every ``chunk`` periods and stops once two
checks in a row find the same cycle (a passage near a saddle can look
periodic for a while); a basin cell also stops as non-periodic from
``settle_periods`` on when no return distance of any period trends down
(:func:`settled_nonperiodic`).  Cells are merged into attractors by
:func:`merge_attractors` (periodic: same period, same impacts per cycle,
cycles equal up to a cyclic shift within ``match_tol`` plus their
uncertainties; non-periodic: both impact-free or both impacting with impact
rates within 20 % + 0.05 per period), in grid order, so the labels do not
depend on the order in which parallel workers finish.  With recurrence
(:mod:`.recurrence`), a run also stops as soon as its section points stay
near an attractor already identified by these rules (basins: in earlier
cells; a continuation: at the previous parameter value); new attractors,
periodic or not, are identified by the rules above alone.

Pure NumPy on section points (n, 6); no engine is run here.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mbxval.reference.geometry import state_distance

from .._records import FAILED, INFEASIBLE, AttractorGroup, BasinCell, states

__all__ = ["same_attractor", "INFEASIBLE", "FAILED", "ClassifySettings", "FixedPoint", "PeriodFit",
           "Classification", "linear_fixed_point", "detect_period", "settled_nonperiodic",
           "kind_from_exponents", "classify_section", "cycle_distance", "set_distance",
           "merge_attractors", "confirm_period"]


@dataclass(frozen=True)
class ClassifySettings:
    """Tolerances of the attractor identification (see the module docstring).

    tol: period detection of converged cycles; fit_points, fit_tol,
    max_multiplier, linear_radius, max_residual: the linearised-return-map test
    of :func:`detect_period` (an extrapolated cycle must be certain to
    ``max_residual``); loose_tol, window: :func:`settled_nonperiodic`;
    max_period: longest period looked for (forcing periods); repeats: cycles
    that must repeat; match_tol: merging cycles of different runs; chaos_eps:
    exponent threshold (nats per unit time); jump_tol: section distance that
    marks a jump between attractors.
    """

    tol: float = 1e-6
    fit_points: int = 20
    fit_tol: float = 1e-2
    max_multiplier: float = 0.999
    linear_radius: float = 0.15
    max_residual: float = 0.01
    loose_tol: float = 5e-2
    window: int = 60
    max_period: int = 16
    repeats: int = 3
    match_tol: float = 0.1
    chaos_eps: float = 0.005
    jump_tol: float = 0.1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class FixedPoint(NamedTuple):
    """A fixed point of a fitted return map: state (6,), error bound, multipliers (6,)."""

    state: np.ndarray
    bound: float
    multipliers: np.ndarray


class PeriodFit(NamedTuple):
    """What :func:`detect_period` found: period (None: none), how, residual, cycle (p, 6)."""

    period: int | None
    how: str
    residual: float
    cycle: np.ndarray | None


@dataclass(frozen=True)
class Classification:
    """The attractor a section shows (:func:`classify_section`).

    kind: 'periodic' | 'quasi-periodic' | 'chaotic' | 'hyperchaotic' |
    'non-periodic'; period, how, residual: of the period detection (None, "",
    None when not periodic); cycle: the last ``period`` section points (p, 6).
    """

    kind: str
    period: int | None = None
    how: str = ""
    residual: float | None = None
    cycle: tuple | None = None

    def to_dict(self) -> dict:
        return {"kind": self.kind, "period": self.period, "how": self.how,
                "residual": self.residual,
                "cycle": None if self.cycle is None else [list(r) for r in self.cycle]}


def _quarters(d: np.ndarray) -> np.ndarray:
    n = len(d) // 4
    return d[len(d) - 4 * n:].reshape(4, n).max(axis=1)


def _wrapped_diff(a, b) -> np.ndarray:
    """a - b with the angle components in [-π, π) (the signed form of ``state_distance``)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., :3] = np.remainder(d[..., :3] + math.pi, 2 * math.pi) - math.pi
    return d


def linear_fixed_point(points: np.ndarray,
                       settings: ClassifySettings = ClassifySettings()) -> FixedPoint | None:
    """Fixed point of the return map fitted to iterates ``points`` (J, 6), chronological.

    Fits the affine map u_{j+1} = A u_j + b (least squares, coordinates
    relative to the last point, angles modulo 2π) and accepts it when it
    explains every step to ``fit_tol`` of the step size, its multipliers
    (eigenvalues of A) are inside ``max_multiplier`` and the fixed point
    u* = (I - A)^-1 b lies within ``linear_radius`` of the last point.
    Returns a :class:`FixedPoint` or ``None``; the bound is fit residual /
    (1 - |multiplier|max), the distance a contraction at that rate can still
    carry the estimate.
    """
    y = np.asarray(points, float)
    u = _wrapped_diff(y, y[-1])
    X = np.hstack([u[:-1], np.ones((len(u) - 1, 1))])
    Y = u[1:]
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    r = np.abs(X @ coef - Y).max()
    step = np.abs(Y - u[:-1]).max()
    if not step > 0 or r > settings.fit_tol * step:
        return None
    A, b = coef[:6].T, coef[6]
    mult = np.linalg.eigvals(A)
    rho = float(np.abs(mult).max())
    if rho >= settings.max_multiplier:
        return None
    try:
        ustar = np.linalg.solve(np.eye(6) - A, b)
    except np.linalg.LinAlgError:
        return None
    if np.abs(ustar).max() > settings.linear_radius:
        return None
    return FixedPoint(y[-1] + ustar, float(r / (1.0 - rho)), mult)


def detect_period(section: np.ndarray, settings: ClassifySettings = ClassifySettings()) -> PeriodFit:
    """The smallest period p of the section's tail: ``(p, how, residual, cycle)``, or
    ``(None, "", inf, None)``.

    section: shape (n, 6), chronological.  ``how`` is ``"converged"`` when the
    last ``repeats`` cycles repeat within ``tol`` (cycle: the last p points) or
    ``"extrapolated"`` when the p-th iterate map, linearised on the last
    ``fit_points`` iterates of each phase (:func:`linear_fixed_point`),
    contracts to a fixed point (cycle: those fixed points, p of them, the
    last one the phase of the last section point).  ``residual`` bounds the
    distance of the cycle from the true limit cycle.  The extrapolation
    recognises weakly stable orbits early (the blue orbit at q1 = 0.7885
    spirals in by 0.7 % per period); the smallest p is taken, so such a
    spiral is period 1 even though its 5-period returns come closer.
    """
    sec = np.asarray(section, float)
    n = len(sec)
    s = settings
    J = max(14, s.fit_points)
    for p in range(1, s.max_period + 1):
        m = max(s.repeats * p, 6)
        if n < m + p:
            break
        d = state_distance(sec[n - m:], sec[n - m - p:n - p])
        if d.max() < s.tol:
            return PeriodFit(p, "converged", float(d[-p:].max()), sec[-p:].copy())
        Jp = min(J, (n - p + 1) // p)  # iterates per phase: fit_points, at least 14
        if Jp < 14:
            continue
        cyc, res = [], 0.0
        for r in range(p - 1, -1, -1):  # phases, oldest first; r = 0 is the last point
            idx = np.arange(n - 1 - r - (Jp - 1) * p, n - r, p)
            fit = linear_fixed_point(sec[idx], s)
            if fit is None or fit.bound > s.max_residual:
                break
            cyc.append(fit.state)
            res = max(res, fit.bound)
        else:
            return PeriodFit(p, "extrapolated", res, np.array(cyc))
    return PeriodFit(None, "", math.inf, None)


def settled_nonperiodic(section: np.ndarray,
                        settings: ClassifySettings = ClassifySettings()) -> bool:
    """True when the tail shows no sign of converging to a cycle of any period <= max_period.

    For every p, the distances |x_k - x_{k-p}| over the last ``window`` periods
    do not trend down (quarter maxima falling, the last below half the first
    and below 0.2).  Used to stop a non-periodic basin cell early; a
    trajectory that looks like converging runs on (up to ``max_periods``).
    """
    sec = np.asarray(section, float)
    n = len(sec)
    W = max(8, settings.window)
    if n < W + settings.max_period:
        return False
    for p in range(1, settings.max_period + 1):
        d = state_distance(sec[n - W:], sec[n - W - p:n - p])
        q = _quarters(d)
        if np.all(q[1:] < q[:-1]) and q[-1] < 0.5 * q[0] and q[-1] < 0.2:
            return False
        if d[-W // 4:].max() < settings.loose_tol:
            return False
    return True


def kind_from_exponents(exponents, settings: ClassifySettings = ClassifySettings()) -> str:
    """The kind of a non-periodic attractor from its largest exponents (step 3 above).

    exponents: (λ1[, λ2]) in nats per unit time, or None / empty: 'non-periodic'.
    """
    if exponents is None or len(exponents) < 1 or exponents[0] is None:
        return "non-periodic"
    l1 = exponents[0]
    l2 = exponents[1] if len(exponents) > 1 and exponents[1] is not None else -math.inf
    return ("hyperchaotic" if l2 >= settings.chaos_eps else
            "chaotic" if l1 >= settings.chaos_eps else "quasi-periodic")


def classify_section(section: np.ndarray, exponents=None,
                     settings: ClassifySettings = ClassifySettings()) -> Classification:
    """The attractor a sampled section (n, 6) shows: periodic (:func:`detect_period`), else
    named from ``exponents`` (:func:`kind_from_exponents`)."""
    fit = detect_period(section, settings)
    if fit.period is not None:
        return Classification("periodic", fit.period, fit.how, fit.residual, states(fit.cycle))
    return Classification(kind_from_exponents(exponents, settings))


def confirm_period(tail: np.ndarray, prev, settings: ClassifySettings):
    """:func:`detect_period` on ``tail``, confirmed when the check before (``prev``, the
    candidate this returned last time) found the same period and a cycle within both residuals
    plus ``match_tol`` (a passage near a saddle can look like convergence for a while):
    ``(candidate, confirmed, (p, how, residual, cycle))``."""
    p, how, resid, cyc = detect_period(tail, settings)
    cand = None if p is None else (p, cyc, resid)
    confirmed = (cand is not None and prev is not None and prev[0] == p
                 and cycle_distance(prev[1], cyc) < settings.match_tol + prev[2] + resid)
    return cand, confirmed, (p, how, resid, cyc)


def cycle_distance(a, b) -> float:
    """Distance of two periodic cycles (p, 6) of equal length, minimised over cyclic shifts."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return min(float(state_distance(a, np.roll(b, k, axis=0)).max()) for k in range(len(b)))


def set_distance(a, b) -> float:
    """Symmetric max-min distance of two section point sets (n, 6), (m, 6); inf if one is empty."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not len(a) or not len(b):
        return math.inf
    D = state_distance(a[:, None, :], b[None, :, :])
    return float(max(D.min(axis=1).max(), D.min(axis=0).max()))


def same_attractor(a, b, match_tol: float) -> bool:
    """Whether two classified solutions (:class:`BasinCell`, :class:`Attractor` or anything with
    ``kind``, ``period``, ``impacts_per_period`` and ``cycle``) are one attractor, by the rule
    :func:`merge_attractors` groups by: periodic, with the same period, the same impacts per
    cycle and cycles within ``match_tol`` (up to a cyclic shift); or both non-periodic and
    likewise impact-free or impacting with impact rates within 20 % + 0.05 per period."""
    if (a.kind == "periodic") != (b.kind == "periodic"):
        return False
    r, s = float(a.impacts_per_period), float(b.impacts_per_period)
    if a.kind != "periodic":
        return (r > 0) == (s > 0) and abs(r - s) <= 0.2 * max(r, s) + 0.05
    return (a.period == b.period and round(r * a.period) == round(s * b.period)
            and cycle_distance(a.cycle, b.cycle) < match_tol)


def merge_attractors(cells: list[BasinCell], settings: ClassifySettings = ClassifySettings()
                     ) -> tuple[list[int], list[AttractorGroup]]:
    """Group classified cells into attractors; returns ``(ids, groups)``.

    cells: :class:`BasinCell` records in grid order; ids[i] is the attractor
    id of cell i (or :data:`INFEASIBLE` / :data:`FAILED`).  Periodic cells
    join an attractor with the same period, the same impacts per cycle and a
    cycle within ``match_tol`` (up to a cyclic shift); non-periodic cells join
    one that is likewise impact-free or impacting with an impact rate within
    20 % + 0.05 per period.  Attractors are numbered by first appearance in
    grid order (deterministic whatever the order in which cells finished) and
    described by their first cell.
    """
    examples: list[BasinCell] = []
    counts: list[int] = []
    first: list[int] = []
    ids = []
    for i, c in enumerate(cells):
        if c.kind == "failed":
            ids.append(FAILED)
            continue
        if not c.feasible:
            ids.append(INFEASIBLE)
            continue
        ipp = float(c.impacts_per_period)
        found = next((k for k, a in enumerate(examples) if same_attractor(
            a, c, settings.match_tol + (a.residual or 0.0) + (c.residual or 0.0))), None)
        if found is None:
            found = len(examples)
            examples.append(dataclasses.replace(c, impacts_per_period=ipp))
            counts.append(0)
            first.append(i)
        counts[found] += 1
        ids.append(found)
    groups = [AttractorGroup(id=k, kind=c.kind, period=c.period,
                             impacts_per_period=c.impacts_per_period, cycle=c.cycle,
                             residual=c.residual, cells=counts[k], example_cell=first[k],
                             x_final=c.x_final)
              for k, c in enumerate(examples)]
    return ids, groups
