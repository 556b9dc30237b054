"""Exudyn solvers driven step by step: the :class:`~.events.Stepper` of each engine.

A stepper owns assembled Exudyn systems and *initialised* solvers; a restart writes the state
into them (``systemData.SetODE2Coordinates``/``_t``, ``SetTime`` and the solver's
``it.currentTime``) instead of rebuilding anything, and a step is ``SolveSteps`` with
``it.endTime`` moved forward.  In free flight on a fixed step a stepper with recording
sensors (:mod:`.chunks`) also takes a whole chunk of lattice steps in one ``SolveSteps``
call (:meth:`_Common.record`, Exudyn storing the points' positions and the coordinates after
every step) and can be put back at any of its rows exactly (:meth:`_Common.restore_row`).
Conversions (scenario <-> engine), all in one place:

* time: τ = t / α1 (Eq. 16); rates: dψ/dτ = α1 dψ/dt (Eq. 17);
* minimal coordinates: θ = RELATIVE_INV ψ (θ1 = ψ1, θ2 = ψ2 - ψ1, θ3 = ψ3 - ψ2);
* redundant coordinates: (x_ci, y_ci, φ_i) with φ_i = ψ_i, centres of mass from
  :func:`~.build.chain_points` (:class:`~.redundant.RedundantStepper`);
* gaps h_i = (y(O_{i+1}) + h) / l1 from Exudyn's marker positions, rates from its marker
  velocities, contact Jacobians from ``ComputeItem(marker, PositionJacobian)``;
* wall forces: N_k = -λ_y of point k's wall joint (its ``Force`` output, newtons, see
  :func:`~.build.add_wall_joints`), non-dimensional N_k l1 / M1 (units of M1/l1, the
  multiplier of h_k = 0); percussions Λ_k [N s] -> Λ_k l1 α1 / M1.

Held points (persistent contact, CONTACT_RULE.md rule 2): :meth:`_Common.hold` switches the
integration to Exudyn's implicit trapezoidal rule with index-2 constraints
(``MainSolverImplicitSecondOrder``, TrapezoidalIndex2) with the held points' wall joints
active.  The joints are enforced on velocity level, so their position residual drifts
(O(h²) per unit time); after each held step the held points are put back on the wall by a
mass-weighted Newton projection with Exudyn's marker Jacobians (coordinate projection; it
changes the step by O(drift), so the method stays second order).  A restart or a velocity
jump recomputes consistent accelerations and multipliers from the KKT system

    [M    J_Hᵀ] [q'']   [ f      ]
    [J_H  0   ] [ν  ] = [ -γ_H   ]      (N_H = -ν; Exudyn's convention M q'' + C_qᵀ λ = f),

with Exudyn's mass matrix and right-hand side (``ComputeMassMatrix``, ``ComputeODE2RHS``),
marker Jacobians J and the points' accelerations at q'' = 0, γ = J' q' (Exudyn's
``SensorKinematicTree`` / body accelerations): the Newmark step starts from them.
"""
from __future__ import annotations

import math

import exudyn as exu
import numpy as np

from mbxval.reference.results import EngineError

from .build import RELATIVE_INV, TreeModel, simulation_settings
from .chunks import Record, read_record
from .contact import Stepper

__all__ = ["TreeStepper"]

_POS = exu.OutputVariableType.Position
_VEL = exu.OutputVariableType.Velocity
_ACC = exu.OutputVariableType.Acceleration
_FORCE = exu.OutputVariableType.Force
_JAC = exu.ComputeItemType.PositionJacobian


