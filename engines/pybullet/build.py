"""The triple pendulum as a URDF chain generated from the PHYSICAL parameters, in one PyBullet client.

:func:`chain_urdf` writes the chain in PyBullet's modelling language (SI units);
:class:`PyBulletChain` loads it into its own ``p.DIRECT`` physics client (one per engine
instance, disconnected on :meth:`PyBulletChain.close` or garbage collection), adds the
wall, applies the contact settings and reads back, through PyBullet's own functions,
what the engine and the probe need.

The URDF (x-y is the chain's plane, y up, O1 at the origin, joint axes z):

* a fixed base link ``anchor`` (loaded with ``useFixedBase``) and three links ``rod1..3``
  joined by ``continuous`` joints about z: joint i sits at O_i (origin (0, -l_{i-1}, 0) in
  its parent's frame) and its angle is the relative angle θ_i = (RELATIVE ψ)_i;
* ``<inertial>`` with the exact mass m_i, centre of mass (0, -e_yi, 0) and central moments
  diag(J_x, J_y, J_zi) (J_x = J_zi, J_y = 0.05 J_zi, :data:`TRANSVERSE_INERTIA`: neither
  enters planar motion), loaded with ``URDF_USE_INERTIA_FROM_FILE`` (without it PyBullet
  recomputes the inertia from the collision shapes);
* joint ``<dynamics damping="c̄_i">``: PyBullet applies -c̄_i θ̇_i on the relative rate, the
  damper torque convention of :mod:`mbxval.reference.params`;
* one collision sphere of radius ρ (:data:`POINT_RADIUS` l1) per rod, centred at its far end
  (0, -l_i, 0): O2, O3 and the tip O4 are on rods 1, 2, 3, so a contact of link i is
  constraint i + 1 of Eq. 36 (the point's velocity is the same whichever rod carries it);
* the wall, added by :class:`PyBulletChain`: a static ``GEOM_PLANE`` with normal +y at
  y = -(h + ρ), so a sphere touches it exactly when its centre reaches y = -h and PyBullet's
  contact distance is l1 h_i (Eq. 36) whatever ρ; the normal force acts along y through
  the point below the centre, whose normal velocity and moments are those of the centre.

PyBullet's own defaults are switched off where they would change the model: the default
velocity motors (``VELOCITY_CONTROL`` with force 0), the links' linear and angular damping
(0.04 by default), friction (0.5 by default) and sleeping; the joint speed clamp is raised
far above any rate of these runs (``maxJointVelocity``).  The body-level arguments of
``changeDynamics`` (``maxJointVelocity``, ``activationState``) get calls of their own on the
base: given with a link index and other arguments, PyBullet 3.2.7 silently drops the others.
Restitution: Bullet combines the two bodies' coefficients as a product, so the links get
1 and the wall e.

Contact settings (:class:`ContactSettings`): every field None keeps PyBullet's default
(contact ERP acting as 0.08 on a multibody, measured; restitution velocity threshold 0.2 m/s,
predictive contacts within the contact breaking threshold, contact slop 1e-5 m, 50 solver
iterations, residual 1e-7).
PyBullet's C-level messages go to the process's file descriptors (URDF warnings to stdout,
its build time at import to stderr); :func:`quiet` silences them around the calls that print,
so ``--json`` output on stdout stays clean.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import os
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

from mbxval.reference.params import PhysicalParams

__all__ = ["TRANSVERSE_INERTIA", "POINT_RADIUS", "ContactSettings", "chain_urdf", "PyBulletChain", "quiet",
           "pybullet", "IMPORT_ERROR"]

#: (J_x, J_y) of each rod as multiples of J_z (a slender rod along its y axis); not in planar motion
TRANSVERSE_INERTIA = (1.0, 0.05)
#: radius of the contact spheres in units of l1 (the wall is offset by it)
POINT_RADIUS = 0.01
#: PyBullet's joint speed clamp, raised to this [rad/s] (its default, 100 rad/s, is within reach)
MAX_JOINT_VELOCITY = 1e6

_LIBC = None


def _flush_c_stdout():
    """fflush(NULL): PyBullet's printf output still in the C library's buffer goes out now."""
    global _LIBC
    if _LIBC is None:
        _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    _LIBC.fflush(None)


@contextlib.contextmanager
def quiet(fds=(1,)):
    """Route the process's file descriptors ``fds`` (default stdout) to /dev/null for the block
    (PyBullet prints there from C); the C library's buffer is flushed before they come back."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.flush()
    try:
        saved = [os.dup(fd) for fd in fds]
    except OSError:  # no such descriptor: nothing to protect
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(null, fd)
        yield
    finally:
        try:
            _flush_c_stdout()
        finally:
            for fd, s in zip(fds, saved):
                os.dup2(s, fd)
                os.close(s)
            os.close(null)


