"""The stepper of exudyn-redundant: ``ObjectRigidBody2D`` + ``ObjectJointRevolute2D`` on
Exudyn's implicit trapezoidal rule with index-2 constraints (TrapezoidalIndex2 setting of
``MainSolverImplicitSecondOrder``); the rigid wall's joints on a second copy of the system.

Coordinates q = (x_ci, y_ci, φ_i) per rod (φ_i = ψ_i, centres of mass from
:func:`~.build.chain_points`).  The joint constraints C(q) = 0 (their Jacobian C_q from
``ComputeJacobianAE``, the velocity products (C_q)' q' from the joint points' accelerations at
q'' = 0) and, for held points, the wall joints h_k = 0 (Jacobian rows w_k = ∂y(O_{k+2})/∂q from
the point markers, velocity products from the points' accelerations) enter one KKT system

    [M    C_qᵀ  W_Hᵀ] [q'']   [ f    ]
    [C_q  0     0   ] [μ  ] = [ -γ_C ]
    [W_H  0     0   ] [ν  ]   [ -γ_W ]        (Exudyn's convention: M q'' + C_qᵀ λ = f),

whose solution is the consistent start of a Newmark step after a restart, an impact or a new
held set; the wall's normal forces are N_H = -ν (Exudyn's joint multipliers once it steps).

Two systems, identical but for the wall: free motion runs on the chain alone (inactive wall
joints would still be unknowns of every Newton step, 24 instead of 15, for multipliers that
stay zero: the same trajectory, 40 % dearer), a held set on the chain with its wall joints
(:func:`~.build.add_wall_joints`); the state moves between the two at :meth:`hold`.  Newton
updates its Jacobian at every step (``modifiedNewtonJacUpdatePerStep``), as it does when it
is called step by step, so a chunk of steps (:mod:`.chunks`) takes the same iterations.
"""
from __future__ import annotations

import exudyn as exu
import numpy as np

from mbxval.reference.results import EngineError

from .build import RedundantModel, chain_points, simulation_settings
from .chunks import Record
from .steppers import _Common

__all__ = ["RedundantStepper"]

_POS = exu.OutputVariableType.Position
_VEL = exu.OutputVariableType.Velocity
_ACC = exu.OutputVariableType.Acceleration
_JAC = exu.ComputeItemType.PositionJacobian

#: a recorded chunk is not projected (:meth:`RedundantStepper._project`) after every step, so
#: its points sit off the projected trajectory by the joints' position residual, which the
#: index-2 steps leave at ~1e-7 l1 per step and which stays below ~1e-5 over a chunk (the
#: projection at a chunk's end moved a gap by at most 1.6e-5 l1 on the built-in scenarios):
#: gaps below this are looked at step by step, so a chunk only ends (and is projected) with
#: every gap well above what the projection can move
CHUNK_MARGIN = 1e-3


