"""PyBullet's model of the chain at a state, in the reference's terms (``mbxval crosscheck``).

Everything is PyBullet's computation on the URDF chain of :mod:`.build`, mapped to
non-dimensional absolute angles with θ = RELATIVE ψ, dθ/dτ = α1 RELATIVE ψ̇, τ = t/α1
(Eq. 16-17; R = RELATIVE):

* ``mass_matrix``: Rᵀ ``calculateMassMatrix`` R / B1 (Eq. 4);
* ``bias_forces``: Rᵀ ``calculateInverseDynamics``(q, v, 0) / M1 (Coriolis, centrifugal and
  gravity: B ψ̇² + D of Eq. 5, 7); ``gravity``: the same at v = 0 (D); ``velocity_terms``: their
  difference (B ψ̇²);
* ``accelerations``: one PyBullet step of the engine's own kind (``stepSimulation`` on a
  wall-less copy of the chain, joint damping and the forcing torque q̄1 cos(ω̄1 τ) applied as
  the engine applies them): semi-implicit Euler updates the velocity first, v' = v + Δ θ̈(q, v),
  so θ̈ = (v' - v)/Δ; Δ = :data:`PROBE_STEP` s keeps the rounding of v' - v at ~eps |v| / Δ;
  ψ̈ = ABSOLUTE θ̈ / α1² (Eq. 2);
* ``generalized_forces``: Rᵀ M_θ θ̈ / M1 with both from PyBullet (F - B ψ̇² - C ψ̇ - D = M ψ̈, Eq. 2-8);
* ``points``: O2, O3, O4 from the links' states (``getLinkState``: the centre-of-mass frame) / l1;
  ``point_jacobians``: the x-y rows of ``calculateJacobian`` R / l1; ``gap_gradients``: their
  y rows (Eq. 34); ``gap_rates``: the y velocity of the points from the links' velocities
  (``getLinkState(computeLinkVelocity)``: v_com + ω × (p - p_com)) / (l1 α1);
* ``gaps``: PyBullet's collision query, the sphere-plane signed distance of each point
  (``getClosestPoints``; the wall is offset by the spheres' radius) / l1 (Eq. 36).

Nothing here evaluates the reference model.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.params import PhysicalParams, scaling

from .build import PyBulletChain

__all__ = ["PyBulletProbe", "probes", "QUANTITIES", "PROBE_STEP"]

QUANTITIES = ("mass_matrix", "bias_forces", "gravity", "velocity_terms", "generalized_forces", "accelerations",
              "points", "point_jacobians", "gaps", "gap_gradients", "gap_rates")
#: the probe's step for the accelerations [s] (see the module docstring)
PROBE_STEP = 1.0


class PyBulletProbe:
    """A :class:`~mbxval.engines.protocol.ModelProbe` on PyBullet's URDF chain."""

    label = "pybullet: URDF chain"
    methods = {"mass_matrix": "calculateMassMatrix", "bias_forces": "calculateInverseDynamics",
               "gravity": "calculateInverseDynamics at v = 0", "velocity_terms": "calculateInverseDynamics difference",
               "accelerations": "one stepSimulation", "generalized_forces": "calculateMassMatrix x one step",
               "points": "getLinkState", "point_jacobians": "calculateJacobian", "gaps": "getClosestPoints",
               "gap_gradients": "calculateJacobian y rows", "gap_rates": "getLinkState velocities"}

    def __init__(self, physical: PhysicalParams):
        self.physical = ph = physical
        sc = scaling(ph)
        self.B1, self.M1, self.alpha, self.l1 = sc.B1, sc.M1, sc.alpha1, sc.l1
        self.dynamics = PyBulletChain(ph.replace(wall_depth=math.inf), time_step=PROBE_STEP)
        self.quantities = QUANTITIES
        self.wall = None
        if math.isfinite(ph.wall_depth):
            self.wall = PyBulletChain(ph, time_step=1e-3)
        else:
            self.quantities = tuple(q for q in QUANTITIES if q != "gaps")

    def close(self):
        self.dynamics.close()
        if self.wall is not None:
            self.wall.close()

    def _joint(self, x):
        x = np.asarray(x, float)
        return RELATIVE @ x[:3], self.alpha * (RELATIVE @ x[3:])

    def _acceleration(self, q, v, t) -> np.ndarray:
        """θ̈ [rad/s²] from one PyBullet step (see the module docstring)."""
        ch, ph = self.dynamics, self.physical
        ch.set_state(q, v)
        ch.step(ph.forcing_amplitude * math.cos(ph.forcing_frequency * t / self.alpha))
        return (ch.state()[3:] - v) / PROBE_STEP

    def evaluate(self, quantity: str, x, t: float = 0.0, constraint: int = 1) -> np.ndarray:
        if quantity not in self.quantities:
            raise ValueError(f"quantity {quantity!r}: the pybullet probe offers {', '.join(self.quantities)}")
        q, v = self._joint(x)
        ch, R = self.dynamics, RELATIVE
        if quantity == "mass_matrix":
            return R.T @ ch.mass_matrix(q) @ R / self.B1
        if quantity == "bias_forces":
            return R.T @ ch.inverse_dynamics(q, v, np.zeros(3)) / self.M1
        if quantity == "gravity":
            return R.T @ ch.inverse_dynamics(q, np.zeros(3), np.zeros(3)) / self.M1
        if quantity == "velocity_terms":
            return R.T @ (ch.inverse_dynamics(q, v, np.zeros(3)) - ch.inverse_dynamics(q, np.zeros(3), np.zeros(3))) / self.M1
        if quantity == "accelerations":
            return ABSOLUTE @ self._acceleration(q, v, t) / self.alpha**2
        if quantity == "generalized_forces":
            return R.T @ ch.mass_matrix(q) @ self._acceleration(q, v, t) / self.M1
        if quantity in ("point_jacobians", "gap_gradients"):
            J = ch.point_jacobians(q)[:, :2, :] @ R / self.l1  # (3, 2, 3)
            return J if quantity == "point_jacobians" else J[:, 1, :]
        if quantity == "gaps":
            w = self.wall
            w.set_state(q, v)
            return w.gaps() / self.l1
        ch.set_state(q, v)
        if quantity == "points":
            return ch.point_positions()[:, :2] / self.l1
        return ch.point_velocities()[:, 1] / (self.l1 * self.alpha)  # gap_rates


def probes(physical: PhysicalParams) -> list[PyBulletProbe]:
    """The PyBullet model probes for ``physical`` (one: the URDF chain both engines build)."""
    return [PyBulletProbe(physical)]