try:  # the engine modules must import (for `mbxval engines`) without the library
    with quiet((1, 2)):  # its build time, on stderr
        import pybullet
    IMPORT_ERROR = ""
except ImportError as exc:  # pragma: no cover - exercised only without pybullet
    pybullet = None
    IMPORT_ERROR = f"{type(exc).__name__}: {exc}"


@dataclass(frozen=True)
class ContactSettings:
    """PyBullet's contact and solver settings; None keeps PyBullet's default.

    contact_erp: ``contactERP``, the error reduction of a penetration per step (Baumgarte:
        a push-out velocity erp × depth / Δτ); restitution_threshold: ``restitutionVelocityThreshold``
        [m/s], approach speeds below it get no restitution; predictive: False sets the
        bodies' ``contactProcessingThreshold`` to 0 (the solver then only acts on touching
        points), True keeps PyBullet's predictive (speculative) contacts; contact_slop:
        ``contactSlop`` [m], added to every contact distance; solver_iterations:
        ``numSolverIterations``; solver_residual: ``solverResidualThreshold``.
    """

    contact_erp: float | None = None
    restitution_threshold: float | None = None
    predictive: bool | None = None
    contact_slop: float | None = None
    solver_iterations: int | None = None
    solver_residual: float | None = None

    def engine_parameters(self) -> dict:
        """The ``setPhysicsEngineParameter`` keywords of the settings given."""
        names = {"contact_erp": "contactERP", "restitution_threshold": "restitutionVelocityThreshold",
                 "contact_slop": "contactSlop", "solver_iterations": "numSolverIterations",
                 "solver_residual": "solverResidualThreshold"}
        return {pb: getattr(self, f) for f, pb in names.items() if getattr(self, f) is not None}


def _f(v: float) -> str:
    return repr(float(v))


def _xyz(*v) -> str:
    return " ".join(_f(a) for a in v)


def chain_urdf(ph: PhysicalParams) -> str:
    """The URDF text of the chain (SI units; see the module docstring)."""
    kx, ky = TRANSVERSE_INERTIA
    rho = POINT_RADIUS * ph.length[0]
    lines = ['<?xml version="1.0"?>', '<robot name="mbxval_triple_pendulum">',
             '  <link name="anchor"><inertial><mass value="0"/>'
             '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>']
    for i in range(3):
        J = ph.inertia[i]
        lines += [
            f'  <link name="rod{i + 1}">',
            f'    <inertial><origin xyz="{_xyz(0.0, -ph.com[i], 0.0)}" rpy="0 0 0"/><mass value="{_f(ph.mass[i])}"/>'
            f'<inertia ixx="{_f(kx * J)}" iyy="{_f(ky * J)}" izz="{_f(J)}" ixy="0" ixz="0" iyz="0"/></inertial>',
            f'    <collision><origin xyz="{_xyz(0.0, -ph.length[i], 0.0)}" rpy="0 0 0"/>'
            f'<geometry><sphere radius="{_f(rho)}"/></geometry></collision>',
            '  </link>',
            f'  <joint name="theta{i + 1}" type="continuous">'
            f'<parent link="{"anchor" if i == 0 else f"rod{i}"}"/><child link="rod{i + 1}"/>'
            f'<origin xyz="{_xyz(0.0, -ph.length[i - 1] if i else 0.0, 0.0)}" rpy="0 0 0"/><axis xyz="0 0 1"/>'
            f'<dynamics damping="{_f(ph.joint_damping[i])}" friction="0"/></joint>',
        ]
    lines += ['</robot>', '']
    return "\n".join(lines)