class RedundantStepper(_Common):
    """Implicit trapezoidal rule with index-2 constraints on a :class:`RedundantModel`.

    The Newmark/trapezoidal step uses the accelerations of the current state, so a snapshot
    keeps (q, q', q'', λ) and a restart or an impact recomputes consistent accelerations and
    multipliers from the KKT system (:meth:`_consistent_accelerations`).  Held points
    (:meth:`hold`) are integrated on ``held_model`` (the same chain with its wall joints) with
    their joints active; held phases run on the same step h.
    """

    chunk_margin = CHUNK_MARGIN

    def __init__(self, model: RedundantModel, scaling, h: float, *, newton_rtol: float = 1e-10,
                 project: bool = True, engine: str = "exudyn-redundant", held_model: RedundantModel | None = None):
        self._init_common(model, scaling, h, engine)
        self.project = project
        self._free = self._system(model, newton_rtol)
        self._held_sys = self._system(held_model, newton_rtol) if held_model is not None and held_model.walls \
            else None
        self.n = self.solver.GetODE2size()
        self.ltg = model.ltg
        # AE rows of the revolute joints (2 each; the same in both systems: the wall joints
        # come after them) and the y row of each wall joint
        self.joint_rows = np.concatenate([self.sd.GetObjectLTGAE(j) for j in model.joints]).astype(int)
        self.nae = len(self.joint_rows)
        self._walls, self._wall_rows, self._flags = [], [], []
        if self._held_sys is not None:
            hsd = held_model.mbs.systemData
            self._walls = list(held_model.walls)
            self._wall_rows = [hsd.GetObjectLTGAE(w)[1] for w in held_model.walls]
            self._flags = [False] * len(held_model.walls)
        self.recorders = model.recorders
        self._recording = self.ss.solution.sensors  # (a reference into the free system's ss)
        self.stats.update({"newton_iterations": 0})
        self._signs = self._constraint_signs()

    def _system(self, model, newton_rtol):
        ss = simulation_settings("trapezoidal", self.H, newton_rtol=newton_rtol, newton_atol=newton_rtol * 1e-2)
        ss.timeIntegration.newton.modifiedNewtonJacUpdatePerStep = True
        solver = exu.MainSolverImplicitSecondOrder()
        if not solver.InitializeSolver(model.mbs, ss):
            raise EngineError(f"{self.engine}: Exudyn's implicit solver did not initialise")
        if model is self.model:
            self.solver, self.ss = solver, ss
        return (model, model.mbs, model.mbs.systemData, solver, ss)

    @property
    def can_hold(self) -> bool:
        return self._held_sys is not None

    # -- coordinates -------------------------------------------------------------
    def _coordinates(self, x):
        ph = self.model.physical
        psi, w = x[:3], x[3:] * self.a1
        c, v = chain_points(ph, psi, w)
        q, qd = np.zeros(self.n), np.zeros(self.n)
        for i in range(3):
            q[self.ltg[i]] = (c[i, 0], c[i, 1], psi[i])
            qd[self.ltg[i]] = (v[i, 0], v[i, 1], w[i])
        return q, qd

    def set_state(self, x, t):
        self._switch(())
        q, qd = self._coordinates(np.asarray(x, float))
        self.sd.SetODE2Coordinates(list(q))
        self.sd.SetODE2Coordinates_t(list(qd))
        self._set_time(t)
        self._consistent_accelerations()

    def hold(self, H):
        """Hold the points H (0-based) on the wall from the current state (H empty: free)."""
        sd = self.sd
        q, qd, t = sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t(), self.t
        self._switch(H)
        if self.sd is not sd:
            self.sd.SetODE2Coordinates(q)
            self.sd.SetODE2Coordinates_t(qd)
            self._set_time(t)
        if self.held:
            self._project_wall(force=True)
        self._consistent_accelerations()

    def state(self) -> np.ndarray:
        q = np.array(self.sd.GetODE2Coordinates())
        qd = np.array(self.sd.GetODE2Coordinates_t())
        phi = self.ltg[:, 2]
        return np.concatenate([q[phi], qd[phi] / self.a1])

    def snapshot(self):
        sd = self.sd
        return (self.held, sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t(), sd.GetODE2Coordinates_tt(),
                sd.GetAECoordinates(), self.t)

    def restore(self, snap):
        H, q, qd, qdd, lam, t = snap
        if H != self.held:
            self._switch(H)
        sd = self.sd
        sd.SetODE2Coordinates(q)
        sd.SetODE2Coordinates_t(qd)
        sd.SetODE2Coordinates_tt(qdd)
        sd.SetAECoordinates(lam)
        self._set_time(t)

    def advance(self, t: float):
        before = self.solver.it.newtonStepsCount
        self._solve_to(t)
        self.stats["newton_iterations"] += self.solver.it.newtonStepsCount - before
        if self.held:
            self._count("held_steps")
        if self.project:
            self._project()
        if self.held:
            self._project_wall()

    # -- chunks (:mod:`.chunks`) --------------------------------------------------------
    def record(self, times) -> Record:
        rec = super().record(times)
        self.stats["newton_iterations"] += self.solver.it.newtonStepsCount  # counted from InitializeSolver
        return rec

    def _row_state(self, rec: Record, j: int) -> np.ndarray:
        phi = self.ltg[:, 2]
        return np.concatenate([rec.q[j, phi], rec.qd[j, phi] / self.a1])

    def after_chunk(self, quiet: bool):
        """A chunk is projected once, where it ends with every step kept; otherwise the
        step-by-step path starts from the recorded state (and projects after every step)."""
        if quiet and self.project:
            self._project()

    def _project(self):
        """Put the centres of mass back on the joints, keeping φ and φ'.

        The index-2 formulation enforces the joints on velocity level only, so their
        position residual drifts (O(h²) per unit time, ~1e-5 l1 after 30 time units at
        h = 2π/1000, growing linearly, faster with impacts).  Rebuilding x_c, y_c and their
        rates from (φ, φ') -- coordinate partitioning with the rotations as the independent
        set -- removes the drift; it changes the step by O(drift), so the method stays
        second order, and the gaps read from the markers agree with the angles returned.
        The accelerations of the step are kept (they enter the next trapezoidal step).
        """
        q = np.array(self.sd.GetODE2Coordinates())
        qd = np.array(self.sd.GetODE2Coordinates_t())
        phi = self.ltg[:, 2]
        c, v = chain_points(self.model.physical, q[phi], qd[phi])
        for i in range(3):
            q[self.ltg[i, :2]] = c[i]
            qd[self.ltg[i, :2]] = v[i]
        self.sd.SetODE2Coordinates(list(q))
        self.sd.SetODE2Coordinates_t(list(qd))

    def _project_wall(self, force: bool = False):
        """Put the held points back on the wall once they drift by ``drift_tol`` (any drift
        with ``force``; the wall joints drift like the others): a
        mass-weighted least-norm correction along [C_q; W_H] (Exudyn's Jacobians) with the
        joints' residual taken as zero, then the joints rebuilt from φ (:meth:`_project`);
        twice, then the same for the rates."""
        H = list(self.held)
        g = np.array([self.mbs.GetMarkerOutput(self.model.points[k], _POS)[1] + self.depth for k in H])
        if not force and np.max(np.abs(g)) <= self.drift_tol * self.l1:
            return
        for _ in range(2):
            g = np.array([self.mbs.GetMarkerOutput(self.model.points[k], _POS)[1] + self.depth for k in H])
            if np.max(np.abs(g)) < 1e-15 * self.l1:
                break
            M, _ = self.mass_and_rhs()
            A = np.vstack([self.constraint_jacobian(), self._normals(H)])
            q = np.array(self.sd.GetODE2Coordinates())
            self.sd.SetODE2Coordinates(list(q + self._wall_projection(M, A, np.r_[np.zeros(self.nae), g])))
            self._project()
        M, _ = self.mass_and_rhs()
        A = np.vstack([self.constraint_jacobian(), self._normals(H)])
        qd = np.array(self.sd.GetODE2Coordinates_t())
        self.sd.SetODE2Coordinates_t(list(qd + self._wall_projection(M, A, A @ qd)))
        self._project()

    # -- constraint algebra --------------------------------------------------------
    def constraint_jacobian(self) -> np.ndarray:
        """C_q of the revolute joints, shape (6, nODE2), from ComputeJacobianAE.

        ComputeJacobianAE only writes the constraint blocks of the system Jacobian, so
        ComputeJacobianODE2RHS(mbs, 0, 0, 0) first clears whatever a previous factorisation
        left there.
        """
        self.solver.ComputeJacobianODE2RHS(self.mbs, 0.0, 0.0, 0.0)
        self.solver.ComputeJacobianAE(self.mbs, 1.0, 0.0, 0.0, False)
        jac = np.array(self.solver.GetSystemJacobian())
        return jac[self.n + self.joint_rows, :self.n]

    def _body_acceleration(self, body, local) -> np.ndarray:
        return np.array(self.mbs.GetObjectOutputBody(body, _ACC, local))[:2]

    def _point_velocity_products(self) -> np.ndarray:
        """(d/dt C_q) q' of each joint, shape (6,): the joint points' accelerations at q'' = 0."""
        qdd = self.sd.GetODE2Coordinates_tt()
        self.sd.SetODE2Coordinates_tt([0.0] * self.n)
        out = []
        for j, (ba, la, bb, lb) in enumerate(self.model.joint_pairs):
            acc = self._body_acceleration(bb, lb)
            if ba is not None:
                acc = acc - self._body_acceleration(ba, la)
            out.append(self._signs[j] * acc)
        self.sd.SetODE2Coordinates_tt(qdd)
        return np.concatenate(out)

    def _gammas(self, points) -> np.ndarray:
        """The contact points' y accelerations at q'' = 0 (Exudyn's body accelerations)."""
        qdd = self.sd.GetODE2Coordinates_tt()
        self.sd.SetODE2Coordinates_tt([0.0] * self.n)
        out = np.array([self._body_acceleration(self.model.bodies[k], self.model.point_locals[k])[1]
                        for k in points])
        self.sd.SetODE2Coordinates_tt(qdd)
        return out

    def _constraint_signs(self):
        """Orientation of each joint's two constraint rows relative to p_b - p_a (read once
        from C_q q' against the marker velocities at a random velocity)."""
        q0, qd0 = self.sd.GetODE2Coordinates(), self.sd.GetODE2Coordinates_t()
        rng = np.random.default_rng(0)
        self.sd.SetODE2Coordinates_t(list(rng.normal(size=self.n)))
        Cq = self.constraint_jacobian()
        qd = np.array(self.sd.GetODE2Coordinates_t())
        signs = []
        for j, (ba, la, bb, lb) in enumerate(self.model.joint_pairs):
            v = np.array(self.mbs.GetObjectOutputBody(bb, _VEL, lb))[:2]
            if ba is not None:
                v = v - np.array(self.mbs.GetObjectOutputBody(ba, _VEL, la))[:2]
            row = Cq[2 * j:2 * j + 2] @ qd
            if np.allclose(row, v, rtol=1e-9, atol=1e-12):
                signs.append(1.0)
            elif np.allclose(row, -v, rtol=1e-9, atol=1e-12):
                signs.append(-1.0)
            else:
                raise EngineError(f"{self.engine}: joint {j + 1}: Exudyn's constraint Jacobian is not "
                                  "the difference of the joint points' Jacobians")
        self.sd.SetODE2Coordinates(q0)
        self.sd.SetODE2Coordinates_t(qd0)
        return signs

    def _consistent_accelerations(self):
        """Solve the KKT system of the module docstring and store q'', μ and ν."""
        qdd, mu, nu = self._kkt_full(self.held)
        self.sd.SetODE2Coordinates_tt(list(qdd))
        ae = np.zeros(len(self.sd.GetAECoordinates()))
        ae[self.joint_rows] = mu
        for k, value in zip(self.held, nu):
            ae[self._wall_rows[k]] = value
        self.sd.SetAECoordinates(list(ae))

    def _consistent(self):
        self._consistent_accelerations()

    def _after_velocity_jump(self):
        self._consistent_accelerations()

    def _kkt_full(self, H):
        M, f = self.mass_and_rhs()
        Cq = self.constraint_jacobian()
        rows = [Cq]
        rhs = [f, -self._point_velocity_products()]
        if H:
            rows.append(self._normals(H))
            rhs.append(-self._gammas(H))
        A = np.vstack(rows)
        m = A.shape[0]
        K = np.block([[M, A.T], [A, np.zeros((m, m))]])
        sol = np.linalg.solve(K, np.concatenate(rhs))
        return sol[:self.n], sol[self.n:self.n + self.nae], sol[self.n + self.nae:]

    def _kkt(self, H):
        qdd, _, nu = self._kkt_full(tuple(H))
        return qdd, nu

    def accelerations(self):
        """Constrained accelerations q'' (nODE2,) and joint multipliers λ (6,) at the current
        state with the held points held."""
        qdd, mu, _ = self._kkt_full(self.held)
        return qdd, mu

    def _free_accelerations(self):
        return self.accelerations()[0]

    def normal(self, i: int) -> np.ndarray:
        """∂y(O_{i+2})/∂q over all ODE2 coordinates, shape (nODE2,)."""
        J = np.array(self.mbs.ComputeItem(self.model.points[i], _JAC))
        w = np.zeros(self.n)
        w[self.ltg[i]] = J[1, :3]
        return w

    def _solve_percussion(self, A, e, v):
        """The bordered KKT system of :meth:`apply_impact` for a set of normals (conditioned
        the same way: each normal replaced by its unit complement to the joint reactions)."""
        M, _ = self.mass_and_rhs()
        Cq = self.constraint_jacobian()
        W = self._normals(A)
        Minv_CqT = np.linalg.solve(M, Cq.T)
        Wp = W - (Cq.T @ np.linalg.solve(Cq @ Minv_CqT, Minv_CqT.T @ W.T)).T
        scale = np.linalg.norm(Wp, axis=1)
        Wh = Wp / scale[:, None]
        n, m, a = self.n, self.nae, len(A)
        K = np.zeros((n + m + a, n + m + a))
        K[:n, :n] = M
        K[:n, n:n + m] = Cq.T
        K[n:n + m, :n] = Cq
        K[:n, n + m:] = -Wh.T
        K[n + m:, :n] = Wh
        rhs = np.concatenate([np.zeros(n), -Cq @ v, -(1.0 + e) * (Wh @ v)])
        sol = np.linalg.solve(K, rhs)
        return v + sol[:n], sol[n + m:] / scale

    def apply_impact(self, i: int, e: float):
        """Eq. 20-23 in redundant coordinates: the percussion acts along the contact normal w
        and the joint constraints (multipliers μ), and the post-impact velocity satisfies the
        joints and Newton's rule:

            [M    C_qᵀ  w] [Δq']   [ 0                ]
            [C_q  0     0] [ μ ] = [ -C_q q'-          ]
            [wᵀ   0     0] [ Λ ]   [ -(1+e) wᵀ q'-     ]

        On the constraint manifold q' = G θ' with C_q G = 0, so projecting the first row on G
        gives Gᵀ M G Δθ' = Gᵀ w Λ: exactly the minimal-coordinate rule with M_θ = Gᵀ M G and
        n = Gᵀ w.

        Conditioning: the part of w along the joint reactions C_qᵀ is taken up by μ and only
        n = Gᵀ w matters, which is small when the contact point barely moves normal to the wall
        (|∇h_i| = 1.4e-4 with rod 1 near the vertical).  With w itself the bordered system is
        then nearly singular (Δq' off by eps/|∇h_i|², 3e-9 relative at that state), so w is
        first replaced by its unit complement w⊥ = w - C_qᵀ (C_q M⁻¹ C_qᵀ)⁻¹ C_q M⁻¹ w
        (C_q M⁻¹ w⊥ = 0; w⊥ᵀ u = wᵀ u for every u with C_q u = 0, so the rule is unchanged):
        the error drops to eps/|∇h_i|.
        """
        v = np.array(self.sd.GetODE2Coordinates_t())
        vp, _ = self._solve_percussion((i,), np.array([e]), v)
        self.sd.SetODE2Coordinates_t(list(vp))
        self._consistent_accelerations()
        self.stats["impact_maps"] = self.stats.get("impact_maps", 0) + 1
