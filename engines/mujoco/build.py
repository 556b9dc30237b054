"""The triple pendulum as an MJCF model generated from the PHYSICAL parameters, and MuJoCo's view of it.

:func:`chain_mjcf` writes the model in MuJoCo's own modelling language (SI units,
physical time τ); :class:`MuJoCoChain` compiles it and reads back, through MuJoCo's
own functions, what the engine and the probes need.

The MJCF (x-y is the chain's plane, y up, O1 at the origin, hinge axes z):

* three nested bodies ``rod1..3`` with frames at O1, O2, O3 (a rod hangs along its
  frame's -y axis), each with a ``hinge`` about z at its frame origin: the joint
  angles are the relative angles θ = RELATIVE ψ (θ1 = ψ1, θ_i = ψ_i - ψ_{i-1});
* ``<inertial>`` with the exact mass m_i, centre of mass (0, -e_yi, 0) and central
  moments diag(J_x, J_y, J_zi) (J_x = J_zi, J_y = 0.05 J_zi as in the Pinocchio
  engine: neither enters planar motion); ``inertiafromgeom="false"`` so the contact
  geoms carry no mass;
* gravity (0, -g, 0); joint ``damping`` c̄_i: MuJoCo's passive force -c̄_i θ̇_i acts
  on the relative rate, the damper torque convention of :mod:`mbxval.reference.params`;
* the forcing q̄1 cos(ω̄1 τ) (Eq. 8 in physical form) as a ``motor`` on joint 1 with
  gear q̄1, whose control cos(ω̄1 τ) is written by the control callback of
  :mod:`.forcing` at every evaluation of the dynamics (the custom numeric
  ``mbxval_forcing`` holds the actuator index and ω̄1);
* the wall: a ``plane`` with normal +y, and spheres of radius ρ centred at O2, O3 and
  the tip O4 (geoms ``O2``, ``O3``, ``O4`` on rods 2, 3, 3 -- on the child body at
  its origin for O2 and O3, so that MuJoCo's parent filter never excludes them).
  The plane is placed at y = -(h + ρ): a sphere touches it exactly when its centre
  reaches y = -h, so MuJoCo's contact distance is l1 h_i (Eq. 36) whatever ρ.  The
  normal force acts along y through the point (a sphere's contact point lies
  directly below its centre), so its moments and the normal Jacobian row are those
  of the point itself.  ``contype``/``conaffinity`` (points 1/0, wall 0/1) let the
  points collide with the wall only, frictionless (``condim="1"``); the wall has
  ``priority="1"`` so its ``solref``/``solimp`` are the contact's;
* sites at O2, O3, O4 and ``framepos``/``framelinvel`` sensors (MuJoCo's positions
  and velocities of the points), and one ``contact`` sensor per point (its normal
  force, for the contact-phase records).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.params import PhysicalParams

__all__ = ["TRANSVERSE_INERTIA", "POINT_RADIUS", "INTEGRATORS", "ContactSettings", "chain_mjcf",
           "MuJoCoChain"]

#: (J_x, J_y) of each rod as multiples of J_z (as in the Pinocchio engine); not in planar motion
TRANSVERSE_INERTIA = (1.0, 0.05)
#: radius of the contact spheres in units of l1 (visual only: the wall is offset by it)
POINT_RADIUS = 0.01
#: the engine's integrator names -> MuJoCo's ``<option integrator>`` keywords
INTEGRATORS = {"rk4": "RK4", "euler": "Euler", "implicit": "implicit", "implicitfast": "implicitfast"}
#: the contact points: (geom/site name, body, position along the body's -y axis as a rod index)
_POINTS = (("O2", "rod2", None), ("O3", "rod3", None), ("O4", "rod3", 2))


@dataclass(frozen=True)
class ContactSettings:
    """MuJoCo's soft-contact parameters of the wall, as written into the MJCF.

    solref: (timeconst, dampratio) or (-stiffness, -damping) (SI units, see
    :mod:`.contact`); solimp: the five impedance numbers; diagexact: the exact
    constraint-space inertia diagonal instead of MuJoCo's approximation at qpos0.
    """

    solref: tuple[float, float]
    solimp: tuple[float, float, float, float, float]
    diagexact: bool = True


def _f(v: float) -> str:
    return repr(float(v))


def _vec(*vs) -> str:
    return " ".join(_f(v) for v in vs)


def chain_mjcf(ph: PhysicalParams, *, timestep: float, integrator: str = "rk4",
               contact: ContactSettings | None = None, solver_tolerance: float = 1e-14) -> str:
    """The MJCF text of the chain (SI units; ``timestep`` in seconds, ``integrator`` a key of
    :data:`INTEGRATORS`).  Without a wall (``wall_depth`` = inf) no plane and no contact geoms."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator: expected one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    if not (timestep > 0 and math.isfinite(timestep)):
        raise ValueError(f"timestep: must be a positive number of seconds, got {timestep!r}")
    has_wall = math.isfinite(ph.wall_depth)
    if has_wall and contact is None:
        raise ValueError("contact: a chain with a wall needs its ContactSettings")
    l1 = ph.length[0]
    rho = POINT_RADIUS * l1
    kx, ky = TRANSVERSE_INERTIA
    flags = ['contact="enable"' if has_wall else 'contact="disable"', 'autoreset="disable"']
    if has_wall and contact.diagexact:
        flags.append('diagexact="enable"')
    lines = [
        '<mujoco model="mbxval_triple_pendulum">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{_f(timestep)}" integrator="{INTEGRATORS[integrator]}" '
        f'gravity="{_vec(0.0, -ph.gravity, 0.0)}" solver="Newton" iterations="100" '
        f'tolerance="{_f(solver_tolerance)}" ls_tolerance="1e-12">',
        f'    <flag {" ".join(flags)}/>',
        '  </option>',
        '  <custom>',
        f'    <numeric name="mbxval_forcing" data="{_vec(0, ph.forcing_frequency)}"/>',
        '  </custom>',
        '  <worldbody>',
    ]
    if has_wall:
        sr, si = contact.solref, contact.solimp
        lines.append(f'    <geom name="wall" type="plane" pos="{_vec(0.0, -(ph.wall_depth + rho), 0.0)}" '
                     f'zaxis="0 1 0" size="0 0 1" contype="0" conaffinity="1" condim="1" priority="1" '
                     f'solref="{_vec(*sr)}" solimp="{_vec(*si)}"/>')
    indent = "    "
    offset = 0.0
    for i in range(3):
        m, L, e, Jz = ph.mass[i], ph.length[i], ph.com[i], ph.inertia[i]
        lines.append(f'{indent}<body name="rod{i + 1}" pos="{_vec(0.0, -offset, 0.0)}">')
        inner = indent + "  "
        lines.append(f'{inner}<joint name="theta{i + 1}" type="hinge" axis="0 0 1" pos="0 0 0" '
                     f'damping="{_f(ph.joint_damping[i])}" armature="0" frictionloss="0"/>')
        lines.append(f'{inner}<inertial pos="{_vec(0.0, -e, 0.0)}" mass="{_f(m)}" '
                     f'diaginertia="{_vec(kx * Jz, ky * Jz, Jz)}"/>')
        for name, body, along in _POINTS:
            if body != f"rod{i + 1}":
                continue
            y = 0.0 if along is None else -ph.length[along]
            lines.append(f'{inner}<site name="{name}" pos="{_vec(0.0, y, 0.0)}" size="{_f(rho)}"/>')
            if has_wall:
                lines.append(f'{inner}<geom name="{name}" type="sphere" size="{_f(rho)}" '
                             f'pos="{_vec(0.0, y, 0.0)}" contype="1" conaffinity="0" condim="1"/>')
        indent, offset = inner, L
    for _ in range(3):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += [
        '  </worldbody>',
        '  <actuator>',
        f'    <motor name="forcing" joint="theta1" gear="{_f(ph.forcing_amplitude)}" ctrllimited="false"/>',
        '  </actuator>',
        '  <sensor>',
    ]
    for name, _, _ in _POINTS:
        lines.append(f'    <framepos name="pos_{name}" objtype="site" objname="{name}"/>')
    for name, _, _ in _POINTS:
        lines.append(f'    <framelinvel name="vel_{name}" objtype="site" objname="{name}"/>')
    if has_wall:
        for name, _, _ in _POINTS:
            lines.append(f'    <contact name="force_{name}" geom1="wall" geom2="{name}" data="found force" '
                         'num="1"/>')
    lines += ['  </sensor>', '</mujoco>', '']
    return "\n".join(lines)


