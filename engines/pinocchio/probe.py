"""Pinocchio's model probe for ``mbxval crosscheck`` (:class:`~mbxval.engines.protocol.ModelProbe`).

Everything is computed by Pinocchio on a :class:`~.chain.PinocchioChain` built from the
physical parameters, in its own terms (relative joint angles θ = T ψ, T = :data:`~.chain.T_REL`,
physical time τ = t / α1, SI units), and only then mapped to the reference's non-dimensional
absolute-angle terms (:data:`~mbxval.engines.protocol.PROBE_QUANTITIES`) with the scales of
Eq. 12-17 (B1, M1, α1, l1):

* ``mass_matrix``            Tᵀ CRBA(q) T / B1                       (M of Eq. 4)
* ``velocity_terms``         Tᵀ (RNEA(q, v, 0) - g(q)) / M1           (B ψ̇² of Eq. 5)
* ``gravity``                Tᵀ g(q) / M1                            (D of Eq. 7)
* ``accelerations``          T⁻¹ ABA(q, v, u) / α1²                   (ψ̈ of Eq. 2; dampers and
                                                                       forcing as joint torques u)
* ``acceleration_jacobian``  T⁻¹ [∂θ''/∂θ T / α1², ∂θ''/∂θ' T / α1]  (computeABADerivatives, Eq. 27)
* ``points``, ``point_jacobians``  frame placements / l1, LOCAL_WORLD_ALIGNED Jacobians T / l1
* ``gaps``, ``gap_gradients``, ``gap_rates``  (y + h) / l1, y rows of J T / l1, v_y / (α1 l1)
* ``impact``                 T⁻¹ impulseDynamics(q, v, J_n, e) / α1   (Eq. 20-23)

(α1² = M1 / B1, so a torque over B1 α1² is one over M1.)  Nothing here evaluates the
reference model.
"""
from __future__ import annotations

import numpy as np

from mbxval.reference.params import PhysicalParams, scaling

from .chain import T_ABS, T_REL, PinocchioChain, pin

__all__ = ["PinocchioProbe", "probes"]


class PinocchioProbe:
    """The Pinocchio chain of ``physical`` evaluated in the reference's terms (see the module)."""

    label = "pinocchio"
    quantities = ("mass_matrix", "velocity_terms", "gravity", "accelerations", "acceleration_jacobian",
                  "points", "point_jacobians", "gaps", "gap_gradients", "gap_rates", "impact")
    #: the Pinocchio computation behind each quantity (for the check's name)
    methods = {"mass_matrix": "CRBA", "velocity_terms": "RNEA(q, v, 0) - g",
               "gravity": "computeGeneralizedGravity", "accelerations": "ABA",
               "acceleration_jacobian": "computeABADerivatives", "points": "frame placements",
               "point_jacobians": "frame Jacobians, LOCAL_WORLD_ALIGNED",
               "gaps": "frame placements", "gap_gradients": "frame Jacobian y rows",
               "gap_rates": "frame velocities", "impact": "impulseDynamics"}

    def __init__(self, physical: PhysicalParams):
        self.chain = PinocchioChain(physical)
        sc = scaling(physical)
        self.B1, self.M1, self.alpha, self.l1 = sc.B1, sc.M1, sc.alpha1, sc.l1
        self.wall = physical.wall_depth
        self.restitution = physical.restitution

    def evaluate(self, quantity: str, x, t: float, constraint: int = 1) -> np.ndarray:
        ch, T, Ti, a1, l1 = self.chain, T_REL, T_ABS, self.alpha, self.l1
        y = ch.to_internal(x)
        q, v, tau = y[:3], y[3:], float(t) / a1
        if quantity == "mass_matrix":
            return T.T @ ch.mass_matrix(q) @ T / self.B1
        if quantity == "velocity_terms":
            return T.T @ ch.velocity_terms(q, v) / self.M1
        if quantity == "gravity":
            return T.T @ ch.gravity_torque(q) / self.M1
        if quantity == "accelerations":
            return Ti @ ch.acceleration(tau, q, v) / a1**2
        if quantity == "acceleration_jacobian":
            dq, dv = ch.acceleration_derivatives(tau, q, v)
            return np.hstack((Ti @ dq @ T / a1**2, Ti @ dv @ T / a1))
        if quantity == "impact":
            if constraint not in (1, 2, 3):
                raise ValueError(f"pinocchio probe: constraint must be 1, 2 or 3, got {constraint!r}")
            v_plus, _ = ch.impulse(q, v, [constraint - 1], self.restitution)
            return Ti @ v_plus / a1
        pos, jac, vel = ch.kinematics(q, v)
        if quantity == "points":
            return pos[:, :2] / l1
        if quantity == "point_jacobians":
            return jac[:, :2, :] @ T / l1
        if quantity == "gaps":
            return (pos[:, 1] + self.wall) / l1
        if quantity == "gap_gradients":
            return jac[:, 1, :] @ T / l1
        if quantity == "gap_rates":
            return vel[:, 1] / (a1 * l1)
        raise ValueError(f"pinocchio probe: quantity {quantity!r}: not offered "
                         f"(offered: {', '.join(self.quantities)})")


def probes(physical: PhysicalParams) -> list[PinocchioProbe]:
    """The Pinocchio model probes of ``physical`` (one: the chain); ImportError without `pin`."""
    if pin is None:
        raise ImportError("pinocchio probe: the `pin` package (Pinocchio) is not installed", name="pinocchio")
    return [PinocchioProbe(physical)]