class PyBulletChain:
    """The URDF chain (and wall) in one PyBullet ``DIRECT`` client; physical units, joint coordinates.

    q = θ (relative angles, (3,)), v = θ' = dθ/dτ ((3,)).

    Attributes:
        client: the physics client id; body: the chain's body id; wall: the wall's body id
            (None without a wall); physical; l1 [m]; time_step [s]; settings.
    """

    def __init__(self, physical: PhysicalParams, *, time_step: float, settings: ContactSettings | None = None,
                 wall: bool = True):
        if pybullet is None:
            raise RuntimeError(f"pybullet is not available ({IMPORT_ERROR})")
        p = self.p = pybullet
        self.physical = ph = physical
        self.l1 = ph.length[0]
        self.time_step = float(time_step)
        self.settings = settings or ContactSettings()
        self.client = None
        with quiet():
            self.client = p.connect(p.DIRECT)
        c = self.client
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="mbxval-chain-")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(chain_urdf(ph))
            with quiet():
                self.body = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE,
                                       physicsClientId=c)
        finally:
            os.unlink(path)
        if p.getNumJoints(self.body, physicsClientId=c) != 3:
            raise RuntimeError("the URDF chain did not load as three joints")
        p.setGravity(0.0, -ph.gravity, 0.0, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self.time_step, numSubSteps=0, physicsClientId=c,
                                    **self.settings.engine_parameters())
        processing = {} if self.settings.predictive is not False else {"contactProcessingThreshold": 0.0}
        for link in range(-1, 3):
            p.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0, lateralFriction=0.0,
                             spinningFriction=0.0, rollingFriction=0.0, restitution=1.0, physicsClientId=c,
                             **processing)
        p.changeDynamics(self.body, -1, maxJointVelocity=MAX_JOINT_VELOCITY, physicsClientId=c)
        p.changeDynamics(self.body, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c)
        p.setJointMotorControlArray(self.body, [0, 1, 2], p.VELOCITY_CONTROL, forces=[0.0, 0.0, 0.0],
                                    physicsClientId=c)
        self.wall = None
        self.has_wall = wall and math.isfinite(ph.wall_depth)
        if self.has_wall:
            shape = p.createCollisionShape(p.GEOM_PLANE, planeNormal=[0.0, 1.0, 0.0], physicsClientId=c)
            self.wall = p.createMultiBody(0.0, shape, -1, [0.0, -(ph.wall_depth + POINT_RADIUS * self.l1), 0.0],
                                          physicsClientId=c)
            p.changeDynamics(self.wall, -1, restitution=ph.restitution, lateralFriction=0.0, spinningFriction=0.0,
                             rollingFriction=0.0, physicsClientId=c, **processing)
        #: each rod's far end (O2, O3, O4) in its centre-of-mass frame (``getLinkState``'s frame)
        self.local_points = [(0.0, -(ph.length[i] - ph.com[i]), 0.0) for i in range(3)]
        #: ... and from its URDF link frame's origin, the joint (``calculateJacobian``'s localPosition:
        #: measured so, although PyBullet's manual says "around its center of mass"; bullet3 issue 4668)
        self.jacobian_points = [(0.0, -ph.length[i], 0.0) for i in range(3)]
        self._tau = None  # the torque last commanded

    # -- lifetime ---------------------------------------------------------------------
    def close(self):
        if self.client is not None and self.p is not None:
            try:
                if self.p.isConnected(self.client):
                    self.p.disconnect(self.client)
            except Exception:  # interpreter shutdown
                pass
            self.client = None

    def __del__(self):
        self.close()

    # -- state ------------------------------------------------------------------------
    def set_state(self, q, v):
        """Joint angles θ (3,) [rad] and rates θ' (3,) [rad/s]."""
        p, c = self.p, self.client
        for j in range(3):
            p.resetJointState(self.body, j, float(q[j]), float(v[j]), physicsClientId=c)

    def state(self) -> np.ndarray:
        """(θ, θ') (6,) as PyBullet holds them."""
        js = self.p.getJointStates(self.body, [0, 1, 2], physicsClientId=self.client)
        return np.array([s[0] for s in js] + [s[1] for s in js], dtype=float)

    def step(self, torque: float) -> None:
        """One ``stepSimulation`` with the torque ``torque`` [N m] on joint 1 (``TORQUE_CONTROL``)."""
        p, c = self.p, self.client
        p.setJointMotorControl2(self.body, 0, p.TORQUE_CONTROL, force=float(torque), physicsClientId=c)
        p.stepSimulation(physicsClientId=c)

    # -- contacts -------------------------------------------------------------------------
    def contacts(self):
        """PyBullet's contact points of the chain with the wall from the last step: per point
        O2, O3, O4, the smallest contact distance [m] (at the step's start configuration; inf
        where PyBullet reports none) and the normal force of the step [N] (its impulse / Δτ)."""
        dist = np.full(3, math.inf)
        force = np.zeros(3)
        for cp in self.p.getContactPoints(self.body, self.wall, physicsClientId=self.client):
            i = cp[3]
            if 0 <= i < 3:
                dist[i] = min(dist[i], cp[8])
                force[i] += cp[9]
        return dist, force

    def gaps(self) -> np.ndarray:
        """Signed distances [m] of O2, O3, O4 to the wall at the current configuration, from
        PyBullet's collision query (``getClosestPoints`` of each sphere and the plane)."""
        out = np.full(3, math.inf)
        for i in range(3):
            pts = self.p.getClosestPoints(self.body, self.wall, 1e9, linkIndexA=i, physicsClientId=self.client)
            if pts:
                out[i] = min(pt[8] for pt in pts)
        return out

    # -- kinematics at the current state -----------------------------------------------
    def point_positions(self) -> np.ndarray:
        """World positions [m] of O2, O3, O4 from PyBullet's link states, shape (3, 3)."""
        p, c = self.p, self.client
        out = np.empty((3, 3))
        for i, st in enumerate(p.getLinkStates(self.body, [0, 1, 2], computeForwardKinematics=1, physicsClientId=c)):
            pos, orn = st[0], st[1]  # the centre-of-mass frame
            R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            out[i] = np.asarray(pos) + R @ np.asarray(self.local_points[i])
        return out

    def point_velocities(self) -> np.ndarray:
        """World velocities [m/s] of O2, O3, O4 from PyBullet's link velocities
        (``getLinkState(computeLinkVelocity)``: v_com + ω × (p - p_com)), shape (3, 3)."""
        p, c = self.p, self.client
        out = np.empty((3, 3))
        states = p.getLinkStates(self.body, [0, 1, 2], computeLinkVelocity=1, computeForwardKinematics=1,
                                 physicsClientId=c)
        for i, st in enumerate(states):
            R = np.array(p.getMatrixFromQuaternion(st[1])).reshape(3, 3)
            out[i] = np.asarray(st[6]) + np.cross(np.asarray(st[7]), R @ np.asarray(self.local_points[i]))
        return out

    def point_jacobians(self, q, v=None) -> np.ndarray:
        """Translational Jacobians ∂p/∂θ of O2, O3, O4 (``calculateJacobian``), shape (3, 3, 3)."""
        p, c = self.p, self.client
        q = [float(a) for a in q]
        z = [0.0, 0.0, 0.0]
        v = z if v is None else [float(a) for a in v]
        return np.array([np.array(p.calculateJacobian(self.body, i, list(self.jacobian_points[i]), q, v, z,
                                                      physicsClientId=c)[0])
                         for i in range(3)])

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix (``calculateMassMatrix``), shape (3, 3)."""
        return np.array(self.p.calculateMassMatrix(self.body, [float(a) for a in q], physicsClientId=self.client))

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """Joint torques for accelerations a (``calculateInverseDynamics``), shape (3,)."""
        return np.array(self.p.calculateInverseDynamics(self.body, [float(x) for x in q], [float(x) for x in v],
                                                        [float(x) for x in a], physicsClientId=self.client))

    def joint_damping(self) -> np.ndarray:
        """The joint damping coefficients PyBullet holds (``getJointInfo``), shape (3,)."""
        return np.array([self.p.getJointInfo(self.body, j, physicsClientId=self.client)[6] for j in range(3)])
