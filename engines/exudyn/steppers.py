"""Exudyn solvers driven step by step: the :class:`~.events.Stepper` of each engine.

A stepper owns one assembled Exudyn system and one *initialised* solver; a restart writes the
state into it (``systemData.SetODE2Coordinates``/``_t``, ``SetTime`` and the solver's
``it.currentTime``) instead of rebuilding anything, and a step is ``SolveSteps`` with
``it.endTime`` moved forward.  Conversions (scenario <-> engine), all in one place:

* time: τ = t / α1 (Eq. 16); rates: dψ/dτ = α1 dψ/dt (Eq. 17);
* minimal coordinates: θ = RELATIVE_INV ψ (θ1 = ψ1, θ2 = ψ2 - ψ1, θ3 = ψ3 - ψ2);
* redundant coordinates: (x_ci, y_ci, φ_i) with φ_i = ψ_i, centres of mass from
  :func:`~.build.chain_points`;
* gaps h_i = (y(O_{i+1}) + h) / l1 from Exudyn's marker positions, rates from its marker
  velocities, contact Jacobians from ``ComputeItem(marker, PositionJacobian)``.
"""
from __future__ import annotations

import numpy as np

import exudyn as exu

from mbxval.reference.results import EngineError

from .build import RELATIVE_INV, RedundantModel, TreeModel, chain_points, simulation_settings
from .events import Stepper

__all__ = ["TreeStepper", "RedundantStepper"]

_POS = exu.OutputVariableType.Position
_VEL = exu.OutputVariableType.Velocity
_ACC = exu.OutputVariableType.Acceleration
_JAC = exu.ComputeItemType.PositionJacobian


class _Common(Stepper):
    """Time bookkeeping and gap read-out shared by both steppers."""

    def _init_common(self, model, scaling, h: float, engine: str):
        self.model, self.mbs = model, model.mbs
        self.sd = model.mbs.systemData
        self.a1 = scaling.alpha1
        self.l1 = scaling.l1
        self.depth = model.physical.wall_depth
        self.h = float(h)
        self.H = self.h / self.a1  # physical lattice step
        self.engine = engine
        self.t = 0.0
        self.stats = {"solver_calls": 0}

    def reset_stats(self):
        """Zero the counters (at the start of each run)."""
        self.stats = {k: (v if k == "stages_per_step" else 0) for k, v in self.stats.items()}

    def _set_time(self, t: float):
        tau = t / self.a1
        self.sd.SetTime(tau)
        self.solver.it.currentTime = tau
        self.t = float(t)

    def _solve_to(self, t: float):
        self.solver.it.endTime = t / self.a1
        self.stats["solver_calls"] += 1
        if not self.solver.SolveSteps(self.mbs, self.ss):
            raise EngineError(f"{self.engine}: Exudyn's {self.solver.GetSolverName()} failed on the step "
                              f"to t = {t:.12g} ({self.solver.GetErrorString() or 'no message'})")
        self._set_time(t)  # the same clock as the driver, no accumulated round-off

    def gap_values(self) -> np.ndarray:
        return np.array([(self.mbs.GetMarkerOutput(m, _POS)[1] + self.depth) / self.l1
                         for m in self.model.points])

    def gap_rates(self) -> np.ndarray:
        return np.array([self.mbs.GetMarkerOutput(m, _VEL)[1] / (self.l1 * self.a1)
                         for m in self.model.points])

    def _gap_rate_at(self, i, q, qd) -> float:
        """dh_i/dt with the coordinates temporarily set to (q, qd)."""
        self.sd.SetODE2Coordinates(list(q))
        self.sd.SetODE2Coordinates_t(list(qd))
        return self.mbs.GetMarkerOutput(self.model.points[i], _VEL)[1] / (self.l1 * self.a1)

    def free_gap_acceleration(self, i: int) -> float:
        """d²h_i/dt² = d/dt (J_i q') of the free motion: J_i q'' exactly plus (dJ_i/dt) q' by a
        central difference of Exudyn's marker velocity along (q', q'') -- only its sign is used."""
        q = np.array(self.sd.GetODE2Coordinates())
        qd = np.array(self.sd.GetODE2Coordinates_t())
        qdd = self._free_accelerations()
        eps = 1e-6 / max(1.0, float(np.max(np.abs(qd))), float(np.max(np.abs(qdd))))
        plus = self._gap_rate_at(i, q + eps * qd, qd + eps * qdd)
        minus = self._gap_rate_at(i, q - eps * qd, qd - eps * qdd)
        self.sd.SetODE2Coordinates(list(q))
        self.sd.SetODE2Coordinates_t(list(qd))
        # per unit physical time -> per unit non-dimensional time
        return (plus - minus) / (2.0 * eps) / self.a1

    def mass_and_rhs(self):
        """Exudyn's mass matrix (n, n) and ODE2 right-hand side (n,) = generalized forces
        (``ComputeMassMatrix``, ``ComputeODE2RHS``) at the current state, physical units."""
        self.solver.ComputeMassMatrix(self.mbs)
        M = np.array(self.solver.GetSystemMassMatrix())
        self.solver.ComputeODE2RHS(self.mbs)
        f = np.array(self.solver.GetSystemResidual())
        n = M.shape[0]
        return M[:n, :n], f[:n]


