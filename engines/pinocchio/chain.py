"""The triple pendulum as a Pinocchio kinematic tree (:class:`PinocchioChain`).

The chain is built from PHYSICAL parameters (SI units) in Pinocchio's own terms:
three revolute joints about z (relative angles θ1 = ψ1, θ2 = ψ2 - ψ1,
θ3 = ψ3 - ψ2), one spatial inertia per rod (mass m_i, centre of mass at e_i down
the rod, central inertia diag(J_xi, J_yi, J_zi)), gravity -g e_y, and
operational frames at O2, O3, O4.  Everything it computes comes from Pinocchio:

* ψ̈ of Eq. 2 in physical form from ``pinocchio.aba``, with the joint dampers
  and the forcing of rod 1 as joint torques u = -c̄ θ' + (q̄1 cos ω̄1 τ, 0, 0);
  its derivatives from ``computeABADerivatives``; M from ``crba``, the velocity
  terms from ``rnea``, gravity from ``computeGeneralizedGravity``;
* gaps h_i = (y(O_{i+1}) + h) / l1 (Eq. 36) from the frame placements, their
  normals from the y row of ``getFrameJacobian(..., LOCAL_WORLD_ALIGNED)``;
* impacts (Eq. 20-23) as a frictionless contact impulse M Δv = J_nᵀ Λ with
  Newton's rule J_n v⁺ = -e J_n v⁻ (``pinocchio.impulseDynamics``);
* persistent contact: gaps held at zero, M v' = u - b + J_nᵀ λ,
  J_n v' = -J̇_n v (``pinocchio.forwardDynamics``), and the gap accelerations
  J_n v' + J̇_n v of the others (what the complementarity rules of :mod:`.contact` test).

:meth:`PinocchioChain.to_internal` / :meth:`~PinocchioChain.to_external` are the
one place where the reference's state x = (ψ, dψ/dt) (non-dimensional time
t = α1 τ, Eq. 16-17) meets Pinocchio's y = (θ, dθ/dτ).
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.params import PhysicalParams, scaling
from mbxval.reference.results import EngineError

try:  # the engine modules must import (for `mbxval engines`) without the library
    import pinocchio as pin
except ImportError:  # pragma: no cover - exercised only without pinocchio
    pin = None

__all__ = ["PinocchioChain", "T_REL", "T_ABS", "TRANSVERSE_INERTIA", "require_pinocchio", "pin"]

#: θ = T_REL ψ (relative joint angles from absolute angles), constant, shape (3, 3)
T_REL = np.array([[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
#: ψ = T_ABS θ, the inverse of :data:`T_REL`
T_ABS = np.tril(np.ones((3, 3)))
#: (J_x, J_y) of each rod as multiples of J_z: a slender rod along its y axis has
#: J_x = J_z and a small axial moment.  Neither enters the planar motion.
TRANSVERSE_INERTIA = (1.0, 0.05)


def require_pinocchio():
    """Raise :class:`EngineError` if the `pin` package is missing."""
    if pin is None:
        raise EngineError("engine pinocchio: the `pin` package (Pinocchio) is not installed")


class PinocchioChain:
    """The three-rod chain as a Pinocchio model, plus the few quantities the engine needs.

    All inputs and outputs are physical and in Pinocchio's coordinates:
    q = θ (relative angles, shape (3,)), v = θ' = dθ/dτ (shape (3,)).

    Attributes:
        model, data: the Pinocchio model and its workspace.
        frames: frame ids of O2, O3, O4 (constraints 1, 2, 3 of Eq. 36).
        physical: the parameters it was built from.
        wall: wall depth h [m] below O1 (inf: no wall).
        alpha: α1 [1/s] of Eq. 16 (t = α1 τ).
    """

    def __init__(self, physical: PhysicalParams):
        require_pinocchio()
        ph = physical
        self.physical = ph
        self.alpha = scaling(ph).alpha1
        model = pin.Model()
        model.name = "triple_pendulum"
        model.gravity = pin.Motion(np.array([0.0, -ph.gravity, 0.0]), np.zeros(3))
        parent, offset, frames = 0, 0.0, []
        kx, ky = TRANSVERSE_INERTIA
        for i in range(3):
            joint = model.addJoint(parent, pin.JointModelRZ(),
                                   pin.SE3(np.eye(3), np.array([0.0, -offset, 0.0])), f"theta{i + 1}")
            Jz = ph.inertia[i]
            inertia = pin.Inertia(ph.mass[i], np.array([0.0, -ph.com[i], 0.0]),
                                  np.diag([kx * Jz, ky * Jz, Jz]))
            model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
            frames.append(model.addFrame(pin.Frame(
                f"O{i + 2}", joint, pin.SE3(np.eye(3), np.array([0.0, -ph.length[i], 0.0])),
                pin.FrameType.OP_FRAME)))
            parent, offset = joint, ph.length[i]
        self.model, self.data = model, model.createData()
        self.frames = tuple(frames)
        self.damping = np.array(ph.joint_damping, dtype=float)
        self.wall = ph.wall_depth
        self.l1 = ph.length[0]

    # -- coordinate maps (non-dimensional absolute <-> physical relative) -----
    def to_internal(self, x) -> np.ndarray:
        """x = (ψ, dψ/dt) (6,) -> y = (θ, dθ/dτ) (6,)."""
        x = np.asarray(x, float)
        return np.concatenate((T_REL @ x[:3], self.alpha * (T_REL @ x[3:])))

    def to_external(self, y) -> np.ndarray:
        """y = (θ, dθ/dτ) (..., 6) -> x = (ψ, dψ/dt) (..., 6)."""
        y = np.asarray(y, float)
        return np.concatenate((y[..., :3] @ T_ABS.T, (y[..., 3:] @ T_ABS.T) / self.alpha), axis=-1)

    # -- loads -------------------------------------------------------------
    def torque(self, tau: float, v: np.ndarray) -> np.ndarray:
        """Joint torques (3,): dampers -c̄_i θ'_i and the forcing q̄1 cos(ω̄1 τ) on joint 1."""
        u = -self.damping * v
        u[0] += self.physical.forcing_amplitude * math.cos(self.physical.forcing_frequency * tau)
        return u

    # -- dynamics ------------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix (CRBA), symmetrised from its upper triangle; (3, 3)."""
        M = np.array(pin.crba(self.model, self.data, np.asarray(q, float)))
        return np.triu(M) + np.triu(M, 1).T

    def gravity_torque(self, q) -> np.ndarray:
        """Generalised gravity g(q), shape (3,)."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)))

    def velocity_terms(self, q, v) -> np.ndarray:
        """Coriolis/centrifugal terms: RNEA with zero acceleration minus gravity, shape (3,)."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        return np.array(pin.rnea(self.model, self.data, q, v, np.zeros(3))) - self.gravity_torque(q)

    def acceleration(self, tau: float, q, v) -> np.ndarray:
        """θ'' from ABA with the damping and forcing torques, shape (3,)."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        return np.array(pin.aba(self.model, self.data, q, v, self.torque(tau, v)))

    def acceleration_derivatives(self, tau: float, q, v):
        """(∂θ''/∂θ, ∂θ''/∂θ') from ``computeABADerivatives``, the damping included; (3, 3) each."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        ddq_dq, ddq_dv, minv = pin.computeABADerivatives(self.model, self.data, q, v,
                                                         self.torque(tau, v))
        minv = np.triu(minv) + np.triu(minv, 1).T
        # the torque depends on v through the dampers: du/dv = -diag(c̄)
        return np.array(ddq_dq), np.array(ddq_dv) - minv * self.damping[None, :]

    # -- kinematics ----------------------------------------------------------
    def kinematics(self, q, v=None):
        """Positions (3, 3) of O2, O3, O4, their LOCAL_WORLD_ALIGNED Jacobians (3, 6, 3)
        and, with ``v``, their linear velocities (3, 3)."""
        q = np.asarray(q, float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pos = np.array([self.data.oMf[f].translation for f in self.frames])
        jac = np.array([pin.getFrameJacobian(self.model, self.data, f, pin.LOCAL_WORLD_ALIGNED)
                        for f in self.frames])
        if v is None:
            return pos, jac
        return pos, jac, jac[:, :3, :] @ np.asarray(v, float)

    def heights(self, q) -> np.ndarray:
        """Gaps h (3,) only, in units of l1 (forward kinematics of the frames, Eq. 36)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        oMf = self.data.oMf
        return np.array([(oMf[f].translation[1] + self.wall) / self.l1 for f in self.frames])

    def gaps(self, q, v):
        """Gaps h (3,) and rates dh/dτ (3,) in units of l1, normal rows J_n (3, 3) in m/rad.

        h_i = (y(O_{i+1}) + h_wall) / l1 (Eq. 36); J_n = y rows of the frame Jacobians.
        """
        pos, jac, vel = self.kinematics(q, v)
        return (pos[:, 1] + self.wall) / self.l1, vel[:, 1] / self.l1, jac[:, 1, :]

    def drift(self, q, v, rows) -> np.ndarray:
        """J̇_n v of the normal rows ``rows``: y classical accelerations at zero θ'', shape (k,)."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float), np.asarray(v, float),
                              np.zeros(3))
        return np.array([pin.getFrameClassicalAcceleration(
            self.model, self.data, self.frames[r], pin.LOCAL_WORLD_ALIGNED).linear[1] for r in rows])

    def constrained_acceleration(self, tau: float, q, v, rows):
        """θ'' and multipliers λ (N, >0 = wall pushes) with the gaps ``rows`` held at zero.

        M θ'' = u - b + J_nᵀ λ, J_n θ'' = -J̇_n v (``pinocchio.forwardDynamics``); no rows:
        the free θ'' (ABA) and an empty λ.
        """
        q, v = np.asarray(q, float), np.asarray(v, float)
        rows = list(rows)
        if not rows:
            return self.acceleration(tau, q, v), np.zeros(0)
        gamma = self.drift(q, v, rows)
        _, jac = self.kinematics(q)
        Jn = np.ascontiguousarray(jac[rows, 1, :])
        a = np.array(pin.forwardDynamics(self.model, self.data, q, v, self.torque(tau, v), Jn, gamma))
        return a, np.array(self.data.lambda_c).copy()

    def gap_accelerations(self, q, v, a) -> np.ndarray:
        """ḧ of the three gaps (m/s², physical) for the joint accelerations θ'' = ``a``:
        J_n a + J̇_n v (frame Jacobians and classical accelerations); shape (3,)."""
        _, jac = self.kinematics(q)
        return jac[:, 1, :] @ np.asarray(a, float) + self.drift(q, v, range(3))

    def impulse(self, q, v, rows, restitution):
        """Post-impact θ' (3,) and impulses Λ (k,) [N s] for a simultaneous impulse on ``rows``.

        M (v⁺ - v⁻) = J_nᵀ Λ, J_n v⁺ = -e J_n v⁻ (Eq. 20-23): one restitution for every row
        (``pinocchio.impulseDynamics``), or one per row (a sequence, as the rattling rule
        needs: e = 0 on a point that comes to rest), solved with Pinocchio's inverse of the
        KKT matrix [[M, J_nᵀ], [J_n, 0]] (``computeKKTContactDynamicMatrixInverse``).
        """
        q, v = np.asarray(q, float), np.asarray(v, float)
        rows = list(rows)
        _, jac = self.kinematics(q)
        Jn = np.ascontiguousarray(jac[rows, 1, :])
        e = np.broadcast_to(np.asarray(restitution, float), (len(rows),))
        if np.all(e == e[0]):
            vp = np.array(pin.impulseDynamics(self.model, self.data, q, v, Jn, float(e[0])))
            return vp, np.array(self.data.impulse_c).copy()
        kkt = np.array(pin.computeKKTContactDynamicMatrixInverse(self.model, self.data, q, Jn))
        sol = kkt @ np.concatenate((np.zeros(3), -(1.0 + e) * (Jn @ v)))
        return v + sol[:3], -sol[3:]
