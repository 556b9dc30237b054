"""Integration with the compliant wall of exudyn-penalty, and its contact records.

The contact forces are part of Exudyn's own right-hand side (the tree's symbolic force law,
see :func:`~.build.add_penalty_contacts`), so Exudyn's solvers integrate them directly; this
loop chooses the solver and how far each ``SolveSteps`` call may go, and records the contacts.
Two solvers on the same system, switched by phase:

* **explicit** -- DOPRI5 (``MainSolverExplicit``), for free flight and for impacts.  Away
  from the wall one call covers up to the scenario's step h (also DOPRI5's maximum step).
  When a point is within reach of the wall (gap < 2 (|h'| h + 10 h²): a heuristic reach for
  gap accelerations up to 10 in units of l1 α1²) a call ends before it can touch (|h'| dt +
  5 dt² < gap) or covers at most T/8 of the loading time T = (π/2) sqrt(m*/k) (m* =
  1/(nᵀM⁻¹n) from Exudyn's mass matrix and marker Jacobian, taken when the point comes
  near), and in contact at most T/8, so no contact starts and ends inside one call and
  DOPRI5 cannot step over one.  Events -- first touch (gap = 0 going in), the
  normal velocity's reversal, separation (gap = 0 going out) -- are located by Brent's method
  on partial DOPRI5 steps to ``event_tol``, the earliest first, and each one ends its call.
  The law's branch is switched at these events (``model.penalty_modes``: loading k from the
  touch to the located reversal, unloading e² k after it), so within a call the force is
  smooth and DOPRI5 never meets the law's jump; this is the law of
  :func:`~.build.add_penalty_contacts` exactly, its switch located to event_tol.
* **implicit rest** -- Exudyn's generalized-α (``MainSolverImplicitSecondOrder``, spectral
  radius ``rest_rho``, second order) on steps h, while every point in contact is *resting*
  and no free point is within reach.  A point rests when its contact cannot end in one
  bounce: at its first reversal the unloading force cannot push it out (its gap
  acceleration with e² k δ points into the wall), or its normal velocity reverses a second
  time inside the wall, or the contact has lasted ``rest_after`` nominal contact durations
  T_c = T (1 + 1/e).  A resting point sits on the law's discontinuity (zero normal velocity:
  the force may lie anywhere in [e² k δ, k δ]), where DOPRI5's steps collapse and a Newton
  iteration would cycle; its branch is therefore frozen at unloading (e² k:
  ``model.penalty_modes``; at e = 0, a plastic wall whose unloading branch has no force, at
  loading, k) while it rests -- a linear spring that neither dissipates nor
  pumps energy, in rest steps and DOPRI5 calls (of T/2) alike.  The stiff mode, period ~T,
  is damped out by the implicit steps (spectral radius < 1; in place of the law's
  hysteresis, which a frozen branch lacks), so the point follows the quasi-static
  penetration N/(e² k): the force N is what holding the point takes on either branch, only
  the penetration differs from the loading one, by O(N/k); it lifts off on the unloading
  branch, as the law says, where N reaches zero.  When a resting point's force is predicted to reach zero
  within two steps (linear extrapolation), or a free point comes within reach, the loop
  goes back to DOPRI5 (branch frozen at unloading for a point about to lift off), which
  locates the separation; a rest step that ends with a resting point off the wall or a free
  point inside it is redone by DOPRI5 from its start.  The implicit solver cannot be rewound
  (its algorithmic accelerations are internal), so it only ever steps forward, to output
  times among others, and is restarted from the current state at each switch.

Records: each contact phase of point i becomes an :class:`Impact`, so penalty results line
up with the event-driven engines' impact lists: ``t`` = time of maximum penetration (the
instant the normal velocity first reverses -- where a rigid impact happens in the limit),
``psi`` there, ``dpsi_minus`` at first touch, ``dpsi_plus`` at separation -- or, for a
contact that comes to rest, at the reversal (normal velocity 0: like a rigid engine's
plastic impact into persistent contact).  A contact that rests or lasts longer than
``rest_after`` T_c is also a :class:`ContactPhase` (first touch to separation) with the
normal force N = k δ or e² k δ (non-dimensional, units of M1/l1) at its start, at the output
times inside it and at its end.  Stats: the simulated time, wall time and solver calls spent
in free flight (DOPRI5, no point in contact: ``time_flight``, ``wall_flight``,
``calls_flight``), in contact (DOPRI5: ``*_contact``) and at rest (implicit: ``*_rest``);
``max_contact_time``, the largest nominal contact duration T_c of a point near the wall.

The ``wall_clock_limit`` is checked before every call, in both modes (Status.TIME_LIMIT).
"""
from __future__ import annotations

