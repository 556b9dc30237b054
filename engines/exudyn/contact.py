"""The contact rules of CONTACT_RULE.md on a :class:`Stepper` (the interface the event loop of
:mod:`.events` drives every Exudyn engine through): which touching points take part in an
impact (rule 1) and which resting points the wall holds (rule 2).

Both are small complementarity problems over at most three constraints, solved here by
enumerating the subsets of the candidate points, largest first, with the engine's own linear
algebra (the stepper's :meth:`percussion` and :meth:`gap_accelerations`: Exudyn's mass matrix,
right-hand side, marker Jacobians and point accelerations):

* **impact** (Eq. 20-23 on the active set): at an instant where the points T touch the wall
  and at least one approaches, the active set A ⊆ T and percussions Λ_A with

      M Δq' = J_Aᵀ Λ_A,   J_A q'⁺ = -E J_A q'⁻,   Λ_A >= 0,   J_k q'⁺ >= 0 for k in T \\ A

  (E = diag(e_k): the wall's e, 0 for a held point and for one that sticks by the v_stick
  rule).  For one point this is Eq. 22-23; two points hit at the same instant are one impact
  with |A| = 2.
* **held set** (the LCP of resting contact): of the touching points at rest R, the set H ⊆ R
  with

      M q'' = f + J_Hᵀ N_H,   J_H q'' = -J_H' q',   N_H >= 0,   ḧ_k >= 0 for k in R \\ H,

  unique because the Delassus matrix J M⁻¹ Jᵀ is positive definite.

Tolerances are round-off scales: a multiplier counts as non-negative above -1e-12 of the
largest one, a rate or an acceleration above -1e-12 (1 + scale).
"""
from __future__ import annotations

from itertools import combinations

import numpy as np

__all__ = ["Stepper", "impact_active_set", "held_set", "subsets"]


def subsets(points):
    """The subsets of ``points``, largest first (then in lexicographic order)."""
    points = tuple(sorted(points))
    for size in range(len(points), -1, -1):
        yield from combinations(points, size)


def _nonnegative(values, scale: float) -> bool:
    values = np.asarray(values, float)
    return bool(np.all(values >= -1e-12 * max(1.0, scale)))


def impact_active_set(stepper, touching, restitution: dict):
    """Rule 1 at the current state: (A, q'⁺, Λ_A, post-impact gap rates (3,)).

    touching: the points T (0-based) on the wall; restitution: e_k for each k in T.
    Returns None when no subset satisfies the conditions (cannot happen for e in [0, 1]
    with independent normals, but a degenerate geometry must not pass silently).
    """
    touching = tuple(sorted(touching))
    rates_minus = stepper.gap_rates()
    scale = float(np.max(np.abs(rates_minus))) if len(rates_minus) else 1.0
    for A in subsets(touching):
        if not A:
            continue
        vp, lam, rates = stepper.percussion(A, [restitution[k] for k in A])
        rest = [k for k in touching if k not in A]
        if _nonnegative(lam, float(np.max(np.abs(lam)))) and _nonnegative(rates[rest], scale):
            return A, vp, lam, rates
    return None


def held_set(stepper, resting):
    """Rule 2 at the current state: (H, N_H, ḧ (3,)) over the resting points R (0-based).

    Returns None when no subset satisfies the conditions (a degenerate geometry)."""
    resting = tuple(sorted(resting))
    for H in subsets(resting):
        lam, hdd = stepper.gap_accelerations(H)
        rest = [k for k in resting if k not in H]
        scale = float(np.max(np.abs(hdd)))
        if _nonnegative(lam, float(np.max(np.abs(lam))) if len(lam) else 1.0) and _nonnegative(hdd[rest], scale):
            return H, lam, hdd
    return None


class Stepper:
    """The solver interface the driver uses; all quantities non-dimensional.

    Attributes:
        h: lattice step (the driver asks :meth:`advance` for at most one lattice step).
        hs: the solver's step while points are held (h or a fraction of it: a call of
            :meth:`advance` then takes steps hs and a last partial one).
        held: the held points (0-based, sorted tuple); can_hold: whether :meth:`hold` works.
        stats: counters the engine adds to the result.
        can_record: whether :meth:`record` can advance the current state in a chunk of
            lattice steps recorded by Exudyn (:mod:`.chunks`; False: step by step only);
            recorders: the :class:`~.chunks.Recorders` it records with; chunk_margin: a
            recorded gap below it (units of l1) is looked at step by step.
    """

    h: float
    hs: float
    held: tuple = ()
    can_hold: bool = False
    can_record: bool = False
    recorders = None
    chunk_margin: float = 0.0

    def set_state(self, x: np.ndarray, t: float) -> None:
        """Restart the solver at state x (shape (6,)) and time t, nothing held."""
        raise NotImplementedError

    def state(self) -> np.ndarray:
        """Current x = (ψ, dψ/dt), shape (6,)."""
        raise NotImplementedError

    def snapshot(self):
        """Everything needed to redo a step from here (the held set included)."""
        raise NotImplementedError

    def restore(self, snap) -> None:
        raise NotImplementedError

    def advance(self, t: float) -> None:
        """Integrate from the current time to t."""
        raise NotImplementedError

    def gap_values(self) -> np.ndarray:
        """Gaps h_i (Eq. 36) at O2, O3, O4, shape (3,), in units of l1."""
        raise NotImplementedError

    def gap_value(self, i: int) -> float:
        """h_i alone (what a root search on one gap evaluates)."""
        return float(self.gap_values()[i])

    def gap_rates(self) -> np.ndarray:
        """dh_i/dt, shape (3,)."""
        raise NotImplementedError

    def gap_rate(self, i: int) -> float:
        """dh_i/dt alone."""
        return float(self.gap_rates()[i])

    # -- chunks (only if can_record) ---------------------------------------------------
    def record(self, times):
        """Advance from the lattice node ``times[0]`` (the current time) through the nodes
        ``times[1:]`` in one solver call, recording every step: a :class:`~.chunks.Record`."""
        raise NotImplementedError

    def restore_row(self, rec, j: int) -> None:
        """Put the solver at row j of the chunk ``rec`` (the state recorded there)."""
        raise NotImplementedError

    def after_chunk(self, quiet: bool) -> None:
        """Called with the solver at the row a chunk ends on (``quiet``: every step of the
        chunk was kept; otherwise the step-by-step path takes the next step)."""

    def apply_impact(self, i: int, e: float) -> None:
        """Generalised Newton rule (Eq. 20-23) on gap i (0-based) at the current state."""
        raise NotImplementedError

    def free_gap_acceleration(self, i: int) -> float:
        """d²h_i/dt² of the motion with the held points held, at the current state."""
        raise NotImplementedError

    def hold(self, H) -> None:
        """Hold the points H on the wall from the current state (empty: free motion)."""
        raise NotImplementedError

    def contact_forces(self) -> np.ndarray:
        """The held points' normal forces (3,) from the engine (0 for free points)."""
        raise NotImplementedError

    def gap_accelerations(self, H=None):
        """(N_H, ḧ (3,)) at the current state with the points H held."""
        raise NotImplementedError

    def percussion(self, A, e):
        """(q'⁺, Λ_A, gap rates after) of Eq. 20-23 on the set A, not applied."""
        raise NotImplementedError

    def set_velocity(self, v) -> None:
        """Set the engine's coordinate rates (as returned by :meth:`percussion`)."""
        raise NotImplementedError