class _Common(Stepper):
    """Time bookkeeping, gap read-out and the wall's constraint algebra shared by both steppers.

    A subclass provides ``normal(i)`` (∂y(O_{i+2})/∂q, physical), ``_gammas(points)`` (the
    points' y accelerations at q'' = 0), ``_kkt(H)`` -> (q'', ν) and ``_solve_percussion``;
    for chunks (:mod:`.chunks`) ``recorders`` (the free system's recording sensors, None: no
    chunks), ``_recording`` (its ``solution.sensors`` settings) and ``_row_state``.
    """

    held: tuple = ()

    def _switch(self, H):
        """Make the free system (H empty) or the held system with the joints of H active current.

        A subclass keeps ``_free`` and ``_held_sys`` (None: no wall joints) as (model, mbs,
        systemData, solver, simulation settings), ``_walls`` (the held system's wall joints)
        and ``_flags`` (which of them are active)."""
        H = tuple(sorted(H))
        if H and self._held_sys is None:
            raise EngineError(f"{self.engine}: this stepper has no wall joints to hold a point")
        if H:
            mbs = self._held_sys[1]
            for k in range(len(self._walls)):
                if self._flags[k] != (k in H):
                    mbs.SetObjectParameter(self._walls[k], "activeConnector", k in H)
                    self._flags[k] = k in H
        self.model, self.mbs, self.sd, self.solver, self.ss = self._held_sys if H else self._free
        self.held = H

    def _init_common(self, model, scaling, h: float, engine: str):
        self.model, self.mbs = model, model.mbs
        self.sd = model.mbs.systemData
        self.a1 = scaling.alpha1
        self.l1 = scaling.l1
        self.M1 = scaling.M1
        self.depth = model.physical.wall_depth
        self.h = float(h)
        self.H = self.h / self.a1  # physical lattice step
        self.hs = self.h  # the step while points are held (non-dimensional)
        #: held points are projected back on the wall once they drift by this much (units of
        #: l1; the engines set 0.1 gap_tol)
        self.drift_tol = 1e-10
        self.engine = engine
        self.t = 0.0
        self.held = ()
        self.stats = {"solver_calls": 0}

    def reset_stats(self):
        """Zero the counters (at the start of each run)."""
        self.stats = {k: (v if k == "stages_per_step" else 0) for k, v in self.stats.items()}

    def _count(self, key: str, n: int = 1):
        self.stats[key] = self.stats.get(key, 0) + n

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

    # -- chunks of steps, recorded by Exudyn (:mod:`.chunks`) ----------------------------
    @property
    def can_record(self) -> bool:
        """Whether :meth:`record` can advance the current (free) state in a chunk."""
        return self.recorders is not None and not self.held

    def record(self, times) -> Record:
        """Advance from the lattice node ``times[0]`` (the current time) through the nodes
        ``times[1:]`` (steps of h) in one ``SolveSteps`` call with Exudyn recording every
        step; the solver is left at ``times[-1]``.  ``InitializeSolver`` empties the stores
        (and starts from the initial configuration: the current state is put back after it;
        the implicit solver's Newton iteration starts every step from zero multipliers, so
        the coordinates, rates and accelerations are its whole state).  The system is not
        projected inside a chunk (see :meth:`after_chunk`)."""
        sd, solver = self.sd, self.solver
        accelerations = self.recorders.orders == (0, 1, 2)
        q, qd = sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t()
        qdd = sd.GetODE2Coordinates_tt() if accelerations else None
        sensors = self._recording
        sensors.active = True
        try:
            if not solver.InitializeSolver(self.mbs, self.ss):
                raise EngineError(f"{self.engine}: Exudyn's {solver.GetSolverName()} did not initialise for a chunk")
            sd.SetODE2Coordinates(q)
            sd.SetODE2Coordinates_t(qd)
            if accelerations:
                sd.SetODE2Coordinates_tt(qdd)
            self._set_time(times[0])
            # steps of exactly H at the times τ0 + j H (Exudyn's clock without adaptive steps)
            # instead of a clock that adds H up step by step: the lattice to an ulp
            it = solver.it
            it.adaptiveStep = False
            it.startTime = times[0] / self.a1
            self._solve_to(times[-1])
        finally:
            sensors.active = False
            solver.it.adaptiveStep = True
        rec = read_record(self.mbs, self.recorders, times, self.depth, self.l1, self.engine)
        rec.state = lambda j: self._row_state(rec, j)
        stats = self.stats
        stats["chunks"] = stats.get("chunks", 0) + 1
        stats["chunk_steps"] = stats.get("chunk_steps", 0) + len(times) - 1
        return rec

    def restore_row(self, rec: Record, j: int):
        """Put the solver at row j of a chunk (the state Exudyn recorded there, exactly)."""
        self.sd.SetODE2Coordinates(list(rec.q[j]))
        self.sd.SetODE2Coordinates_t(list(rec.qd[j]))
        if rec.qdd is not None:
            self.sd.SetODE2Coordinates_tt(list(rec.qdd[j]))
        self._set_time(float(rec.t[j]))

    def _row_state(self, rec: Record, j: int) -> np.ndarray:
        """The scenario state x (6,) at row j of a chunk (what :meth:`state` gives there)."""
        raise NotImplementedError

    def gap_values(self) -> np.ndarray:
        return np.array([(self.mbs.GetMarkerOutput(m, _POS)[1] + self.depth) / self.l1
                         for m in self.model.points])

    def gap_value(self, i: int) -> float:
        """h_i alone (what a root search on one gap evaluates)."""
        return (self.mbs.GetMarkerOutput(self.model.points[i], _POS)[1] + self.depth) / self.l1

    def gap_rate(self, i: int) -> float:
        """dh_i/dt alone."""
        return self.mbs.GetMarkerOutput(self.model.points[i], _VEL)[1] / (self.l1 * self.a1)

    def gap_rates(self) -> np.ndarray:
        return np.array([self.mbs.GetMarkerOutput(m, _VEL)[1] / (self.l1 * self.a1)
                         for m in self.model.points])

    def _gap_rate_at(self, i, q, qd) -> float:
        """dh_i/dt with the coordinates temporarily set to (q, qd)."""
        self.sd.SetODE2Coordinates(list(q))
        self.sd.SetODE2Coordinates_t(list(qd))
        return self.mbs.GetMarkerOutput(self.model.points[i], _VEL)[1] / (self.l1 * self.a1)

    def mass_and_rhs(self):
        """Exudyn's mass matrix (n, n) and ODE2 right-hand side (n,) = generalized forces
        (``ComputeMassMatrix``, ``ComputeODE2RHS``; no constraint forces) at the current
        state, physical units."""
        self.solver.ComputeMassMatrix(self.mbs)
        M = np.array(self.solver.GetSystemMassMatrix())
        self.solver.ComputeODE2RHS(self.mbs)
        f = np.array(self.solver.GetSystemResidual())
        n = M.shape[0]
        return M[:n, :n], f[:n]

    # -- the wall: contact forces, held accelerations, percussions --------------------
    def _normals(self, points) -> np.ndarray:
        return np.array([self.normal(i) for i in points]).reshape(len(points), -1)

    def contact_forces(self) -> np.ndarray:
        """Normal forces N_k (3,) of the held points from Exudyn's wall joints (the Lagrange
        multipliers of its last step), non-dimensional (units of M1/l1); 0 for free points."""
        out = np.zeros(3)
        for k in self.held:
            out[k] = -self.mbs.GetObjectOutput(self._walls[k], _FORCE)[1] * self.l1 / self.M1
        return out

    def gap_accelerations(self, H=None):
        """(N_H, ḧ): the normal forces (len(H),) and gap accelerations d²h/dt² (3,) at the
        current state with the points H held (default: the held set), from the KKT system of
        the module docstring; non-dimensional.  The held set's ḧ_H is 0 (to round-off)."""
        H = self.held if H is None else tuple(H)
        qdd, nu = self._kkt(H)
        J = self._normals(range(3))
        hdd = (J @ qdd + self._gammas(range(3))) / (self.l1 * self.a1**2)
        return -nu * self.l1 / self.M1, hdd

    def free_gap_acceleration(self, i: int) -> float:
        """d²h_i/dt² of the motion with the held points held (all free: the free motion)."""
        return float(self.gap_accelerations()[1][i])

    def percussion(self, A, e):
        """The generalised Newton rule (Eq. 20-23) on the active set A (CONTACT_RULE.md rule 1):

            M Δq' = J_Aᵀ Λ_A,   J_A q'⁺ = -e J_A q'⁻   (e: one restitution per point of A)

        at the current state, *not applied*.  Returns (q'⁺ (n,), Λ_A (len(A),) non-dimensional,
        post-impact gap rates (3,)).  For one point it is the Eq. 22-23 map."""
        A = tuple(A)
        v = np.array(self.sd.GetODE2Coordinates_t())
        vp, lam = self._solve_percussion(A, np.asarray(e, float), v)
        rates = self._normals(range(3)) @ vp / (self.l1 * self.a1)
        return vp, lam * self.l1 * self.a1 / self.M1, rates

    def set_velocity(self, v):
        """Set the coordinates' rates (after a percussion); held: new consistent accelerations."""
        self.sd.SetODE2Coordinates_t(list(v))
        self._after_velocity_jump()

    def _after_velocity_jump(self):
        if self.held:
            self._consistent()

    def _consistent(self):
        """Consistent accelerations and multipliers of the held set (KKT), into Exudyn's state."""
        qdd, nu = self._kkt(self.held)
        self.sd.SetODE2Coordinates_tt(list(qdd))
        ae = np.array(self.sd.GetAECoordinates())
        for k in range(3):
            ae[self._wall_rows[k]] = 0.0
        for k, value in zip(self.held, nu):
            ae[self._wall_rows[k]] = value
        self.sd.SetAECoordinates(list(ae))

    def _delassus_solve(self, M, W, rhs, v):
        """Λ with (W M⁻¹ Wᵀ) Λ = rhs - W v and q'⁺ = v + M⁻¹ Wᵀ Λ (no other constraints)."""
        MinvWt = np.linalg.solve(M, W.T)
        lam = np.linalg.solve(W @ MinvWt, rhs - W @ v)
        return v + MinvWt @ lam, lam

    def _wall_projection(self, M, W, residual):
        """The mass-weighted least-norm correction -M⁻¹Wᵀ(W M⁻¹ Wᵀ)⁻¹ residual."""
        MinvWt = np.linalg.solve(M, W.T)
        return -MinvWt @ np.linalg.solve(W @ MinvWt, residual)


