"""Exudyn's model probes for ``mbxval crosscheck`` (:class:`~mbxval.engines.protocol.ModelProbe`).

Two probes, one per formulation of the chain (:mod:`.build`), each evaluated by Exudyn in its
own terms (physical time τ = t / α1, SI units) through the engines' steppers and only then
mapped to the reference's non-dimensional absolute-angle terms
(:data:`~mbxval.engines.protocol.PROBE_QUANTITIES`; θ = T ψ with T = ``RELATIVE_INV``,
M_ψ = Tᵀ M_θ T, Q_ψ = Tᵀ Q_θ, scales of Eq. 12-17):

* :class:`TreeProbe` -- the ``ObjectKinematicTree`` of exudyn-minimal (and exudyn-penalty
  without its wall): ``mass_matrix`` Tᵀ ComputeMassMatrix T / B1 (Eq. 4);
  ``generalized_forces`` Tᵀ ComputeODE2RHS / M1 (F - B ψ̇² - C ψ̇ - D, Eq. 2-8: gravity,
  the jointDControl dampers and the symbolic forcing load are Exudyn's); ``points`` and
  ``point_jacobians`` from the markers at O2, O3, O4 (GetMarkerOutput, ComputeItem
  PositionJacobian) / l1; ``gaps``, ``gap_gradients``, ``gap_rates`` as the engine reads them
  for its events; ``impact`` the engine's minimal-coordinate impact map (Exudyn's mass
  matrix and marker Jacobian, Eq. 20-23).
* :class:`RedundantProbe` -- ``ObjectRigidBody2D`` + ``ObjectJointRevolute2D`` of
  exudyn-redundant: ``accelerations`` from the KKT system of ComputeMassMatrix,
  ComputeODE2RHS and ComputeJacobianAE (ψ̈ = φ̈ / α1², Eq. 2); ``impact`` the redundant
  impact map (KKT with the contact normal, Eq. 20-23).

Nothing here evaluates the reference model.
"""
from __future__ import annotations

import exudyn as exu
import numpy as np

from mbxval.reference.params import PhysicalParams, scaling

from .build import RELATIVE_INV, build_redundant, build_tree
from .redundant import RedundantStepper
from .steppers import TreeStepper

__all__ = ["TreeProbe", "RedundantProbe", "probes"]

_POS = exu.OutputVariableType.Position
_JAC = exu.ComputeItemType.PositionJacobian
#: the steppers' lattice step (non-dimensional); a probe takes no step, any value will do
_STEP = 2.0 * np.pi / 1000


def _constraint(label: str, constraint) -> int:
    if constraint not in (1, 2, 3):
        raise ValueError(f"{label} probe: constraint must be 1, 2 or 3, got {constraint!r}")
    return int(constraint) - 1


class TreeProbe:
    """The minimal-coordinate ``ObjectKinematicTree`` of ``physical`` in the reference's terms."""

    label = "exudyn KinematicTree"
    quantities = ("mass_matrix", "generalized_forces", "points", "point_jacobians", "gaps",
                  "gap_gradients", "gap_rates", "impact")
    #: the Exudyn computation behind each quantity (for the check's name)
    methods = {"mass_matrix": "ComputeMassMatrix", "generalized_forces": "ComputeODE2RHS",
               "points": "marker positions", "point_jacobians": "marker PositionJacobian",
               "gaps": "marker positions", "gap_gradients": "marker PositionJacobian y rows",
               "gap_rates": "marker velocities",
               "impact": "minimal-coordinate map with Exudyn's M and marker Jacobian"}

    def __init__(self, physical: PhysicalParams):
        self.scaling = sc = scaling(physical)
        self.restitution = physical.restitution
        self.model = build_tree(physical)
        self.stepper = TreeStepper(self.model, sc, _STEP, "rk4", engine="exudyn-minimal")

    def evaluate(self, quantity: str, x, t: float, constraint: int = 1) -> np.ndarray:
        s, sc, T = self.stepper, self.scaling, RELATIVE_INV
        s.set_state(np.asarray(x, float), float(t))
        if quantity == "mass_matrix":
            return T.T @ s.mass_matrix() @ T / sc.B1
        if quantity == "generalized_forces":
            return T.T @ s.mass_and_rhs()[1] / sc.M1
        if quantity == "points":
            return np.array([s.mbs.GetMarkerOutput(m, _POS)[:2] for m in self.model.points]) / sc.l1
        if quantity == "point_jacobians":
            return np.array([np.array(s.mbs.ComputeItem(m, _JAC))[:2, :3] @ T
                             for m in self.model.points]) / sc.l1
        if quantity == "gaps":
            return s.gap_values()
        if quantity == "gap_gradients":
            return np.array([s.normal(i) @ T for i in range(3)]) / sc.l1
        if quantity == "gap_rates":
            return s.gap_rates()
        if quantity == "impact":
            s.apply_impact(_constraint(self.label, constraint), self.restitution)
            return s.state()[3:]
        raise ValueError(f"{self.label} probe: quantity {quantity!r}: not offered "
                         f"(offered: {', '.join(self.quantities)})")


class RedundantProbe:
    """The redundant-coordinate chain (RigidBody2D + Revolute2D) of ``physical`` in the reference's terms."""

    label = "exudyn redundant"
    quantities = ("accelerations", "impact")
    methods = {"accelerations": "RigidBody2D + Revolute2D KKT", "impact": "redundant KKT map"}
    #: relative tolerances of the crosscheck: these solve a 15x15 (accelerations) or 16x16
    #: (impact) KKT system in centre-of-mass coordinates instead of a 3x3 one, so ten times the
    #: default round-off bound (measured 1.3e-14 and 5e-15; the impact map was off by up to
    #: 3.4e-9 near a vanishing contact normal before it projected the normal off the joint
    #: reactions, see RedundantStepper.apply_impact)
    tolerances = {"accelerations": 1e-11, "impact": 1e-11}

    def __init__(self, physical: PhysicalParams):
        self.scaling = sc = scaling(physical)
        self.restitution = physical.restitution
        self.model = build_redundant(physical, wall_joints=False)
        self.stepper = RedundantStepper(self.model, sc, _STEP, engine="exudyn-redundant")

    def evaluate(self, quantity: str, x, t: float, constraint: int = 1) -> np.ndarray:
        s = self.stepper
        s.set_state(np.asarray(x, float), float(t))
        if quantity == "accelerations":
            qdd = s.accelerations()[0]
            return qdd[self.model.ltg[:, 2]] / self.scaling.alpha1**2
        if quantity == "impact":
            s.apply_impact(_constraint(self.label, constraint), self.restitution)
            return s.state()[3:]
        raise ValueError(f"{self.label} probe: quantity {quantity!r}: not offered "
                         f"(offered: {', '.join(self.quantities)})")


def probes(physical: PhysicalParams) -> list:
    """The Exudyn model probes of ``physical``: the kinematic tree and the redundant chain."""
    return [TreeProbe(physical), RedundantProbe(physical)]