import math
import time

import exudyn as exu
import numpy as np
from scipy.optimize import brentq

from mbxval.reference.results import ContactPhase, EngineError, Impact, Status

from ..plumbing import Stop, WallClock
from ..protocol import RawRun
from .build import simulation_settings

__all__ = ["run_penalty", "RestSolver"]

#: branch of the penalty law of a point (``TreeModel.penalty_modes``)
CONTINUOUS, LOADING, UNLOADING = 0.0, 1.0, 2.0


class RestSolver:
    """Exudyn's generalized-α on the penalty system, stepped forward only (see the module
    docstring); ``start`` restarts it from the system's current state."""

    def __init__(self, stepper, rho: float = 0.0, newton_rtol: float = 1e-10, stiffness: float = 1e6,
                 stiffness_physical: float = 1e6, substeps: int = 1):
        self.s = stepper
        ss = simulation_settings("trapezoidal", stepper.H, newton_rtol=newton_rtol,
                                 newton_atol=newton_rtol * 1e-2)
        ti = ss.timeIntegration
        # Exudyn differentiates the tree's force numerically, with coordinate increments of
        # relativeEpsilon (rad): they must stay well inside the resting penetration (~N/k, in
        # l1) or the Jacobian sees the wall's kink and Newton crawls (thousands of iterations)
        nd = ti.newton.numericalDifferentiation
        nd.relativeEpsilon = min(1e-7, 1e-3 / float(stiffness))
        # the tree's user force (the wall) enters Exudyn's Jacobian only when ODE2 is
        # differentiated numerically; without it Newton sees no stiffness and the steps shrink
        nd.forODE2 = True
        ti.solverType = exu.DynamicSolverType.GeneralizedAlpha
        ga = ti.generalizedAlpha
        ga.useNewmark = False
        ga.useIndex2Constraints = False
        ga.spectralRadius = float(rho)
        ga.computeInitialAccelerations = True
        ti.numberOfSteps = int(substeps)
        # the residual (newtons) of a resting point carries the round-off of its stiff force,
        # ~1e-16 k_phys l1: an absolute tolerance below that is never met and Newton ends in
        # step reductions (and inaccurate steps); 10x that round-off
        ti.newton.absoluteTolerance = max(ti.newton.absoluteTolerance, 1e-15 * float(stiffness_physical) * stepper.l1)
        self.ss = ss
        self.solver = exu.MainSolverImplicitSecondOrder()
        self.active = False

    def start(self):
        """Initialise the solver at the system's current state and time (consistent
        accelerations from Exudyn's mass matrix and right-hand side)."""
        s, sd = self.s, self.s.sd
        q, qd = sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t()
        sd.SetODE2Coordinates(q, configuration=exu.ConfigurationType.Initial)
        sd.SetODE2Coordinates_t(qd, configuration=exu.ConfigurationType.Initial)
        tau = s.t / s.a1
        ti = self.ss.timeIntegration
        ti.startTime, ti.endTime = tau, tau + s.H
        if not self.solver.InitializeSolver(s.mbs, self.ss):
            raise EngineError(f"{s.engine}: Exudyn's implicit solver did not initialise")
        self.active = True

    def step_to(self, t: float):
        s = self.s
        it = self.solver.it
        it.endTime = t / s.a1
        before = it.newtonStepsCount
        ok = self.solver.SolveSteps(s.mbs, self.ss)
        s._count("rest_newton_iterations", it.newtonStepsCount - before)
        if not ok:
            self.active = False
            raise EngineError(f"{s.engine}: Exudyn's generalized-alpha failed on the step to t = {t:.12g} "
                              f"({self.solver.GetErrorString() or 'no message'})")
        it.currentTime = t / s.a1
        s._set_time(t)  # the explicit solver's clock too