class TreeStepper(_Common):
    """Explicit solver (RK44 fixed step, or DOPRI5 with error control and maximum step h) on a
    :class:`TreeModel`; used by exudyn-minimal and exudyn-penalty.

    With ``held_model`` (the same chain built with its wall joints, :func:`~.build.build_tree`
    ``wall_joints=True``) a held set is integrated on that second system by Exudyn's implicit
    trapezoidal rule (index 2) with ``substeps`` steps per lattice step (the explicit solvers
    take no joints); the state moves between the two systems at :meth:`hold`.
    """

    def __init__(self, model: TreeModel, scaling, h: float, integrator: str, *, rtol: float = 1e-10,
                 atol: float = 1e-12, engine: str = "exudyn", held_model: TreeModel | None = None,
                 substeps: int = 8, newton_rtol: float = 1e-10):
        self._init_common(model, scaling, h, engine)
        self.integrator = integrator
        # DOPRI5 measures the error of the physical coordinates and velocities (rad, rad/s):
        # atol on dψ/dt is atol * α1 on dψ/dτ; the smaller of the two keeps both
        self.ss = simulation_settings(integrator, self.H, rtol=rtol, atol=atol * min(1.0, self.a1))
        # the free system's accelerations are never read (the contact algebra computes its own
        # from Exudyn's mass matrix and right-hand side): no extra right-hand side per step
        self.ss.timeIntegration.explicit.computeEndOfStepAccelerations = False
        # chunks need a fixed step (DOPRI5 steps would not fall on the lattice nodes)
        self.recorders = model.recorders if integrator == "rk4" else None
        self._recording = self.ss.solution.sensors  # (a reference into ss)
        self.solver = exu.MainSolverExplicit()
        if not self.solver.InitializeSolver(self.mbs, self.ss):
            raise EngineError(f"{engine}: Exudyn's explicit solver did not initialise")
        self.adaptive = integrator == "dopri5"
        self._h_try = self.H
        self.stats.update({"exudyn_steps": 0, "rejected_steps": 0, "stages_per_step": self.solver.GetNumberOfStages()})
        self._free = (model, self.mbs, self.sd, self.solver, self.ss)
        self._held_sys = None
        self.substeps = int(substeps)
        self.hs = self.h / self.substeps  # the held phases' step (non-dimensional)
        if held_model is not None and held_model.walls:
            hss = simulation_settings("trapezoidal", self.H / self.substeps, newton_rtol=newton_rtol,
                                      newton_atol=newton_rtol * 1e-2)
            hsolver = exu.MainSolverImplicitSecondOrder()
            if not hsolver.InitializeSolver(held_model.mbs, hss):
                raise EngineError(f"{engine}: Exudyn's implicit solver did not initialise")
            hsd = held_model.mbs.systemData
            self._held_sys = (held_model, held_model.mbs, hsd, hsolver, hss)
            self._walls = held_model.walls
            self._wall_rows = [hsd.GetObjectLTGAE(w)[1] for w in held_model.walls]
            self._flags = [False, False, False]

    @property
    def can_hold(self) -> bool:
        return self._held_sys is not None

    def set_state(self, x, t):
        self._switch(())
        x = np.asarray(x, float)
        self.sd.SetODE2Coordinates(list(RELATIVE_INV @ x[:3]))
        self.sd.SetODE2Coordinates_t(list(RELATIVE_INV @ x[3:] * self.a1))
        self._set_time(t)
        self._h_try = self.H

    def hold(self, H):
        """Hold the points H (0-based) on the wall from the current state (H empty: free)."""
        q, qd, t = self.sd.GetODE2Coordinates(), self.sd.GetODE2Coordinates_t(), self.t
        self._switch(H)
        self.sd.SetODE2Coordinates(q)
        self.sd.SetODE2Coordinates_t(qd)
        self._set_time(t)
        self._h_try = self.H
        if self.held:
            self._project(force=True)
            self._consistent()

    def state(self) -> np.ndarray:
        x = np.empty(6)
        x[:3] = np.cumsum(self.sd.GetODE2Coordinates())  # ψ = RELATIVE θ
        x[3:] = np.cumsum(self.sd.GetODE2Coordinates_t()) / self.a1
        return x

    def snapshot(self):
        if self.held:
            sd = self.sd
            return (self.held, sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t(), sd.GetODE2Coordinates_tt(),
                    sd.GetAECoordinates(), self.t, self._h_try)
        return ((), self.sd.GetODE2Coordinates(), self.sd.GetODE2Coordinates_t(), None, None, self.t, self._h_try)

    def _row_state(self, rec: Record, j: int) -> np.ndarray:
        x = np.empty(6)
        x[:3] = np.cumsum(rec.q[j])
        x[3:] = np.cumsum(rec.qd[j]) / self.a1
        return x

    def restore_row(self, rec: Record, j: int):
        super().restore_row(rec, j)
        self._h_try = self.H

    def restore(self, snap):
        H, q, qd, qdd, ae, t, h_try = snap
        if H != self.held:
            self._switch(H)
        self.sd.SetODE2Coordinates(q)
        self.sd.SetODE2Coordinates_t(qd)
        if H:
            self.sd.SetODE2Coordinates_tt(qdd)
            self.sd.SetAECoordinates(ae)
        self._set_time(t)
        self._h_try = h_try

    def advance(self, t: float):
        it = self.solver.it
        if self.held:
            before = it.newtonStepsCount
            self._solve_to(t)
            self._count("held_steps")
            self._count("newton_iterations", it.newtonStepsCount - before)
            self._project()
        elif self.adaptive:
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

    def _gammas(self, points) -> np.ndarray:
        """The points' y accelerations at q'' = 0 (J' q', m/s²) from Exudyn's SensorKinematicTree
        on the held system (the current coordinates copied there when free)."""
        if self._held_sys is None:
            raise EngineError(f"{self.engine}: no acceleration sensors (no wall joints)")
        hm, _, hsd = self._held_sys[:3]
        qdd = hsd.GetODE2Coordinates_tt()
        if not self.held:
            hsd.SetODE2Coordinates(self.sd.GetODE2Coordinates())
            hsd.SetODE2Coordinates_t(self.sd.GetODE2Coordinates_t())
        hsd.SetODE2Coordinates_tt([0.0] * 3)
        out = np.array([hm.mbs.GetSensorValues(hm.accelerations[i])[1] for i in points])
        hsd.SetODE2Coordinates_tt(qdd)
        return out

    def free_gap_acceleration(self, i: int) -> float:
        if self._held_sys is not None:
            return super().free_gap_acceleration(i)
        # no acceleration sensors: J_i q'' exactly plus (dJ_i/dt) q' by a central difference
        # of Exudyn's marker velocity along (q', q'') -- only its sign is used
        q = np.array(self.sd.GetODE2Coordinates())
        qd = np.array(self.sd.GetODE2Coordinates_t())
        qdd = self._free_accelerations()
        eps = 1e-6 / max(1.0, float(np.max(np.abs(qd))), float(np.max(np.abs(qdd))))
        plus = self._gap_rate_at(i, q + eps * qd, qd + eps * qdd)
        minus = self._gap_rate_at(i, q - eps * qd, qd - eps * qdd)
        self.sd.SetODE2Coordinates(list(q))
        self.sd.SetODE2Coordinates_t(list(qd))
        return (plus - minus) / (2.0 * eps) / self.a1

    def _kkt(self, H):
        M, f = self.mass_and_rhs()
        if not H:
            return np.linalg.solve(M, f), np.zeros(0)
        W = self._normals(H)
        m = len(H)
        K = np.block([[M, W.T], [W, np.zeros((m, m))]])
        sol = np.linalg.solve(K, np.concatenate([f, -self._gammas(H)]))
        return sol[:3], sol[3:]

    def _solve_percussion(self, A, e, v):
        W = self._normals(A)
        return self._delassus_solve(self.mass_matrix(), W, -e * (W @ v), v)

    def _project(self, force: bool = False):
        """Put the held points back on the wall once their drift exceeds ``drift_tol`` (any
        drift with ``force``): one mass-weighted Newton step on the gaps (Exudyn's marker
        positions and Jacobians; the drift is tiny, so one step leaves round-off), then the
        rates onto J_H q' = 0 at the new configuration."""
        H = self.held
        g = np.array([self.mbs.GetMarkerOutput(self.model.points[k], _POS)[1] + self.depth for k in H])
        if np.max(np.abs(g)) <= (1e-15 if force else self.drift_tol) * self.l1:
            return
        W = self._normals(H)
        MinvWt = np.linalg.solve(self.mass_matrix(), W.T)
        q = np.array(self.sd.GetODE2Coordinates())
        self.sd.SetODE2Coordinates(list(q - MinvWt @ np.linalg.solve(W @ MinvWt, g)))
        W = self._normals(H)  # at the new configuration: J_H q' = 0 there to round-off
        qd = np.array(self.sd.GetODE2Coordinates_t())
        self.sd.SetODE2Coordinates_t(list(qd - MinvWt @ np.linalg.solve(W @ MinvWt, W @ qd)))
        self._count("projections")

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
        self._after_velocity_jump()
        self.stats["impact_maps"] = self.stats.get("impact_maps", 0) + 1

    def effective_mass(self, i: int) -> float:
        """1/(nᵀM⁻¹n) [kg] of contact point i in the current configuration."""
        M = self.mass_matrix()
        n = self.normal(i)
        inverse = float(n @ np.linalg.solve(M, n))
        return 1.0 / inverse if inverse > 0.0 else math.inf  # n = 0: the point moves along the wall
