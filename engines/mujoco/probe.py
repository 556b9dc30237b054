"""MuJoCo's model of the chain at a state, in the reference's terms (``mbxval crosscheck``).

Everything is MuJoCo's computation on the MJCF of :mod:`.build` (``mj_forward`` at the
state; contacts disabled so that any state is allowed), mapped to non-dimensional
absolute angles with θ = RELATIVE ψ, dθ/dτ = α1 RELATIVE ψ̇, τ = t/α1 (Eq. 16-17):

* ``mass_matrix``: M_ψ = RELATIVEᵀ M_θ RELATIVE / B1 (M_θ from ``mj_fullM``; Eq. 4);
* ``bias_forces``: RELATIVEᵀ ``qfrc_bias`` / M1 (Coriolis, centrifugal and gravity:
  B ψ̇² + D of Eq. 5, 7); ``gravity``: the same at ψ̇ = 0 (D); ``velocity_terms``: their
  difference (B ψ̇²);
* ``generalized_forces``: RELATIVEᵀ (``qfrc_passive`` + ``qfrc_actuator`` - ``qfrc_bias``) / M1
  with the forcing callback of :mod:`.forcing` at τ (F - B ψ̇² - C ψ̇ - D of Eq. 2-8);
* ``accelerations``: ψ̈ = ABSOLUTE ``qacc`` / α1² (Eq. 2);
* ``points``: the sites O2, O3, O4 (``site_xpos``) / l1; ``point_jacobians``: ``mj_jacSite``
  RELATIVE / l1 (∂(x, y)/∂ψ); ``gaps``: (y + h)/l1 (Eq. 36); ``gap_gradients``: the y rows
  of the point Jacobians (Eq. 34); ``gap_rates``: the ``framelinvel`` sensors' y / (l1 α1).
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import ABSOLUTE, RELATIVE
from mbxval.reference.params import PhysicalParams, scaling

from .build import MuJoCoChain
from .forcing import ForcingError, installed, native_callback

__all__ = ["MuJoCoProbe", "probes", "QUANTITIES"]

QUANTITIES = ("mass_matrix", "bias_forces", "gravity", "velocity_terms", "generalized_forces", "accelerations",
              "points", "point_jacobians", "gaps", "gap_gradients", "gap_rates")


class MuJoCoProbe:
    """A :class:`~mbxval.engines.protocol.ModelProbe` on MuJoCo's MJCF chain."""

    quantities = QUANTITIES

    def __init__(self, physical: PhysicalParams, label: str = "mujoco"):
        self.label = label
        self.physical = physical
        self.sc = scaling(physical)
        self.alpha = self.sc.alpha1
        # a wall-less copy: the contact geoms are not needed and the gaps take h from the parameters
        self.chain = MuJoCoChain(physical.replace(wall_depth=math.inf), timestep=1e-3)
        try:
            native_callback()
            self.forcing = "native"
        except ForcingError:
            self.forcing = "python"

    def _at(self, x, t, *, zero_rates=False):
        x = np.asarray(x, float)
        q = RELATIVE @ x[:3]
        v = np.zeros(3) if zero_rates else self.alpha * (RELATIVE @ x[3:])
        with installed(self.forcing):
            self.chain.set_state(q, v, float(t) / self.alpha)
        return self.chain.data

    def evaluate(self, quantity: str, x, t: float = 0.0, constraint: int = 1) -> np.ndarray:
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity {quantity!r}: the mujoco probe offers {', '.join(QUANTITIES)}")
        sc, ch = self.sc, self.chain
        if quantity == "gravity":
            d = self._at(x, t, zero_rates=True)
            return RELATIVE.T @ np.array(d.qfrc_bias) / sc.M1
        if quantity == "velocity_terms":
            return self.evaluate("bias_forces", x, t) - self.evaluate("gravity", x, t)
        d = self._at(x, t)
        if quantity == "mass_matrix":
            return RELATIVE.T @ ch.mass_matrix() @ RELATIVE / sc.B1
        if quantity == "bias_forces":
            return RELATIVE.T @ np.array(d.qfrc_bias) / sc.M1
        if quantity == "generalized_forces":
            return RELATIVE.T @ (np.array(d.qfrc_passive) + np.array(d.qfrc_actuator) - np.array(d.qfrc_bias)) / sc.M1
        if quantity == "accelerations":
            return ABSOLUTE @ np.array(d.qacc) / self.alpha**2
        jac = ch.point_jacobians()[:, :2, :] @ RELATIVE / sc.l1  # (3, 2, 3)
        if quantity == "points":
            return ch.point_positions()[:, :2] / sc.l1
        if quantity == "point_jacobians":
            return jac
        if quantity == "gaps":
            return (ch.point_heights() + self.physical.wall_depth) / sc.l1
        if quantity == "gap_gradients":
            return jac[:, 1, :]
        return ch.point_rates() / (sc.l1 * self.alpha)  # gap_rates


def probes(physical: PhysicalParams) -> list[MuJoCoProbe]:
    """The MuJoCo model probes for ``physical`` (one: the MJCF chain)."""
    return [MuJoCoProbe(physical)]