class MuJoCoChain:
    """The compiled MJCF chain and MuJoCo's view of it (physical units, joint coordinates).

    q = θ (relative angles, (3,)), v = θ' = dθ/dτ ((3,)), τ the physical time.

    Attributes:
        model, data: ``mujoco.MjModel`` / ``MjData``.
        physical: the parameters it was built from; has_wall; l1 [m].
        xml: the MJCF text.
        sites, geoms: ids of the sites and contact geoms of O2, O3, O4 (no geoms without a wall).
        sensor_pos, sensor_vel, sensor_force: slices of ``sensordata`` (y of each is
            column 1; the contact sensors give (found, f_normal, f_t1, f_t2) per point).
    """

    def __init__(self, physical: PhysicalParams, *, timestep: float, integrator: str = "rk4",
                 contact: ContactSettings | None = None):
        import mujoco
        self.mj = mujoco
        self.physical = physical
        self.has_wall = math.isfinite(physical.wall_depth)
        self.l1 = physical.length[0]
        self.xml = chain_mjcf(physical, timestep=timestep, integrator=integrator, contact=contact)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        if (m.nq, m.nv, m.nu) != (3, 3, 1):
            raise RuntimeError(f"MJCF compiled to nq={m.nq}, nv={m.nv}, nu={m.nu}; expected 3, 3, 1")
        self.sites = tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n, _, _ in _POINTS)
        self.geoms = tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n, _, _ in _POINTS) \
            if self.has_wall else ()
        self.bodies = tuple(m.site_bodyid[s] for s in self.sites)

        def sensor(name):
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            a = int(m.sensor_adr[sid])
            return slice(a, a + int(m.sensor_dim[sid]))

        self.sensor_pos = [sensor(f"pos_{n}") for n, _, _ in _POINTS]
        self.sensor_vel = [sensor(f"vel_{n}") for n, _, _ in _POINTS]
        self.sensor_force = [sensor(f"force_{n}") for n, _, _ in _POINTS] if self.has_wall else []
        self.nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.forcing_actuator = 0
        self.forcing_numeric = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "mbxval_forcing")

    # -- state ---------------------------------------------------------------
    def set_state(self, q, v, tau: float, *, forward: bool = True):
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = v
        d.time = float(tau)
        d.qacc_warmstart[:] = 0.0
        if forward:
            self.mj.mj_forward(self.model, d)

    def full_state(self) -> np.ndarray:
        s = np.empty(self.nstate)
        self.mj.mj_getState(self.model, self.data, s, self.mj.mjtState.mjSTATE_FULLPHYSICS)
        return s

    def load_full_state(self, s):
        self.mj.mj_setState(self.model, self.data, np.asarray(s, float), self.mj.mjtState.mjSTATE_FULLPHYSICS)

    # -- what MuJoCo computes at the current state (after mj_forward) ------------
    def point_heights(self, sensordata=None) -> np.ndarray:
        """y of O2, O3, O4 [m] from the framepos sensors, shape (3,) (or (n, 3) for rows of sensordata)."""
        s = self.data.sensordata if sensordata is None else np.asarray(sensordata)
        return np.stack([s[..., sl][..., 1] for sl in self.sensor_pos], axis=-1)

    def point_rates(self, sensordata=None) -> np.ndarray:
        """dy/dτ of O2, O3, O4 [m/s] from the framelinvel sensors, shape (3,) or (n, 3)."""
        s = self.data.sensordata if sensordata is None else np.asarray(sensordata)
        return np.stack([s[..., sl][..., 1] for sl in self.sensor_vel], axis=-1)

    def normal_forces(self, sensordata=None) -> np.ndarray:
        """The wall's normal force on O2, O3, O4 [N] (0 when not in contact), shape (3,) or (n, 3)."""
        s = self.data.sensordata if sensordata is None else np.asarray(sensordata)
        return np.stack([np.where(s[..., sl][..., 0] > 0, s[..., sl][..., 1], 0.0)
                         for sl in self.sensor_force], axis=-1)

    def mass_matrix(self) -> np.ndarray:
        """Joint-space inertia matrix (``mj_fullM`` of ``qM``), shape (3, 3)."""
        M = np.zeros((3, 3))
        self.mj.mj_fullM(self.model, self.data, M)
        return M

    def point_jacobians(self) -> np.ndarray:
        """Translational Jacobians ∂p/∂θ of the sites O2, O3, O4 (``mj_jacSite``), shape (3, 3, 3)."""
        out = np.zeros((3, 3, 3))
        for k, s in enumerate(self.sites):
            self.mj.mj_jacSite(self.model, self.data, out[k], None, s)
        return out

    def point_positions(self) -> np.ndarray:
        """Positions of the sites O2, O3, O4 [m] (``site_xpos``), shape (3, 3)."""
        return np.array(self.data.site_xpos[list(self.sites)], dtype=float)