class TreeStepper(_Common):
    """Explicit solver (RK44 fixed step, or DOPRI5 with error control and maximum step h) on a
    :class:`TreeModel`; used by exudyn-minimal and exudyn-penalty."""

    def __init__(self, model: TreeModel, scaling, h: float, integrator: str, *, rtol: float = 1e-10,
                 atol: float = 1e-12, engine: str = "exudyn"):
        self._init_common(model, scaling, h, engine)
        self.integrator = integrator
        # DOPRI5 measures the error of the physical coordinates and velocities (rad, rad/s):
        # atol on dψ/dt is atol * α1 on dψ/dτ; the smaller of the two keeps both
        self.ss = simulation_settings(integrator, self.H, rtol=rtol, atol=atol * min(1.0, self.a1))
        self.solver = exu.MainSolverExplicit()
        if not self.solver.InitializeSolver(self.mbs, self.ss):
            raise EngineError(f"{engine}: Exudyn's explicit solver did not initialise")
        self.adaptive = integrator == "dopri5"
        self._h_try = self.H
        self.stats.update({"exudyn_steps": 0, "rejected_steps": 0, "stages_per_step": self.solver.GetNumberOfStages()})

    def set_state(self, x, t):
        x = np.asarray(x, float)
        self.sd.SetODE2Coordinates(list(RELATIVE_INV @ x[:3]))
        self.sd.SetODE2Coordinates_t(list(RELATIVE_INV @ x[3:] * self.a1))
        self._set_time(t)
        self._h_try = self.H

    def state(self) -> np.ndarray:
        x = np.empty(6)
        x[:3] = np.cumsum(self.sd.GetODE2Coordinates())  # ψ = RELATIVE θ
        x[3:] = np.cumsum(self.sd.GetODE2Coordinates_t()) / self.a1
        return x

    def snapshot(self):
        return (self.sd.GetODE2Coordinates(), self.sd.GetODE2Coordinates_t(), self.t, self._h_try)

    def restore(self, snap):
        q, qd, t, h_try = snap
        self.sd.SetODE2Coordinates(q)
        self.sd.SetODE2Coordinates_t(qd)
        self._set_time(t)
        self._h_try = h_try

    def advance(self, t: float):
        it = self.solver.it
        if self.adaptive:
            interval = (t - self.t) / self.a1
            it.initialStepSize = min(self._h_try, interval)
            rejected = it.rejectedAutomaticStepSizeSteps
            self._solve_to(t)
            suggested = it.currentStepSize
            # a step clamped to the interval end says little about the next step size
            if interval >= self._h_try or suggested < interval:
                self._h_try = min(suggested, self.H)
            self.stats["rejected_steps"] += it.rejectedAutomaticStepSizeSteps - rejected
            self.stats["exudyn_steps"] += max(it.currentStepIndex - 1, 1)
        else:
            self._solve_to(t)
            self.stats["exudyn_steps"] += 1

    def _free_accelerations(self):
        M, f = self.mass_and_rhs()
        return np.linalg.solve(M, f)

    def mass_matrix(self) -> np.ndarray:
        """Exudyn's mass matrix in θ (physical, kg m²), shape (3, 3)."""
        self.solver.ComputeMassMatrix(self.mbs)
        return np.array(self.solver.GetSystemMassMatrix())[:3, :3]

    def normal(self, i: int) -> np.ndarray:
        """∂y(O_{i+2})/∂θ from Exudyn's marker Jacobian, shape (3,) [m/rad]."""
        return np.array(self.mbs.ComputeItem(self.model.points[i], _JAC))[1, :3]

    def apply_impact(self, i: int, e: float):
        """Eq. 20-23 in θ: θ'+ = θ'- - (1+e) (n·θ'-)/(nᵀM⁻¹n) M⁻¹n with Exudyn's mass matrix
        and n the marker Jacobian row (the rule is coordinate-invariant, so it is the same map
        as in ψ)."""
        M = self.mass_matrix()
        n = self.normal(i)
        v = np.array(self.sd.GetODE2Coordinates_t())
        w = np.linalg.solve(M, n)
        v = v - (1.0 + e) * (n @ v) / (n @ w) * w
        self.sd.SetODE2Coordinates_t(list(v))
        self.stats["impact_maps"] = self.stats.get("impact_maps", 0) + 1

    def effective_mass(self, i: int) -> float:
        """1/(nᵀM⁻¹n) [kg] of contact point i in the current configuration."""
        M = self.mass_matrix()
        n = self.normal(i)
        return 1.0 / float(n @ np.linalg.solve(M, n))