class _Contact:
    """An open contact of one point."""

    def __init__(self, t_in, dpsi_in):
        self.t_in, self.dpsi_in = t_in, dpsi_in
        self.t_max = None
        self.psi_max = self.dpsi_max = None
        self.depth = 0.0
        self.reversals = 0
        self.resting = False
        self.impact_recorded = False
        self.force_t, self.force = [float(t_in)], [0.0]


class _PenaltyRun:
    def __init__(self, stepper, *, engine, has_wall, stiffness_physical, restitution, event_tol,
                 wall_clock_limit, rest_after, rest_rho):
        self.s = stepper
        self.engine, self.has_wall = engine, has_wall
        self.kp, self.e = float(stiffness_physical), float(restitution)
        # the branch a resting point is frozen on: unloading e² k, a spring that neither
        # dissipates nor pumps; at e = 0 (a plastic wall) unloading has no force at all, so the
        # point would sink through the wall: it rests on the loading branch k instead, the
        # other end of the interval [e² k δ, k δ] its force may take, as non-dissipating
        self.rest_branch = UNLOADING if self.e > 0.0 else LOADING
        self.k_nd = self.kp * stepper.l1**2 / stepper.M1  # non-dimensional stiffness
        self.event_tol = event_tol
        self.wall_clock_limit = wall_clock_limit
        self.rest_after = rest_after
        self.rest = RestSolver(stepper, rest_rho, stiffness=self.k_nd, stiffness_physical=self.kp) if has_wall else None
        self.modes = list(stepper.model.penalty_modes) if has_wall else []
        self.open: list = [None, None, None]
        self.t_load = [None, None, None]
        self.impacts: list[Impact] = []
        self.contacts: list[ContactPhase] = []
        self.max_depth = 0.0
        self.evaluations = 0
        self.explicit_until = -math.inf  # after a predicted lift-off: DOPRI5 until then
        self.last_force = [None, None, None]
        self.last_force2 = [None, None, None]
        self.rest_force = [None, None, None]  # resting points' (N, N') at the last rest step
        self.clock: WallClock | None = None
        self.cost = {"flight": [0.0, 0.0], "contact": [0.0, 0.0], "rest": [0.0, 0.0]}  # [t, wall]
        self.calls = {"flight": 0, "contact": 0, "rest": 0}  # loop iterations (solver calls) by mode
        self.max_contact_time = 0.0  # the largest nominal contact duration T_c met
        self.end_gaps = None  # (gaps, rates) where the last explicit call ended without an event

    # -- helpers ---------------------------------------------------------------
    def set_mode(self, i, mode):
        if self.modes[i].Evaluate() != mode:
            self.modes[i].SetValue(mode)

    def after(self, snap, t_a, ds, what):
        self.evaluations += 1
        self.s.restore(snap)
        if ds > 0.0:
            self.s.advance(t_a + ds)
        return self.s.gap_values() if what == "g" else self.s.gap_rates()

    def locate(self, snap, t_a, i, a, b, what):
        f = lambda ds: float(self.after(snap, t_a, ds, what)[i])  # noqa: E731
        return brentq(f, a, b, xtol=self.event_tol, rtol=4 * np.finfo(float).eps, maxiter=200)

    def contact_time(self, i) -> float:
        """Nominal contact duration T_c = T (1 + 1/e) of point i (non-dimensional)."""
        if self.t_load[i] is None:
            self.t_load[i] = 0.5 * math.pi * math.sqrt(self.s.effective_mass(i) / self.kp) * self.s.a1
        return self.t_load[i] * (1.0 + 1.0 / max(self.e, 1e-3))

    def normal_forces(self, g, gd) -> np.ndarray:
        """The law's normal forces (3,) at gaps g, rates gd: k δ or e² k δ by branch (units M1/l1)."""
        out = np.zeros(3)
        for i in range(3):
            if g[i] < 0.0:
                mode = self.modes[i].Evaluate()
                loading = mode == LOADING or (mode == CONTINUOUS and gd[i] < 0.0)
                out[i] = -g[i] * self.k_nd * (1.0 if loading else self.e**2)
        return out

    def record_impact(self, i, c, dpsi_plus):
        self.impacts.append(Impact(t=float(c.t_max if c.t_max is not None else c.t_in), constraint=i + 1,
                                   psi=np.array(c.psi_max if c.psi_max is not None else self.s.state()[:3]),
                                   dpsi_minus=np.array(c.dpsi_in), dpsi_plus=np.array(dpsi_plus)))
        c.impact_recorded = True
        self.clock.event()

    def start_rest(self, i, t):
        c = self.open[i]
        c.resting = True
        if self.e == 0.0 and self.modes[i].Evaluate() != LOADING:
            self.onto_rest(i)
        self.set_mode(i, self.rest_branch)
        self.last_force[i] = None
        self.last_force2[i] = None
        if not c.impact_recorded:
            self.record_impact(i, c, c.dpsi_max if c.dpsi_max is not None else self.s.state()[3:])

    def onto_rest(self, i):
        """e = 0: put resting point i at the loading branch's quasi-static penetration with zero
        normal rate, as the rigid limit of a plastic impact puts it on the wall at rest.

        It comes to rest deep in the wall (the impact's penetration, O(k^-1/2)) with no unloading
        force to hold it; switching on the loading spring k there would throw it out with the
        impact's whole energy.  So the point is moved to the penetration N/k that holds it
        (N = m* |ḧ_free|, from its free gap acceleration) by mass-weighted Newton steps and its
        normal rate set to 0 -- changes of the order of that penetration, like
        :meth:`leave_rest`'s."""
        s = self.s
        a_free = s.free_gap_acceleration(i)
        target = s.effective_mass(i) * max(-a_free, 0.0) * s.a1**2 / self.kp  # units of l1
        M = s.mass_matrix()
        for _ in range(3):
            W = s._normals([i])
            miss = s.gap_values()[[i]] + target
            if abs(miss[0]) < 1e-14:
                break
            q = np.array(s.sd.GetODE2Coordinates())
            s.sd.SetODE2Coordinates(list(q + s._wall_projection(M, W, miss * s.l1)))
        W = s._normals([i])
        qd = np.array(s.sd.GetODE2Coordinates_t())
        s.sd.SetODE2Coordinates_t(list(qd + s._wall_projection(M, W, W @ qd)))

    def close(self, i, t, x):
        """Point i leaves the wall at t with state x."""
        c = self.open[i]
        if not c.impact_recorded:
            self.record_impact(i, c, x[3:])
        if c.resting or t - c.t_in > self.rest_after * self.contact_time(i):
            self.contacts.append(ContactPhase(t_start=float(c.t_in), t_end=float(t), constraint=i + 1,
                                              force_t=tuple(c.force_t) + (float(t),), force=tuple(c.force) + (0.0,)))
        self.open[i] = None
        self.set_mode(i, LOADING)
        self.last_force[i] = None

    def sample_forces(self, t, g, gd):
        f = self.normal_forces(g, gd)
        for i, c in enumerate(self.open):
            if c is not None and t > c.force_t[-1]:
                c.force_t.append(float(t))
                c.force.append(float(f[i]))

    def reach(self, g, gd, h):
        return [i for i in range(3) if self.open[i] is None and g[i] < 2.0 * (abs(gd[i]) * h + 10.0 * h * h)]

    def stuck(self, i) -> bool:
        """At the first reversal (branch now unloading): does the unloading force fail to push
        point i out of the wall?"""
        return self.s.free_gap_acceleration(i) < 0.0

    def leave_rest(self):
        """Hand a rest state to DOPRI5 on the slow manifold of the resting points.

        The implicit steps leave a resting point's penetration at N/k of the branch it had and
        its normal velocity with the steps' O(h²) error (4.9e-5 against a true 8e-9 at
        k = 1e8); DOPRI5's frozen linear spring would turn either mismatch into an undamped
        oscillation larger than the penetration itself (and an early separation).  So each
        resting point is put at the quasi-static gap -N/k_b of its current branch k_b with the
        rate -N'/k_b (N, N' from its force over the last rest step): one mass-weighted Newton
        step on the positions and a least-norm change of the rates, with Exudyn's mass matrix
        and marker Jacobians -- changes of O(N/k), like the rigid engines' projections."""
        s = self.s
        pts = [i for i in range(3) if self.open[i] is not None and self.rest_force[i] is not None]
        if pts:
            M = s.mass_matrix()
            W = s._normals(pts)
            stiff = np.array([self.k_nd * (self.e**2 if self.modes[i].Evaluate() == UNLOADING else 1.0)
                              for i in pts])
            force = np.array([self.rest_force[i][0] for i in pts])
            slope = np.array([self.rest_force[i][1] for i in pts])
            g = s.gap_values()[pts]
            q = np.array(s.sd.GetODE2Coordinates())
            s.sd.SetODE2Coordinates(list(q + s._wall_projection(M, W, (g + force / stiff) * s.l1)))
            W = s._normals(pts)
            qd = np.array(s.sd.GetODE2Coordinates_t())
            target = -slope / stiff * s.l1 * s.a1
            s.sd.SetODE2Coordinates_t(list(qd + s._wall_projection(M, W, W @ qd - target)))
        self.rest_force = [None, None, None]
        self.rest.active = False

    # -- one explicit call with its events ---------------------------------------------
    def explicit_call(self, t, t_next, g, gd):
        """Advance by DOPRI5 from t towards t_next; the earliest event ends the call.
        Returns the time reached."""
        s = self.s
        if self.rest is not None and self.rest.active:
            self.leave_rest()
            g, gd = s.gap_values(), s.gap_rates()
        snap = s.snapshot()
        s.advance(t_next)
        if not self.has_wall:
            return t_next
        g1, gd1 = s.gap_values(), s.gap_rates()
        if not np.isfinite(g1.sum() + gd1.sum()):
            raise Stop(Status.NONFINITE, f"{self.engine}: non-finite state at t = {t_next:.12g}")
        self.max_depth = max(self.max_depth, float(-g1.min()))
        ds_end = t_next - t
        events = []  # (ds, point, kind)
        for i in range(3):
            c = self.open[i]
            if c is None:
                if g1[i] < 0.0:
                    events.append((self.locate(snap, t, i, 0.0, ds_end, "g") if g[i] > 0.0 else 0.0, i, "touch"))
                continue
            if g1[i] >= 0.0:
                inside = g[i] < 0.0
                events.append((self.locate(snap, t, i, 0.0, ds_end, "g") if inside else 0.0, i, "separate"))
                continue
            if c.resting:
                continue
            if c.t_max is None and gd[i] < 0.0 <= gd1[i]:
                events.append((self.locate(snap, t, i, 0.0, ds_end, "r"), i, "reverse"))
            elif c.t_max is not None and gd[i] >= 0.0 > gd1[i]:
                events.append((self.locate(snap, t, i, 0.0, ds_end, "r"), i, "reverse"))
            elif t_next - c.t_in > self.rest_after * self.contact_time(i):
                events.append((ds_end, i, "long"))
        if not events:
            self.end_gaps = (g1, gd1)  # the solver is at t_next: the loop reuses them
            return t_next
        ds, i, kind = min(events)
        if ds < ds_end:
            self.after(snap, t, ds, "g")  # the solver at the event
        t_ev = t + ds
        x = s.state()
        if kind == "touch":
            self.open[i] = _Contact(t_ev, x[3:])
        elif kind == "separate":
            self.close(i, t_ev, x)
        elif kind == "reverse":
            c = self.open[i]
            c.reversals += 1
            if c.t_max is None:
                c.t_max, c.psi_max, c.dpsi_max = t_ev, x[:3], x[3:]
                c.depth = float(-s.gap_values()[i])
                self.set_mode(i, UNLOADING)  # the law's switch, at its located instant
                if self.stuck(i):
                    self.start_rest(i, t_ev)
            else:  # the normal velocity turns inward again inside the wall: it does not leave
                self.start_rest(i, t_ev)
        else:  # long
            self.start_rest(i, t_ev)
        return t_ev

    # -- one implicit rest step ---------------------------------------------------
    def rest_step(self, t, t_next):
        """Advance the resting state by generalized-α to t_next; returns the time reached,
        or None when the step must be redone by DOPRI5 (the state is then back at t)."""
        s = self.s
        snap = s.snapshot()
        if not self.rest.active:
            self.rest.start()
        try:
            self.rest.step_to(t_next)
        except EngineError:
            s.restore(snap)  # a rest state (when it came from a rest step): leave_rest follows
            return None
        g1, gd1 = s.gap_values(), s.gap_rates()
        if not np.isfinite(g1.sum() + gd1.sum()):
            raise Stop(Status.NONFINITE, f"{self.engine}: non-finite state at t = {t_next:.12g}")
        resting = [i for i in range(3) if self.open[i] is not None]
        if any(g1[i] >= 0.0 for i in resting) or any(g1[i] < 0.0 for i in range(3) if self.open[i] is None):
            s.restore(snap)
            return None
        self.max_depth = max(self.max_depth, float(-g1.min()))
        f = self.normal_forces(g1, gd1)
        for i in resting:
            last, last2 = self.last_force[i], self.last_force2[i]
            self.last_force[i], self.last_force2[i] = f[i], last
            self.rest_force[i] = (f[i], 0.0 if last is None else (f[i] - last) / (t_next - t))
            if last is None:
                continue
            # about to lift off: falling over two steps, zero within two more
            if last2 is not None and f[i] < last < last2 and f[i] + 2.0 * (f[i] - last) <= 0.0:
                self.explicit_until = t_next + 4.0 * s.h
        return t_next

    # -- main loop ---------------------------------------------------------------
    def run(self, x0, t0, grid, t_end) -> RawRun:
        s = self.s
        s.reset_stats()
        s.set_state(np.asarray(x0, float), float(t0))
        for i in range(len(self.modes)):
            self.set_mode(i, LOADING)
        grid = np.asarray(grid, float)
        tiny = 1e-13 * max(1.0, abs(t_end), abs(t0))
        samples_t, samples_x = [], []
        gi = 0
        while gi < len(grid) and grid[gi] <= t0 + tiny:
            samples_t.append(float(grid[gi]))
            samples_x.append(np.asarray(x0, float))
            gi += 1
        h = s.h
        t = float(t0)
        last_call = math.nan
        mode_name = "flight"
        def cause():
            touching = [c for c in self.open if c is not None]
            resting = sum(1 for c in touching if c.resting)
            return (f"{clock.recent()} contacts in the last second, {len(touching)} points in contact "
                    f"({resting} resting), last call {last_call:.3g} (lattice step h = {h:.4g})")

        self.clock = clock = WallClock(self.engine, self.wall_clock_limit, cause)
        status, message = Status.SUCCESS, ""
        g = gd = None
        if self.has_wall:
            g, gd = s.gap_values(), s.gap_rates()
            # a point starting on the wall (h = 0, at rest or moving in) is in contact from t0
            for i in range(3):
                if g[i] <= 0.0 and gd[i] <= 0.0:
                    self.open[i] = _Contact(t, s.state()[3:])
        try:
            while t < t_end - tiny:
                clock.check(t, t_end)
                t_next = min(t_end, grid[gi] if gi < len(grid) else t_end)
                wall0 = time.perf_counter()
                t_before = t
                done = None
                if self.has_wall:
                    resting = [i for i in range(3) if self.open[i] is not None and self.open[i].resting]
                    bouncing = [i for i in range(3) if self.open[i] is not None and not self.open[i].resting]
                    if resting and not bouncing and not self.reach(g, gd, h) and t >= self.explicit_until:
                        mode_name = "rest"
                        done = self.rest_step(t, min(t_next, t + h))
                        if done is None:
                            self.explicit_until = t + h
                    if done is None:
                        mode_name = "contact" if any(c is not None for c in self.open) else "flight"
                        dt = h
                        for i in range(3):
                            if self.open[i] is not None or g[i] < 2.0 * (abs(gd[i]) * h + 10.0 * h * h):
                                if self.t_load[i] is None:  # m* changes little while a point stays near
                                    tc = self.contact_time(i)
                                    if math.isfinite(tc):
                                        self.max_contact_time = max(self.max_contact_time, tc)
                                c = self.open[i]
                                # a resting point's branch is frozen per call: T/2 resolves its switching
                                dt_i = self.t_load[i] / (2.0 if c is not None and c.resting else 8.0)
                                # no touch before |h'| dt + 5 dt² reaches the gap (none left
                                # once a point that just separated is still within round-off of it)
                                if c is None and g[i] > 0.0:
                                    dt_i = max(dt_i, (math.sqrt(gd[i] ** 2 + 20.0 * g[i]) - abs(gd[i])) / 10.0)
                                dt = min(dt, dt_i)
                            else:
                                self.t_load[i] = None
                        self.end_gaps = None
                        done = self.explicit_call(t, min(t_next, t + dt), g, gd)
                    g, gd = self.end_gaps if self.end_gaps is not None else (s.gap_values(), s.gap_rates())
                    self.end_gaps = None
                else:
                    mode_name = "flight"
                    done = self.explicit_call(t, min(t_next, t + h), g, gd)
                    if not np.isfinite(s.state().sum()):
                        raise Stop(Status.NONFINITE, f"{self.engine}: non-finite state at t = {done:.12g}")
                cost = self.cost[mode_name]
                cost[0] += done - t_before
                cost[1] += time.perf_counter() - wall0
                self.calls[mode_name] += 1
                last_call = done - t
                t = done
                if self.has_wall and any(c is not None for c in self.open) and gi < len(grid) \
                        and abs(grid[gi] - t) <= tiny:
                    self.sample_forces(t, g, gd)
                if gi < len(grid) and grid[gi] <= t + tiny:
                    x1 = s.state()
                    while gi < len(grid) and grid[gi] <= t + tiny:
                        samples_t.append(float(grid[gi]))
                        samples_x.append(x1)
                        gi += 1
        except Stop as stop:
            status, message = stop.status, stop.message
        x_final = s.state()
        n_open = 0
        for i in range(3):
            c = self.open[i]
            if c is not None:
                n_open += 1
                if c.resting or t - c.t_in > self.rest_after * self.contact_time(i):
                    f = self.normal_forces(s.gap_values(), s.gap_rates())
                    self.contacts.append(ContactPhase(
                        t_start=float(c.t_in), t_end=float(t), constraint=i + 1,
                        force_t=tuple(c.force_t) + ((float(t),) if t > c.force_t[-1] else ()),
                        force=tuple(c.force) + ((float(f[i]),) if t > c.force_t[-1] else ())))
        stats = {"contacts": len(self.impacts), "open_contacts": n_open, "max_penetration": self.max_depth,
                 "event_evaluations": self.evaluations, "contact_phases": len(self.contacts),
                 "max_contact_time": self.max_contact_time}
        for name, (dt_sim, wall) in self.cost.items():
            stats[f"time_{name}"] = dt_sim
            stats[f"wall_{name}"] = wall
            stats[f"calls_{name}"] = self.calls[name]
        stats.update(s.stats)
        return RawRun(t=np.array(samples_t), x=np.array(samples_x).reshape(-1, 6), t_final=t,
                      x_final=x_final, impacts=self.impacts,
                      contacts=sorted(self.contacts, key=lambda c: (c.t_start, c.constraint)),
                      stats=stats, status=status, message=message)


def run_penalty(stepper, x0, t0, grid, t_end, *, engine: str, has_wall: bool, stiffness_physical: float,
                restitution: float, event_tol: float, wall_clock_limit: float = 3600.0, rest_after: float = 4.0,
                rest_rho: float = 0.0) -> RawRun:
    """Integrate from (x0, t0) to t_end on the engine's :class:`TreeStepper` (DOPRI5) and a
    :class:`RestSolver`, samples on grid (see the module docstring)."""
    return _PenaltyRun(stepper, engine=engine, has_wall=has_wall, stiffness_physical=stiffness_physical,
                       restitution=restitution, event_tol=event_tol, wall_clock_limit=wall_clock_limit,
                       rest_after=rest_after, rest_rho=rest_rho).run(np.asarray(x0, float), float(t0), grid, float(t_end))
