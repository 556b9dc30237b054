"""Pinocchio engine: the triple pendulum as a Pinocchio kinematic tree, event-driven wall.

The chain is built from the scenario's PHYSICAL parameters (SI units) in
Pinocchio's own terms: three revolute joints about z (relative angles
θ1 = ψ1, θ2 = ψ2 - ψ1, θ3 = ψ3 - ψ2), one spatial inertia per rod (mass m_i,
centre of mass at e_yi down the rod, central inertia diag(J_xi, J_yi, J_zi)),
gravity -g e_y, and operational frames at O2, O3, O4.  Everything the engine
computes comes from Pinocchio:

* free flight: ψ̈ from ``pinocchio.aba`` (Eq. 2 in physical form), with the
  joint dampers and the forcing of rod 1 as joint torques
  u = -c̄ θ' + (q̄1 cos ω̄1 τ, 0, 0);
* gaps h_i = (y(O_{i+1}) + h) / l1 (Eq. 36) from the frame placements and
  their normals from the y row of ``getFrameJacobian(..., LOCAL_WORLD_ALIGNED)``;
* impacts (Eq. 20-23) as a frictionless Cartesian contact impulse
  M Δv = J_nᵀ Λ with Newton's rule J_n v⁺ = -e J_n v⁻
  (``pinocchio.impulseDynamics``) -- the generalised Newton rule in other
  coordinates;
* persistent contact (the rattling rule): the gap held at zero as a bilateral
  constraint, M v' = u - b + J_nᵀ λ, J_n v' = -J̇_n v (``pinocchio.forwardDynamics``),
  until λ changes sign.

Time stepping is scipy's DOP853 (or RK45, Radau) driven step by step by this
module's own event loop -- independent of the reference engine's C loop -- in
physical time τ with state (θ, θ').  Events are located on each step's dense
output by Brent's method to the scenario's ``event_tol``.  The adapter converts
to non-dimensional time t = α1 τ and absolute angles on output.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.integrate import DOP853, RK45, Radau
from scipy.optimize import brentq

from mbxval.reference.params import PhysicalParams, scaling
from mbxval.reference.results import ContactPhase, EngineError, Impact, SimulationError, Status

from ..protocol import Capabilities, Engine, RawRun

try:  # the engine module must import (for `mbxval engines`) without the library
    import pinocchio as pin
except ImportError:  # pragma: no cover - exercised only without pinocchio
    pin = None

__all__ = ["PinocchioEngine", "PinocchioChain", "T_REL", "T_ABS", "TRANSVERSE_INERTIA"]

#: θ = T_REL ψ (relative joint angles from absolute angles), constant, shape (3, 3)
T_REL = np.array([[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
#: ψ = T_ABS θ, the inverse of :data:`T_REL`
T_ABS = np.tril(np.ones((3, 3)))
#: (J_x, J_y) of each rod as multiples of J_z: a slender rod along its y axis has
#: J_x = J_z and a small axial moment.  Neither enters the planar motion.
TRANSVERSE_INERTIA = (1.0, 0.05)

_INTEGRATORS = {"dop853": DOP853, "rk45": RK45, "radau": Radau}
#: a gap value that is certainly not round-off (units of l1): a fresh gap must exceed it
#: before a return to zero counts as an impact
_POSITIVE = 1e-14
#: a gap rate (non-dimensional) below which a point on the wall is not moving away
_ROUNDOFF_RATE = 1e-12


def _require_pinocchio():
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
    """

    def __init__(self, physical: PhysicalParams):
        _require_pinocchio()
        ph = physical
        self.physical = ph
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

        M θ'' = u - b + J_nᵀ λ, J_n θ'' = -J̇_n v (``pinocchio.forwardDynamics``).
        """
        q, v = np.asarray(q, float), np.asarray(v, float)
        rows = list(rows)
        gamma = self.drift(q, v, rows)
        _, jac = self.kinematics(q)
        Jn = np.ascontiguousarray(jac[rows, 1, :])
        a = np.array(pin.forwardDynamics(self.model, self.data, q, v, self.torque(tau, v), Jn, gamma))
        return a, np.array(self.data.lambda_c).copy()

    def impulse(self, q, v, rows, restitution: float):
        """Post-impact θ' (3,) and impulses Λ (k,) [N s] for a simultaneous impulse on ``rows``.

        M (v⁺ - v⁻) = J_nᵀ Λ, J_n v⁺ = -e J_n v⁻ (``pinocchio.impulseDynamics``; Eq. 20-23).
        """
        q, v = np.asarray(q, float), np.asarray(v, float)
        _, jac = self.kinematics(q)
        Jn = np.ascontiguousarray(jac[list(rows), 1, :])
        vp = np.array(pin.impulseDynamics(self.model, self.data, q, v, Jn, float(restitution)))
        return vp, np.array(self.data.impulse_c).copy()


@dataclass
class _Event:
    tau: float
    kind: str  # "gap" or "release"
    constraint: int  # 0-based


class PinocchioEngine(Engine):
    """Pinocchio (ABA, frame Jacobians, contact impulses) with scipy time stepping and events.

    Options (all optional):
        integrator: 'dop853' (default), 'rk45' or 'radau' (Radau gets the ABA-derivative Jacobian).
        rtol, atol: integrator tolerances (default: the scenario's run options; atol applies to
            non-dimensional angles and rates).
        event_tol: impact-time precision, non-dimensional (default: the scenario's).
        v_stick: rattling threshold on |dh/dt| at an impact (default 1e-6, non-dimensional).
        persistent_contact: hold resting points as bilateral constraints (default True);
            False stops with IMPACT_ACCUMULATION instead.
        max_events_per_step: impacts allowed within one RK4 step 2π/(ω1 N) (default 1000).
        gap_tol: penetration tolerance on h_i (default 1e-9, units of l1).
    """

    name = "pinocchio"
    capabilities = Capabilities(contact=("rigid",), integrators=tuple(_INTEGRATORS),
                                spectra=("perturbation",), restart=True, persistent_contact=True,
                                coordinates="minimal", time="physical")
    DEFAULTS = {"integrator": "dop853", "rtol": None, "atol": None, "event_tol": None,
                "v_stick": 1e-6, "persistent_contact": True, "max_events_per_step": 1000,
                "gap_tol": 1e-9}

    def __init__(self, scenario, **options):
        unknown = sorted(set(options) - set(self.DEFAULTS))
        if unknown:
            raise ValueError(f"engine pinocchio: option {unknown[0]!r}: unknown "
                             f"(known: {', '.join(self.DEFAULTS)})")
        opts = {**self.DEFAULTS, **options}
        run = scenario.run
        opts["rtol"] = run.rtol if opts["rtol"] is None else opts["rtol"]
        opts["atol"] = run.atol if opts["atol"] is None else opts["atol"]
        opts["event_tol"] = run.event_tol if opts["event_tol"] is None else opts["event_tol"]
        if opts["integrator"] not in _INTEGRATORS:
            raise ValueError(f"engine pinocchio: option 'integrator': expected one of "
                             f"{', '.join(_INTEGRATORS)}, got {opts['integrator']!r}")
        for key in ("rtol", "atol", "event_tol", "v_stick", "gap_tol"):
            val = opts[key]
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not val > 0 \
                    or not math.isfinite(val):
                raise ValueError(f"engine pinocchio: option {key!r}: must be a positive number, "
                                 f"got {val!r}")
        n = opts["max_events_per_step"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"engine pinocchio: option 'max_events_per_step': expected a "
                             f"positive integer, got {n!r}")
        super().__init__(scenario, **opts)
        self.chain = PinocchioChain(scenario.physical)
        self.sc = scaling(scenario.physical)
        self.alpha = self.sc.alpha1

    @classmethod
    def version(cls) -> str:
        _require_pinocchio()
        return str(pin.__version__)

    # -- coordinate maps (non-dimensional absolute <-> physical relative) -----
    def to_internal(self, x) -> np.ndarray:
        """x = (ψ, dψ/dt) (6,) -> y = (θ, dθ/dτ) (6,)."""
        x = np.asarray(x, float)
        return np.concatenate((T_REL @ x[:3], self.alpha * (T_REL @ x[3:])))

    def to_external(self, y) -> np.ndarray:
        """y = (θ, dθ/dτ) (..., 6) -> x = (ψ, dψ/dt) (..., 6)."""
        y = np.asarray(y, float)
        return np.concatenate((y[..., :3] @ T_ABS.T, (y[..., 3:] @ T_ABS.T) / self.alpha), axis=-1)

    def _simulate_impl(self, x0, t0, grid, t_end) -> RawRun:
        return _Run(self, x0, t0, grid, t_end).execute()


class _Stop(Exception):
    def __init__(self, status: Status, message: str):
        super().__init__(message)
        self.status, self.message = status, message


class _Run:
    """One integration from (x0, t0) to t_end (times non-dimensional outside, τ inside)."""

    def __init__(self, engine: PinocchioEngine, x0, t0, grid, t_end):
        self.eng, self.ch = engine, engine.chain
        o = engine.options
        self.alpha = engine.alpha
        self.e = engine.scenario.physical.restitution
        self.has_wall = math.isfinite(self.ch.wall)
        self.rtol = o["rtol"]
        # atol on non-dimensional angles and rates -> physical rates are alpha1 times larger
        self.atol = np.concatenate((np.full(3, o["atol"]), np.full(3, o["atol"] * self.alpha)))
        self.xtol = o["event_tol"] / self.alpha / 4.0
        self.v_stick = o["v_stick"]
        self.gap_tol = o["gap_tol"]
        self.allow_contact = bool(o["persistent_contact"])
        self.max_events = o["max_events_per_step"]
        self.window = engine.scenario.step / self.alpha  # one RK4 step, physical
        self.solver_cls = _INTEGRATORS[o["integrator"]]
        self.t_end = float(t_end)
        self.tau0, self.tau_end = t0 / self.alpha, t_end / self.alpha
        self.grid = np.asarray(grid, float)
        self.grid_tau = self.grid / self.alpha
        self.y = engine.to_internal(x0)
        self.tau = self.tau0
        self.held: list[int] = []          # constraints held as bilateral (persistent contact)
        self.held_since: dict[int, float] = {}
        self.fresh: set[int] = set()       # gaps that start a segment at ~0 moving away
        self.just_released: set[int] = set()
        self.impacts: list[Impact] = []
        self.contacts: list[ContactPhase] = []
        self.recent = deque()
        self.samples = np.full((len(self.grid), 6), np.nan)
        self.k = 0
        self.stats = {"integrator": o["integrator"], "rtol": self.rtol, "atol": o["atol"],
                      "steps": 0, "rhs_evaluations": 0, "segments": 0, "contact_phases": 0,
                      "max_event_residual": 0.0, "max_contact_drift": 0.0, "projections": 0}

    # -- right-hand sides -----------------------------------------------------
    def rhs_free(self, tau, y):
        return np.concatenate((y[3:], self.ch.acceleration(tau, y[:3], y[3:])))

    def jac_free(self, tau, y):
        dq, dv = self.ch.acceleration_derivatives(tau, y[:3], y[3:])
        return np.block([[np.zeros((3, 3)), np.eye(3)], [dq, dv]])

    def rhs_held(self, tau, y):
        a, _ = self.ch.constrained_acceleration(tau, y[:3], y[3:], self.held)
        return np.concatenate((y[3:], a))

    # -- helpers --------------------------------------------------------------
    def t_nd(self, tau):
        return tau * self.alpha

    def gap_values(self, y):
        h, hdot, Jn = self.ch.gaps(y[:3], y[3:])
        return h, hdot / self.alpha, Jn  # hdot non-dimensional (dh/dt)

    def free_gap_acceleration(self, tau, y, k):
        """d²h_k/dt² (non-dimensional) with the currently held gaps held, at state y."""
        if self.held:
            a, _ = self.ch.constrained_acceleration(tau, y[:3], y[3:], self.held)
        else:
            a = self.ch.acceleration(tau, y[:3], y[3:])
        _, _, Jn = self.gap_values(y)
        gamma = self.ch.drift(y[:3], y[3:], [k])[0]
        return (Jn[k] @ a + gamma) / (self.ch.l1 * self.alpha**2)

    def record(self, upto_tau, dense=None):
        """Write output samples at grid times <= upto_tau (from ``dense``, or the current y)."""
        while self.k < len(self.grid_tau):
            tg = self.grid_tau[self.k]
            if tg > upto_tau:
                break
            yk = self.y if dense is None else dense(tg)
            self.samples[self.k] = self.eng.to_external(yk)
            self.k += 1

    # -- main loop ------------------------------------------------------------
    def execute(self) -> RawRun:
        status, message = Status.SUCCESS, ""
        try:
            if self.has_wall:
                h, _, _ = self.gap_values(self.y)
                worst = int(np.argmin(h))
                if h[worst] < -self.gap_tol:
                    raise SimulationError(
                        f"pinocchio: the initial state penetrates the wall: h{worst + 1} = "
                        f"{h[worst]:.6g} < 0 (Eq. 36)")
            # samples at (or, by round-off, just before) the start
            self.record(self.tau + 1e-12 * max(1.0, abs(self.tau)))
            while self.tau < self.tau_end:
                if self.has_wall:
                    self.resolve_start()
                self.segment()
        except _Stop as stop:
            status, message = stop.status, stop.message
        x_final = self.eng.to_external(self.y)
        t_final = self.t_end if status.ok else self.t_nd(self.tau)
        for k in list(self.held):  # a contact phase still open at the end of the run
            self.contacts.append(ContactPhase(t_start=self.held_since[k], t_end=t_final,
                                              constraint=k + 1))
        if status.ok:
            self.record(self.tau_end + 1e-9 * max(1.0, abs(self.tau_end)))
        n = self.k
        self.stats["impacts"] = len(self.impacts)
        return RawRun(t=self.grid[:n].copy(), x=self.samples[:n].copy(), t_final=t_final,
                      x_final=x_final, impacts=self.impacts, contacts=self.contacts,
                      stats=self.stats, status=status, message=message)

    def resolve_start(self):
        """Settle the segment start: impacts of gaps at ~0 moving into the wall, resting
        points into persistent contact, held points with a negative multiplier released."""
        for _ in range(12):
            h, hdot, _ = self.gap_values(self.y)
            cand = []
            for k in range(3):
                if k in self.held or h[k] > self.gap_tol:
                    continue
                if hdot[k] < -self.v_stick:
                    cand.append(k)
                elif -self.v_stick < hdot[k] <= _ROUNDOFF_RATE and k not in self.just_released \
                        and self.free_gap_acceleration(self.tau, self.y, k) < 0.0:
                    cand.append(k)  # resting (e.g. after a plastic impact): the rattling rule
            if self.held:
                _, lam = self.ch.constrained_acceleration(self.tau, self.y[:3], self.y[3:],
                                                          self.held)
                if np.any(lam < 0.0):
                    self.release(self.held[int(np.argmin(lam))])
                    continue
            if not cand:
                break
            self.impact(min(cand, key=lambda j: hdot[j]))
        else:
            raise _Stop(Status.MAX_EVENTS, f"pinocchio: simultaneous impacts do not resolve at "
                                           f"t = {self.t_nd(self.tau):.12g}")
        h, _, _ = self.gap_values(self.y)
        self.fresh = {k for k in range(3) if k not in self.held and h[k] <= self.gap_tol}
        self.just_released = set()

    def first_step(self):
        """A first step short enough to resolve the flight of a fresh gap (None: default)."""
        if not self.fresh:
            return None
        best = None
        for k in self.fresh:
            _, hdot, _ = self.gap_values(self.y)
            acc = self.free_gap_acceleration(self.tau, self.y, k)
            if acc < 0.0 and hdot[k] > 0.0:
                flight = 2.0 * hdot[k] / -acc / self.alpha  # physical
                best = flight if best is None else min(best, flight)
        if best is None:
            return None
        return float(min(max(best / 8.0, 1e-14 * max(1.0, abs(self.tau))),
                         max(self.tau_end - self.tau, 1e-300)))

    def segment(self):
        """Integrate until the next event (then apply it) or t_end."""
        self.stats["segments"] += 1
        held = bool(self.held)
        kwargs = dict(rtol=self.rtol, atol=self.atol, first_step=self.first_step())
        if self.solver_cls is Radau and not held:
            kwargs["jac"] = self.jac_free
        solver = self.solver_cls(self.rhs_held if held else self.rhs_free, self.tau, self.y.copy(),
                                 self.tau_end, **kwargs)
        y_old, tau_old = self.y.copy(), self.tau
        g_old = self.event_values(tau_old, y_old)
        while True:
            msg = solver.step()
            self.stats["steps"] += 1
            if solver.status == "failed":
                raise _Stop(Status.ENGINE_FAILURE, f"pinocchio: integrator failed at "
                                                   f"t = {self.t_nd(solver.t):.12g}: {msg}")
            tau_new, y_new = solver.t, solver.y.copy()
            if not np.all(np.isfinite(y_new)):
                self.y, self.tau = y_old, tau_old
                raise _Stop(Status.NONFINITE, f"pinocchio: non-finite state at "
                                              f"t = {self.t_nd(tau_new):.12g}")
            dense = _LazyDense(solver)
            g_new = self.event_values(tau_new, y_new)
            event = self.find_event(tau_old, g_old, tau_new, g_new, dense) if self.has_wall else None
            if event is None:
                self.record(tau_new, dense)
                self.y, self.tau = y_new, tau_new
                self.fresh = {k for k in self.fresh if g_new["h"][k] <= 0.0}
                if self.held:
                    drift = float(np.max(np.abs(g_new["h"][self.held])))  # units of l1
                    self.stats["max_contact_drift"] = max(self.stats["max_contact_drift"], drift)
                    if drift > 0.1 * self.gap_tol:
                        self.project()
                        self.stats["rhs_evaluations"] += solver.nfev
                        return
                if solver.status == "finished":
                    self.stats["rhs_evaluations"] += solver.nfev
                    self.tau = self.tau_end
                    return
                y_old, tau_old, g_old = y_new, tau_new, g_new
                continue
            self.stats["rhs_evaluations"] += solver.nfev
            self.record(event.tau, dense)
            self.tau, self.y = event.tau, dense(event.tau)
            if event.kind == "release":
                self.release(event.constraint)
            else:
                h, hdot, _ = self.gap_values(self.y)
                k = event.constraint
                if abs(hdot[k]) > 0:
                    self.stats["max_event_residual"] = max(self.stats["max_event_residual"],
                                                           float(abs(h[k] / hdot[k])))
                self.impact(k)
            return

    def event_values(self, tau, y):
        if not self.has_wall:
            return None
        h, hdot, _ = self.gap_values(y)
        lam = None
        if self.held:
            _, lam = self.ch.constrained_acceleration(tau, y[:3], y[3:], self.held)
        return {"h": h, "hdot": hdot, "lam": lam}

    # -- event location -------------------------------------------------------
    def find_event(self, ta, ga, tb, gb, dense):
        """The earliest event in (ta, tb] on the step's dense output, or None."""
        found = []
        for k in range(3):
            if k in self.held:
                continue
            bracket = self.gap_bracket(k, ta, ga, tb, gb, dense)
            if bracket is not None:
                f = lambda t, k=k: self.ch.heights(dense(t)[:3])[k]  # noqa: E731
                found.append(_Event(self.root(f, *bracket), "gap", k))
        for j, k in enumerate(self.held):
            if ga["lam"][j] > 0.0 and gb["lam"][j] <= 0.0:
                def f(t, j=j):
                    y = dense(t)
                    return self.ch.constrained_acceleration(t, y[:3], y[3:], self.held)[1][j]
                found.append(_Event(self.root(f, ta, tb), "release", k))
        return min(found, key=lambda ev: ev.tau) if found else None

    def root(self, f, a, b):
        fa, fb = f(a), f(b)
        if fb == 0.0:
            return b
        if fa * fb > 0.0:  # bracket lost to round-off: take the endpoint with the smaller value
            return a if abs(fa) < abs(fb) else b
        return brentq(f, a, b, xtol=self.xtol, rtol=4 * np.finfo(float).eps, maxiter=200)

    def gap_bracket(self, k, ta, ga, tb, gb, dense):
        """A bracket (a, b) of the first downward zero of h_k in (ta, tb], or None.

        A gap that starts the segment at ~0 moving away ("fresh") counts as positive at ta.
        Double crossings inside a step (grazing) are caught by a cubic Hermite model of
        h_k from the end values and rates, confirmed on the dense output.
        """
        h_a, h_b = ga["h"][k], gb["h"][k]
        fresh = k in self.fresh
        dt = tb - ta
        # cubic Hermite model in s in [0, 1] (rates d h / d tau * dt)
        d_a, d_b = ga["hdot"][k] * self.alpha * dt, gb["hdot"][k] * self.alpha * dt
        # a fresh gap starts at ~0 moving away: only a dip below -gap_tol is suspicious
        margin = -self.gap_tol if fresh else self.gap_tol
        suspicious = h_b <= 0.0 or _hermite_min(h_a, d_a, h_b, d_b) <= margin
        if not suspicious:
            return None
        if not fresh and h_b <= 0.0 and h_a > 0.0 and d_a < 0.0 and d_b < 0.0 \
                and _hermite_min(h_a, d_a, h_b, d_b) >= h_b:
            return ta, tb  # the ordinary monotone crossing
        ts = np.linspace(ta, tb, 17)
        inner = dense(ts[1:-1])  # (6, 15)
        hs = np.array([h_a] + [self.ch.heights(inner[:3, i])[k] for i in range(15)] + [h_b])
        positive = False if fresh else (h_a > 0.0)
        for i in range(1, len(ts)):
            if positive and hs[i] <= 0.0:
                return ts[i - 1], ts[i]
            if hs[i] > _POSITIVE:
                positive = True
        if fresh and h_b < -self.gap_tol:
            # no positive sample: the flight is shorter than ~dt/16; look near the apex
            acc = self.free_gap_acceleration(ta, dense(ta), k)
            hdot0 = ga["hdot"][k]
            if acc < 0.0 and hdot0 > 0.0:
                t_apex = ta + hdot0 / -acc / self.alpha
                first_neg = ts[int(np.argmax(hs[1:] <= 0.0)) + 1]
                if ta < t_apex < first_neg and self.ch.heights(dense(t_apex)[:3])[k] > 0.0:
                    return t_apex, first_neg
            raise _Stop(Status.ENGINE_FAILURE,
                        f"pinocchio: constraint {k + 1} penetrates the wall right after "
                        f"t = {self.t_nd(ta):.12g} (h{k + 1} = {h_b:.3g}); the step was too "
                        "long to resolve the flight")
        return None

    # -- discontinuities ------------------------------------------------------
    def impact(self, k):
        """Impact of gap k at the current state (Eq. 20-23), or, by the rattling rule, entry
        into persistent contact (recorded as an impact too, with the normal rate zeroed)."""
        tau, y = self.tau, self.y
        t = self.t_nd(tau)
        _, hdot, _ = self.gap_values(y)
        x_minus = self.eng.to_external(y)
        if abs(hdot[k]) < self.v_stick and self.free_gap_acceleration(tau, y, k) < 0.0:
            self.enter_contact(k)
        else:
            v_minus = y[3:].copy()
            rows = self.held + [k]
            v_plus, lam = self.ch.impulse(y[:3], v_minus, rows, self.e)
            # a held point that the impulse would pull off the wall is released
            while len(rows) > 1 and np.any(lam[:-1] < 0.0):
                j = int(np.argmin(lam[:-1]))
                self.close_contact(rows[j])
                rows.pop(j)
                v_plus, lam = self.ch.impulse(y[:3], v_minus, rows, self.e)
            self.y = np.concatenate((y[:3], v_plus))
        x_plus = self.eng.to_external(self.y)
        self.impacts.append(Impact(t=t, constraint=k + 1, psi=x_minus[:3].copy(),
                                   dpsi_minus=x_minus[3:].copy(), dpsi_plus=x_plus[3:].copy()))
        self.count_impact(t, k)

    def count_impact(self, t, k):
        self.recent.append(t)
        while self.recent and self.recent[0] < t - self.window * self.alpha:
            self.recent.popleft()
        if len(self.recent) > self.max_events:
            raise _Stop(Status.MAX_EVENTS,
                        f"pinocchio: more than {self.max_events} impacts within one step "
                        f"({self.window * self.alpha:.3g}) at t = {t:.12g}, constraint {k + 1} "
                        f"(point O{k + 2})")

    def enter_contact(self, k):
        t = self.t_nd(self.tau)
        if not self.allow_contact:
            raise _Stop(Status.IMPACT_ACCUMULATION,
                        f"pinocchio: impacts accumulate at t = {t:.12g} on constraint {k + 1} "
                        f"(point O{k + 2} resting on the wall) and persistent contact is disabled")
        rows = self.held + [k]
        v_plus, lam = self.ch.impulse(self.y[:3], self.y[3:], rows, 0.0)
        self.y = np.concatenate((self.y[:3], v_plus))
        self.held = rows
        self.held_since[k] = t
        self.stats["contact_phases"] += 1
        # a held point with a negative multiplier leaves at once
        _, lam = self.ch.constrained_acceleration(self.tau, self.y[:3], self.y[3:], self.held)
        for j in sorted(np.flatnonzero(lam < 0.0), reverse=True):
            if len(self.held) > 1:
                self.close_contact(self.held[j])

    def close_contact(self, k):
        self.held.remove(k)
        self.contacts.append(ContactPhase(t_start=self.held_since.pop(k), t_end=self.t_nd(self.tau),
                                          constraint=k + 1))
        self.fresh.add(k)

    def release(self, k):
        self.close_contact(k)
        self.just_released.add(k)

    def project(self):
        """Put the held points back on the wall (position and velocity), one Newton step."""
        self.stats["projections"] += 1
        q, v = self.y[:3].copy(), self.y[3:].copy()
        M = self.ch.mass_matrix(q)
        for _ in range(2):
            h, _, Jn = self.ch.gaps(q, v)
            J = Jn[self.held]
            W = np.linalg.solve(M, J.T)
            q = q - W @ np.linalg.solve(J @ W, h[self.held] * self.ch.l1)
        _, _, Jn = self.ch.gaps(q, v)
        J = Jn[self.held]
        W = np.linalg.solve(M, J.T)
        v = v - W @ np.linalg.solve(J @ W, J @ v)
        self.y = np.concatenate((q, v))


class _LazyDense:
    """The last step's dense output, built on first use (most steps need none)."""

    def __init__(self, solver):
        self.solver, self.sol = solver, None

    def __call__(self, t):
        if self.sol is None:
            self.sol = self.solver.dense_output()
        return self.sol(t)


def _hermite_min(h0, d0, h1, d1) -> float:
    """Minimum over s in [0, 1] of the cubic with values h0, h1 and slopes d0, d1."""
    # p(s) = a s^3 + b s^2 + d0 s + h0
    a = 2 * h0 - 2 * h1 + d0 + d1
    b = -3 * h0 + 3 * h1 - 2 * d0 - d1
    cands = [0.0, 1.0]
    if abs(a) > 1e-300:
        disc = b * b - 3 * a * d0
        if disc >= 0:
            r = math.sqrt(disc)
            cands += [(-b + r) / (3 * a), (-b - r) / (3 * a)]
    elif abs(b) > 1e-300:
        cands.append(-d0 / (2 * b))
    vals = [((a * s + b) * s + d0) * s + h0 for s in cands if 0.0 <= s <= 1.0]
    return min(vals)