class RedundantStepper(_Common):
    """Implicit trapezoidal rule with index-2 constraints (Exudyn's TrapezoidalIndex2 setting
    of MainSolverImplicitSecondOrder) on a :class:`RedundantModel`.

    The Newmark/trapezoidal step uses the accelerations of the current state, so a snapshot
    keeps (q, q', q'', λ) and a restart or an impact recomputes consistent accelerations and
    multipliers from the KKT system (:meth:`_consistent_accelerations`).
    """

    def __init__(self, model: RedundantModel, scaling, h: float, *, newton_rtol: float = 1e-10,
                 project: bool = True, engine: str = "exudyn-redundant"):
        self._init_common(model, scaling, h, engine)
        self.project = project
        self.ss = simulation_settings("trapezoidal", self.H, newton_rtol=newton_rtol,
                                      newton_atol=newton_rtol * 1e-2)
        self.solver = exu.MainSolverImplicitSecondOrder()
        if not self.solver.InitializeSolver(self.mbs, self.ss):
            raise EngineError(f"{engine}: Exudyn's implicit solver did not initialise")
        self.n = self.solver.GetODE2size()
        self.nae = self.solver.GetAEsize()
        self.ltg = model.ltg
        self.stats.update({"newton_iterations": 0})
        self._signs = self._constraint_signs()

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
        q, qd = self._coordinates(np.asarray(x, float))
        self.sd.SetODE2Coordinates(list(q))
        self.sd.SetODE2Coordinates_t(list(qd))
        self._set_time(t)
        self._consistent_accelerations()

    def state(self) -> np.ndarray:
        q = np.array(self.sd.GetODE2Coordinates())
        qd = np.array(self.sd.GetODE2Coordinates_t())
        phi = self.ltg[:, 2]
        return np.concatenate([q[phi], qd[phi] / self.a1])

    def snapshot(self):
        sd = self.sd
        return (sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t(), sd.GetODE2Coordinates_tt(),
                sd.GetAECoordinates(), self.t)

    def restore(self, snap):
        q, qd, qdd, lam, t = snap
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
        if self.project:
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

    # -- constraint algebra --------------------------------------------------------
    def constraint_jacobian(self) -> np.ndarray:
        """C_q of the joints, shape (nAE, nODE2), from ComputeJacobianAE.

        ComputeJacobianAE only writes the constraint blocks of the system Jacobian, so
        ComputeJacobianODE2RHS(mbs, 0, 0, 0) first clears whatever a previous factorisation
        left there.
        """
        self.solver.ComputeJacobianODE2RHS(self.mbs, 0.0, 0.0, 0.0)
        self.solver.ComputeJacobianAE(self.mbs, 1.0, 0.0, 0.0, False)
        jac = np.array(self.solver.GetSystemJacobian())
        return jac[self.n:self.n + self.nae, :self.n]

    def _point_velocity_products(self) -> np.ndarray:
        """(d/dt C_q) q' of each joint, shape (nAE,): the joint points' accelerations at q'' = 0."""
        qdd = self.sd.GetODE2Coordinates_tt()
        self.sd.SetODE2Coordinates_tt([0.0] * self.n)
        out = []
        for j, (ba, la, bb, lb) in enumerate(self.model.joint_pairs):
            acc = np.array(self.mbs.GetObjectOutputBody(bb, _ACC, lb))[:2]
            if ba is not None:
                acc = acc - np.array(self.mbs.GetObjectOutputBody(ba, _ACC, la))[:2]
            out.append(self._signs[j] * acc)
        self.sd.SetODE2Coordinates_tt(qdd)
        return np.concatenate(out)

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
        """Solve [M C_qᵀ; C_q 0] [q''; λ] = [f; -(d/dt C_q) q'] and store q'', λ."""
        qdd, lam = self.accelerations()
        self.sd.SetODE2Coordinates_tt(list(qdd))
        self.sd.SetAECoordinates(list(lam))

    def accelerations(self):
        """Constrained accelerations q'' (nODE2,) and multipliers λ (nAE,) at the current state."""
        M, f = self.mass_and_rhs()
        Cq = self.constraint_jacobian()
        gamma = self._point_velocity_products()
        K = np.block([[M, Cq.T], [Cq, np.zeros((self.nae, self.nae))]])
        sol = np.linalg.solve(K, np.concatenate([f, -gamma]))
        return sol[:self.n], sol[self.n:]

    def _free_accelerations(self):
        return self.accelerations()[0]

    def normal(self, i: int) -> np.ndarray:
        """∂y(O_{i+2})/∂q over all ODE2 coordinates, shape (nODE2,)."""
        J = np.array(self.mbs.ComputeItem(self.model.points[i], _JAC))
        w = np.zeros(self.n)
        w[self.ltg[i]] = J[1, :3]
        return w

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
        M, _ = self.mass_and_rhs()
        Cq = self.constraint_jacobian()
        w = self.normal(i)
        Minv_CqT = np.linalg.solve(M, Cq.T)
        w = w - Cq.T @ np.linalg.solve(Cq @ Minv_CqT, Minv_CqT.T @ w)
        w = w / np.linalg.norm(w)
        v = np.array(self.sd.GetODE2Coordinates_t())
        n, m = self.n, self.nae
        K = np.zeros((n + m + 1, n + m + 1))
        K[:n, :n] = M
        K[:n, n:n + m] = Cq.T
        K[n:n + m, :n] = Cq
        K[:n, -1] = w
        K[-1, :n] = w
        rhs = np.concatenate([np.zeros(n), -Cq @ v, [-(1.0 + e) * (w @ v)]])
        dv = np.linalg.solve(K, rhs)[:n]
        self.sd.SetODE2Coordinates_t(list(v + dv))
        self._consistent_accelerations()
        self.stats["impact_maps"] = self.stats.get("impact_maps", 0) + 1
