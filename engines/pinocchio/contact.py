"""The Pinocchio engine's contact rule: which points the wall holds, and what an impact does.

Both are small complementarity problems over the (at most three) touching points,
solved by enumerating their subsets with Pinocchio's constrained dynamics -- the
rule every event-driven engine of mbxval implements (the project's CONTACT_RULE),
here in Pinocchio's own terms (joint coordinates θ, physical time τ, SI units):

* :func:`held_set` -- **resting contact** (the rattling rule, Zeno): over the
  touching points at rest R, the held set H ⊆ R with
  ``M θ'' = u - b + J_Hᵀ λ_H``, ``J_H θ'' = -J̇_H θ'`` (``pinocchio.forwardDynamics``
  with the rows of H, ABA for H = ∅), ``λ_H >= 0`` and ``ḧ_k >= 0`` for k in R \\ H.
  The Delassus matrix J M⁻¹ Jᵀ is positive definite, so exactly one subset meets the
  conditions (generically with a margin); the subset whose smallest condition value
  (λ and ḧ made non-dimensional) is largest is that one, and stays well defined
  when round-off puts a condition at -1e-16.
* :func:`newton_impact` -- **impact**, the generalised Newton rule on the active set
  (Eq. 20-23): over the touching points T that do not separate, the active set
  A ⊆ T and percussions Λ_A with ``M Δθ' = J_Aᵀ Λ_A``, ``J_A θ'⁺ = -E J_A θ'⁻``
  (``pinocchio.impulseDynamics`` with the rows of A; E = e on every row, or per row
  when the rattling rule gives a slow point e = 0), ``Λ_A >= 0``, and every point of
  T \\ A separating or at rest afterwards (``J_k θ'⁺ >= 0``).  Subsets are tried
  largest first; for one point this is Eq. 22-23 exactly.  Two subsets of the same
  size can both meet these (weak) conditions; the tie goes to the one that also
  meets, or comes closest to, Newton's law for the excluded points as well
  (``ḣ_k⁺ >= -e ḣ_k⁻``: the unique solution of the impact LCP).

Everything is compared in the reference's non-dimensional units (:class:`Units`:
forces of M1/l1, accelerations of l1 α1², rates of l1 α1, percussions of B1 α1/l1),
so one round-off tolerance serves all conditions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from mbxval.reference.params import scaling

from .chain import PinocchioChain

__all__ = ["Units", "HeldSet", "ImpactSolution", "held_set", "newton_impact", "subsets"]


@dataclass(frozen=True)
class Units:
    """Physical size of one non-dimensional unit (Eq. 12-17: t = α1 τ, lengths in l1).

    force: N per M1/l1 (the multiplier of h_i = 0, whose generalised force is λ ∇h_i);
    acceleration: m/s² per l1 α1² (d²h/dt²); rate: 1/s per unit of dh/dt, for the
    (dh/dτ)/l1 of :meth:`PinocchioChain.gaps` (α1); percussion: N s per B1 α1 / l1.
    """

    force: float
    acceleration: float
    rate: float
    percussion: float

    @classmethod
    def of(cls, chain: PinocchioChain) -> Units:
        s = scaling(chain.physical)
        a, l1 = s.alpha1, s.l1
        return cls(force=s.M1 / l1, acceleration=l1 * a * a, rate=a, percussion=s.B1 * a / l1)


@dataclass(frozen=True)
class HeldSet:
    """The resting-contact solution: rows H (sorted), λ_H (non-dimensional, (|H|,)),
    θ'' with H held (3,), the gap accelerations ḧ (non-dimensional, (3,)) and the margin
    (the smallest of the λ_H and the ḧ_k of R \\ H; >= 0 up to round-off)."""

    rows: tuple
    force: np.ndarray
    acceleration: np.ndarray
    gap_acceleration: np.ndarray
    margin: float


@dataclass(frozen=True)
class ImpactSolution:
    """The impact: active set A (sorted), θ'⁺ (3,), Λ_A (non-dimensional, (|A|,)), whether A
    meets the rule's conditions (``valid``) and its margin on Newton's law for T \\ A."""

    active: tuple
    v_plus: np.ndarray
    percussion: np.ndarray
    valid: bool
    margin: float


def subsets(points, *, largest_first: bool = True):
    """All subsets of ``points`` (tuples, in index order within a size), largest first."""
    pts = sorted(points)
    sizes = range(len(pts), -1, -1) if largest_first else range(len(pts) + 1)
    for n in sizes:
        yield from combinations(pts, n)


def held_set(chain: PinocchioChain, tau: float, q, v, resting, units: Units) -> HeldSet:
    """The held set H over the touching points at rest ``resting`` (0-based constraints).

    M θ'' = u - b + J_Hᵀ λ_H, J_H θ'' = -J̇_H θ' (``forwardDynamics``), λ_H >= 0,
    ḧ_k >= 0 for k in resting \\ H; found by enumerating the subsets of ``resting``.
    """
    best = None
    for rows in subsets(resting):
        a, lam = chain.constrained_acceleration(tau, q, v, rows)
        hdd = chain.gap_accelerations(q, v, a) / units.acceleration
        lam = np.asarray(lam, float) / units.force
        conds = list(lam) + [hdd[k] for k in resting if k not in rows]
        margin = min(conds) if conds else math.inf
        if best is None or margin > best.margin:
            best = HeldSet(rows=tuple(rows), force=lam, acceleration=np.asarray(a, float),
                           gap_acceleration=hdd, margin=float(margin))
    return best


def newton_impact(chain: PinocchioChain, q, v, touching, restitution: dict, units: Units,
                  rest_tol: float) -> ImpactSolution:
    """The generalised Newton rule on the active set (Eq. 20-23) over ``touching``.

    touching: the touching points that do not separate (0-based); restitution:
    {point: e_k}; rest_tol: the round-off bound (non-dimensional) on a rate or
    percussion that vanishes in exact arithmetic.  Returns the largest valid A
    (ties: the best margin on ḣ_k⁺ + e_k ḣ_k⁻ >= 0 for the excluded k); if no subset
    is valid (round-off beyond ``rest_tol``), the one closest to valid, marked invalid.
    """
    q, v = np.asarray(q, float), np.asarray(v, float)
    _, hd_minus, _ = chain.gaps(q, v)
    hd_minus = hd_minus / units.rate
    fallback = None
    for n in range(len(touching), 0, -1):
        found = None
        for rows in combinations(sorted(touching), n):
            vp, lam = chain.impulse(q, v, rows, [restitution[k] for k in rows])
            lam = np.asarray(lam, float) / units.percussion
            _, hd_plus, _ = chain.gaps(q, vp)
            hd_plus = hd_plus / units.rate
            out = [k for k in touching if k not in rows]
            weak = min(list(lam) + [hd_plus[k] for k in out])
            strong = min(list(lam) + [hd_plus[k] + restitution[k] * hd_minus[k] for k in out])
            sol = ImpactSolution(active=tuple(rows), v_plus=vp, percussion=lam,
                                 valid=weak >= -rest_tol, margin=float(strong))
            if sol.valid and (found is None or sol.margin > found.margin):
                found = sol
            if fallback is None or weak > fallback[0]:
                fallback = (weak, sol)
        if found is not None:
            return found
    sol = fallback[1]
    return ImpactSolution(active=sol.active, v_plus=sol.v_plus, percussion=sol.percussion,
                          valid=False, margin=sol.margin)
