"""The Drake engines' simulation loops: continuous (Simulator + error-controlled integrator +
witness functions) and discrete (the plant's own periodic update, stepped by hand), with
their contact records.

Both loops work on the context's clock, the physical time τ (a run from t0 starts it at
τ0 = t0 / α1), and in Drake's coordinates y = (θ, θ̇) (relative joint angles, rad/s); the
adapter converts to non-dimensional absolute angles on output.

**Records** (both loops).  The gap of point i is h_i l1 = y(O_{i+2}) + h (Drake's
kinematics); a contact of point i lasts from the gap's downward zero (onset) to its upward
zero (separation).  Each contact is one :class:`Impact`: ``t`` = onset, ``psi`` and
``dpsi_minus`` at onset, ``dpsi_plus`` at separation (a contact still open at the end of a
run: the state there; a run that starts inside a contact records no impact for it -- the
run before it did; one that starts at a gap in [-gap_tol, 0] moving in is an onset at t0).
A contact that lasts longer than two undamped half-periods of the
contact spring on the point's effective mass, 2 π sqrt(m*/k) with m* = 1/(J_n M⁻¹ J_nᵀ)
at onset (an impact takes about one), is the point *staying* on the wall: it is also a
:class:`ContactPhase` [onset, separation] with normal-force samples (the plant's contact
results at the steps of the contact, at most four per half-period, in units of M1/l1).

**Continuous** (:class:`ContinuousRun`): ``Simulator.AdvanceTo`` to each output time; the
:class:`Watch` system in the diagram has two witness functions (the smallest gap of the free
points, the largest gap of the points on the wall), which the Simulator isolates to
0.01 x the context's accuracy [s] (set from ``event_tol``) and whose publish event ends
``AdvanceTo`` (EventStatus.ReachedTermination), so the loop can record the event and set
the matched dissipation before the integration goes on.  The Simulator's monitor, after
every step, watches the wall clock, samples the contact forces and limits the next step
while a point approaches the wall and, for an explicit scheme, while points are in it
(:meth:`ContinuousRun.limit_step`).

**Discrete** (:class:`DiscreteRun`): one periodic update of the diagram per plant step Δτ
(``EvalUniquePeriodicDiscreteUpdate``, i.e. Drake's discrete contact solver, then
``SetDiscreteState``: the custom simulation loop Drake documents), at τ_n = τ0 + n Δτ;
onsets and separations are located by linear interpolation of the gap between steps and
the velocities interpolated there (first order, like the scheme); output samples are
interpolated between steps.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from mbxval.reference.geometry import POINT_NAMES
from mbxval.reference.results import ContactPhase, Impact, SimulationError, Status

from ..plumbing import RattleGuard, Stop, WallClock
from ..protocol import RawRun
from .contact import OpenContact, hc_alpha, resume_onset_speed
from .watch import Watch

try:
    from pydrake.multibody.tree import JacobianWrtVariable
    from pydrake.systems.framework import EventStatus
except ImportError:  # pragma: no cover - exercised only without drake
    pass

__all__ = ["Watch", "ContinuousRun", "DiscreteRun"]  # Watch: .watch, re-exported

#: a contact longer than this many undamped half-periods π sqrt(m*/k) is a contact phase
PHASE_HALF_PERIODS = 2.0
#: a run may start inside a contact, but not deeper than this (units of l1)
MAX_DEPTH = 0.1
#: Drake's explicit schemes among the engine's integrators (see ContinuousRun.limit_step)
EXPLICIT = ("runge_kutta3", "bogacki_shampine3", "runge_kutta5")
#: times a continuous run may go back to its last accepted step (see ContinuousRun.recover)
MAX_RECOVERIES = 20


class _Run:
    """What both loops share: state maps, Drake kinematics of the points, contact records."""

    def __init__(self, engine, x0, t0, grid, t_end):
        self.eng = engine
        ch = self.ch = engine.chain
        o = engine.options
        self.plant = ch.plant
        self.alpha = engine.alpha
        self.tau0 = float(t0) / self.alpha
        self.tau_end = float(t_end) / self.alpha
        self.t0, self.t_end = float(t0), float(t_end)
        self.x0 = np.asarray(x0, float)
        self.grid = np.asarray(grid, float)
        self.samples_t, self.samples_x = [], []
        self.gi = 0
        self.e = engine.scenario.physical.restitution
        self.alpha_e = hc_alpha(self.e)
        self.fixed_d = engine.dissipation_physical  # None: matched per impact
        self.k = ch.stiffness
        self.v_floor = engine.v_floor_physical
        self.M1_l1 = engine.scaling.M1 / engine.scaling.l1
        self.open: list[OpenContact | None] = [None, None, None]
        self.impacts, self.contacts = [], []
        self.max_depth = 0.0
        self.t_contact = [math.inf, math.inf, math.inf]  # π sqrt(m*/k) of each point [s]
        self.gap_tol = o["gap_tol"] * ch.l1
        self.clock = WallClock(engine.name, o["wall_clock_limit"], self._cause)
        self.rattle = RattleGuard(o["max_rattle_impacts"])
        self.window = 2.0 * math.pi / (engine.scenario.params.omega1 * o["steps_per_period"])
        self.max_events = o["max_events_per_step"]
        self.recent = deque()
        self.stats = {"contacts": 0, "contact_phases": 0, "open_contacts": 0,
                      "max_penetration": 0.0}

    # -- maps and Drake kinematics ---------------------------------------------
    def t_nd(self, tau: float) -> float:
        return self.alpha * tau

    def y(self, context) -> np.ndarray:
        return np.array(self.plant.GetPositionsAndVelocities(self.pctx(context)))

    def pctx(self, context):
        return self.plant.GetMyContextFromRoot(context)

    def points(self, pctx):
        """Gaps (3,) [m], normal rates (3,) [m/s] and normal Jacobian rows J_n (3, 3) of O2, O3, O4."""
        plant, world = self.plant, self.plant.world_frame()
        v = plant.GetVelocities(pctx)
        gaps, rates, rows = np.empty(3), np.empty(3), np.empty((3, 3))
        for i, body in enumerate(self.ch.bodies):
            p = plant.CalcPointsPositions(pctx, body.body_frame(), self.ch.offsets[i], world)
            J = plant.CalcJacobianTranslationalVelocity(pctx, JacobianWrtVariable.kV, body.body_frame(),
                                                        self.ch.offsets[i], world, world)
            gaps[i] = p[1, 0] + self.ch.wall_depth
            rows[i] = J[1]
            rates[i] = J[1] @ v
        return gaps, rates, rows

    def effective_mass(self, pctx, row) -> float:
        """m* = 1/(J_n M⁻¹ J_nᵀ) [kg] of a normal row J_n (inf where the point cannot move
        normally, e.g. a chain hanging straight)."""
        M = self.plant.CalcMassMatrix(pctx)
        w = float(row @ np.linalg.solve(M, row))
        return 1.0 / w if w > 1e-300 else math.inf

    def set_dissipation(self, context, i, d):
        """Sphere i's dissipation in the engine's context (kept in ``chain.sphere_d``)."""
        if self.ch.sphere_d[i] != d:
            self.ch.set_sphere_dissipation(context, i, d)

    def prepare(self, context):
        """Clock at τ0, state x0, dissipation back to its base value, contacts in progress."""
        context.SetTime(self.tau0)
        self.plant.SetPositionsAndVelocities(self.plant.GetMyMutableContextFromRoot(context),
                                             self.eng.to_internal(self.x0))
        if self.ch.has_wall:
            base = self.fixed_d if self.fixed_d is not None else 0.0
            for i in range(3):
                self.set_dissipation(context, i, base)
            pctx = self.pctx(context)
            rows = self.points(pctx)[2]
            self.t_contact = [math.pi * math.sqrt(self.effective_mass(pctx, rows[i]) / self.k)
                              for i in range(3)]
            self.check_start(context)

    # -- contact records --------------------------------------------------------
    def check_start(self, context):
        """Refuse states deep in the wall; open the contacts a restart starts inside (a gap
        below -``gap_tol``) and the onsets it starts at (a gap in [-gap_tol, 0] closing)."""
        gaps, rates, rows = self.points(self.pctx(context))
        for i in range(3):
            if gaps[i] < -MAX_DEPTH * self.ch.l1:
                raise SimulationError(
                    f"{self.eng.name}: the initial state is deep in the wall: h{i + 1} = "
                    f"{gaps[i] / self.ch.l1:.6g} < -{MAX_DEPTH} (Eq. 36; a contact in progress "
                    "goes about v0 sqrt(m*/k) deep, far less at the engine's stiffnesses)")
            if gaps[i] < -self.gap_tol:  # inside a contact: go on with it
                self.start_contact(context, i, gaps[i], rates[i], rows[i], resumed=True)
            elif gaps[i] <= 0.0 and rates[i] < 0.0:  # on the wall, moving in: an onset now
                self.start_contact(context, i, gaps[i], rates[i], rows[i])

    def start_contact(self, context, i, gap, rate, row, *, resumed=False):
        """Open a contact of point i at the context's state (an onset, or a resumed contact)."""
        m_eff = self.effective_mass(self.pctx(context), row)
        speed = max(-rate, 0.0)
        if resumed and self.fixed_d is None:
            speed = resume_onset_speed(self.alpha_e, m_eff, self.k, -gap, -rate)
        self.open_contact(context, i, self.t_nd(context.get_time()),
                          self.eng.to_external(self.y(context)), speed, m_eff, resumed=resumed)

    def open_contact(self, context, i, t_nd, x, speed, m_eff, *, resumed=False):
        """Record the open contact of point i (onset at t_nd, state x (6,), approach speed
        [m/s]) and give its sphere the matched dissipation α(e) / max(speed, v_floor)."""
        if self.fixed_d is None:
            self.set_dissipation(context, i, self.alpha_e / max(speed, self.v_floor))
        c = OpenContact(t_on=t_nd, psi=x[:3].copy(), dpsi_minus=x[3:].copy(), speed=speed,
                        t_contact=math.pi * math.sqrt(m_eff / self.k), resumed=resumed)
        self.open[i] = c
        self.t_contact[i] = c.t_contact
        if not resumed:
            self.count_contact(i, c)

    def count_contact(self, i, c):
        """Count an onset: the events-per-step limit and the rattle guard (of the plumbing)."""
        self.stats["contacts"] += 1
        t = c.t_on
        self.recent.append(t)
        while self.recent and self.recent[0] < t - self.window:
            self.recent.popleft()
        if len(self.recent) > self.max_events:
            raise Stop(Status.MAX_EVENTS, f"{self.eng.name}: more than {self.max_events} contacts "
                       f"within one step ({self.window:.3g}) at t = {t:.12g}, constraint {i + 1}")
        if self.rattle.update(i + 1, t, c.speed / (self.alpha * self.ch.l1)):
            raise Stop(Status.IMPACT_ACCUMULATION, self.rattle.message(self.eng.name, POINT_NAMES[i + 1]))

    def end_contact(self, i, t_nd, dpsi_plus, *, at_end=False):
        c = self.open[i]
        self.open[i] = None
        if not c.resumed:
            self.impacts.append(Impact(t=c.t_on, constraint=i + 1, psi=c.psi, dpsi_minus=c.dpsi_minus,
                                       dpsi_plus=np.asarray(dpsi_plus, float).copy()))
        if t_nd - c.t_on > PHASE_HALF_PERIODS * c.t_contact * self.alpha:
            self.stats["contact_phases"] += 1
            self.contacts.append(ContactPhase(t_start=c.t_on, t_end=t_nd, constraint=i + 1,
                                              force_t=tuple(c.force_t), force=tuple(c.force)))
        if at_end:
            self.stats["open_contacts"] += 1

    def sample_forces(self, context, gaps):
        """Normal forces of the open contacts (plant contact results), units M1/l1; the
        deepest penetration so far from the gaps (3,) [m]."""
        self.max_depth = max(self.max_depth, float(-np.min(gaps)))
        pctx = self.pctx(context)
        results = self.plant.get_contact_results_output_port().Eval(pctx)
        t = self.t_nd(context.get_time())
        ids = self.ch.spheres
        force = [0.0, 0.0, 0.0]
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            pair = info.point_pair()
            fy = info.contact_force()[1]
            if pair.id_B in ids:
                force[ids.index(pair.id_B)] += fy
            elif pair.id_A in ids:
                force[ids.index(pair.id_A)] -= fy
        for i, c in enumerate(self.open):
            # at most four samples per contact half-period
            if c is not None and (not c.force_t or t - c.force_t[-1] >= 0.25 * c.t_contact * self.alpha):
                c.force_t.append(t)
                c.force.append(force[i] / self.M1_l1)

    def record(self, t_nd, x):
        tiny = 1e-12 * max(1.0, abs(self.t_end))
        while self.gi < len(self.grid) and self.grid[self.gi] <= t_nd + tiny:
            self.samples_t.append(float(self.grid[self.gi]))
            self.samples_x.append(np.asarray(x, float).copy())
            self.gi += 1

    def _cause(self) -> str:
        n = sum(c is not None for c in self.open)
        return (f"{len(self.impacts)} contacts so far, {n} point(s) on the wall"
                if n else f"{len(self.impacts)} contacts so far")

    def finish(self, status, message, t_final, x_final) -> RawRun:
        for i in range(3):
            if self.open[i] is not None:
                self.end_contact(i, t_final, x_final[3:], at_end=True)
        self.impacts.sort(key=lambda imp: imp.t)
        self.stats["max_penetration"] = self.max_depth / self.ch.l1
        return RawRun(t=np.array(self.samples_t), x=np.array(self.samples_x).reshape(-1, 6),
                      t_final=t_final, x_final=np.asarray(x_final, float), impacts=self.impacts,
                      contacts=self.contacts, stats=self.stats, status=status, message=message)


class ContinuousRun(_Run):
    """One run of the continuous plant under the engine's Simulator (see the module docstring)."""

    def execute(self) -> RawRun:
        eng, sim = self.eng, self.eng.simulator
        context = sim.get_mutable_context()
        watch = self.ch.watcher
        self.prepare(context)
        watch.fired.clear()
        watch.in_contact = [c is not None for c in self.open]
        integrator = self.integrator = sim.get_mutable_integrator()
        # every run starts the integrator afresh: its step-size controller keeps the last run's
        # ideal next step otherwise, and a run would depend on the runs before it (found by the
        # conformance suite: two equal runs on one engine differed by 1.3e-6)
        integrator.Reset()
        integrator.set_target_accuracy(eng.options["accuracy"])
        integrator.ResetStatistics()
        self.h_max = self.h_now = eng.options["max_step"] / self.alpha
        self.explicit = eng.options["integrator"] in EXPLICIT
        integrator.set_maximum_step_size(self.h_max)
        integrator.request_initial_step_size_target(math.nan)  # Drake's own first step
        self.previous = []
        self.h_cap, self.cap_steps, self.recoveries = math.inf, 0, 0
        self.good = None
        self.counts = {"steps": 0, "rhs_evaluations": 0, "step_shrinkages": 0}
        self.stop = None
        sim.set_monitor(self.monitor)
        sim.Initialize()
        status, message = Status.SUCCESS, ""
        self.record(self.t0, self.x0)
        try:
            for target in [t for t in self.grid if t > self.t0] + [self.t_end]:
                tau_target = min(target / self.alpha, self.tau_end)
                while context.get_time() < tau_target:
                    try:
                        sim.AdvanceTo(tau_target)
                    except RuntimeError as exc:
                        if "non-finite" not in str(exc) or self.recoveries >= MAX_RECOVERIES:
                            raise
                        self.recover(context, sim)
                        continue
                    if watch.fired:
                        self.handle(context, watch)
                    if self.stop is not None:
                        raise self.stop
                    if not np.all(np.isfinite(self.y(context))):
                        raise Stop(Status.NONFINITE, f"{eng.name}: non-finite state at "
                                   f"t = {self.t_nd(context.get_time()):.12g}")
                self.record(target, eng.to_external(self.y(context)))
        except Stop as stop:
            status, message = stop.status, stop.message
        except RuntimeError as exc:  # Drake's integrator gave up (e.g. minimum step size)
            status = Status.ENGINE_FAILURE
            message = (f"{eng.name}: Drake failed at t = {self.t_nd(context.get_time()):.12g}: "
                       f"{str(exc).splitlines()[0]}")
        finally:
            sim.clear_monitor()
        x_final = eng.to_external(self.y(context))
        t_final = self.t_end if status.ok else self.t_nd(context.get_time())
        self.count_steps()
        self.stats.update(self.counts)
        self.stats.update({"recoveries": self.recoveries,
                           "smallest_step": (integrator.get_smallest_adapted_step_size_taken()
                                             * self.alpha)})
        return self.finish(status, message, t_final, x_final)

    def count_steps(self):
        """Add the integrator's counters to the run's (an Initialize resets them)."""
        integ = self.integrator
        self.counts["steps"] += integ.get_num_steps_taken()
        self.counts["rhs_evaluations"] += integ.get_num_derivative_evaluations()
        self.counts["step_shrinkages"] += integ.get_num_step_shrinkages_from_error_control()

    def recover(self, context, sim):
        """Back to the last accepted step after Drake threw on a non-finite trial state.

        Drake's error control shrinks a step whose error estimate is NaN, but a trial step
        whose stages run into a stiff contact can overflow before that, and then a
        derivative evaluation throws on the non-finite poses.  The run goes back to the
        state of the last accepted step (kept by the monitor) and caps the step at a
        quarter of the shortest contact half-period for the next 100 steps (a tenth of
        the cap on a failure while capped), at most :data:`MAX_RECOVERIES` times.
        """
        tau, xc = self.good
        self.count_steps()
        self.recoveries += 1
        self.h_cap = min(self.h_cap, self.h_now, 0.25 * min(self.t_contact)) / (
            10.0 if self.cap_steps > 0 else 1.0)
        self.cap_steps = 100
        context.SetTime(tau)
        context.SetContinuousState(xc)
        self.previous = []
        self.integrator.set_maximum_step_size(self.h_cap)
        self.integrator.request_initial_step_size_target(self.h_cap)
        self.h_now = self.h_cap
        sim.Initialize()

    def handle(self, context, watch):
        """A witness fired: separations first (gap >= 0 of a point on the wall), then onsets
        (gap <= 0 of a free point)."""
        gaps, rates, rows = self.points(self.pctx(context))
        t = self.t_nd(context.get_time())
        for i in range(3):
            if self.open[i] is not None and gaps[i] >= 0.0:
                self.end_contact(i, t, self.eng.to_external(self.y(context))[3:])
                if self.rattle.constraint not in (None, i + 1):
                    self.rattle.reset()
        for i in range(3):
            if self.open[i] is None and not watch.in_contact[i] and gaps[i] <= 0.0:
                self.start_contact(context, i, gaps[i], rates[i], rows[i])
        watch.fired.clear()
        watch.in_contact = [c is not None for c in self.open]

    def monitor(self, context):
        """After every Simulator step: the wall clock, and the forces of open contacts."""
        try:
            self.clock.check(self.t_nd(context.get_time()), self.t_end)
        except Stop as stop:
            self.stop = stop
            return EventStatus.ReachedTermination(self.ch.diagram, stop.message)
        self.good = (context.get_time(), context.get_continuous_state_vector().CopyToVector())
        if self.ch.has_wall:
            gaps = self.ch.watcher.gaps(self.plant.GetPositions(self.pctx(context)))
            self.limit_step(context.get_time(), gaps)
            if any(c is not None for c in self.open):
                self.sample_forces(context, gaps)
        return EventStatus.Succeeded()

    def limit_step(self, tau, gaps):
        """The approach limit: no step may end deeper in the wall than a fraction of a contact.

        An explicit step from outside the wall to deep inside it evaluates stages under
        forces k x far beyond the impact's and can overflow (Drake then throws on the
        non-finite poses instead of shrinking the step).  So while a free point i is near
        the wall, its gap is extrapolated quadratically from three recent steps (at least
        0.05 T apart; rate r and acceleration a by divided differences, a > 0 dropped)
        and the largest step is
        τ_i / 2 + T_i / 4, with τ_i the time the extrapolated gap takes to reach zero and
        T_i = π sqrt(m*/k) the contact's half-period; else ``max_step``.

        The stability limit: while points are in the wall an explicit scheme (runge_kutta3,
        bogacki_shampine3, runge_kutta5) steps at most T/4, T the shortest half-period of
        the points in contact.  A contact is an oscillator of frequency ω_i = π / T_i; n
        points in contact couple through the Delassus matrix W, whose largest eigenvalue is
        at most its trace, so ω_max <= sqrt(n) max ω_i <= sqrt(3) π / T.  The third-order
        schemes are stable on the imaginary axis up to |h ω| = sqrt(3) (the fifth-order
        further), so h <= T/π would do for three points; T/4 keeps ``h ω <= 1.36``.
        Without it the error control of runge_kutta5 at accuracy 1e-4 lets a step grow past
        that bound in the collapse into rest; the unstable mode overflows before its error
        estimate is seen (a non-finite pose near t = 5.9 on unequal-rods-collapse, k = 1e6,
        once the recoveries are spent).
        """
        if self.cap_steps > 0:
            self.cap_steps -= 1
        else:
            self.h_cap = math.inf
        h = min(self.h_max, self.h_cap)
        if self.explicit:  # the stability limit inside the wall
            h = min([h] + [0.25 * self.t_contact[i] for i in range(3) if self.open[i] is not None])
        hist = self.previous
        if not hist or tau - hist[-1][0] >= 0.05 * min(self.t_contact):  # no round-off quotients
            hist.append((tau, gaps.copy()))
            del hist[:-3]
        if len(hist) == 3:
            (t0, g0), (t1, g1), (t2, g2) = hist
            d01, d12 = (g1 - g0) / (t1 - t0), (g2 - g1) / (t2 - t1)
            acc = np.minimum(2.0 * (d12 - d01) / (t2 - t0), 0.0)
            rate = d12 + acc * (tau - 0.5 * (t1 + t2))  # the fitted parabola's rate now
            for i in range(3):
                if self.open[i] is not None or gaps[i] <= 0.0:
                    continue
                g, r, a = gaps[i], rate[i], acc[i]
                if a < 0.0:
                    t_hit = (r + math.sqrt(r * r - 2.0 * a * g)) / -a
                elif r < 0.0:
                    t_hit = g / -r
                else:
                    continue
                h = min(h, 0.5 * t_hit + 0.25 * self.t_contact[i])
        if h != self.h_now:
            self.integrator.set_maximum_step_size(h)
            self.h_now = h


class DiscreteRun(_Run):
    """One run of the discrete plant, stepped by hand (see the module docstring)."""

    def execute(self) -> RawRun:
        eng, ch = self.eng, self.ch
        diagram, context = ch.diagram, self.eng.context
        h = ch.time_step
        self.prepare(context)
        status, message = Status.SUCCESS, ""
        self.record(self.t0, self.x0)
        n_steps = int(math.ceil((self.tau_end - self.tau0) / h - 1e-9)) if self.tau_end > self.tau0 else 0
        tau_old, x_old = self.tau0, self.x0.copy()
        self._x_prev = x_old
        g_old = self.points(self.pctx(context))[0] if ch.has_wall else None
        try:
            for n in range(1, n_steps + 1):
                update = diagram.EvalUniquePeriodicDiscreteUpdate(context)
                y = np.array(update.get_vector(0).CopyToVector())
                tau_new = self.tau0 + n * h
                context.SetTime(tau_new)
                context.SetDiscreteState(0, y)
                if not np.all(np.isfinite(y)):
                    raise Stop(Status.NONFINITE, f"{eng.name}: non-finite state at "
                               f"t = {self.t_nd(tau_new):.12g}")
                x_new = eng.to_external(y)
                if ch.has_wall:
                    g_new, _, rows = self.points(self.pctx(context))
                    self.events(context, tau_old, x_old, g_old, tau_new, x_new, g_new, rows)
                    if any(c is not None for c in self.open):
                        self.sample_forces(context, g_new)
                    g_old = g_new
                self.record_between(tau_old, x_old, tau_new, x_new)
                tau_old, x_old = tau_new, x_new
                if n % 64 == 0:
                    self.clock.check(self.t_nd(tau_new), self.t_end)
        except Stop as stop:
            status, message = stop.status, stop.message
        except RuntimeError as exc:  # the discrete contact solver failed
            status = Status.ENGINE_FAILURE
            message = (f"{eng.name}: Drake failed at t = {self.t_nd(context.get_time()):.12g}: "
                       f"{str(exc).splitlines()[0]}")
        if status.ok:
            x_final = (self.interpolate(tau_old - h, self._x_prev, tau_old, x_old, self.tau_end)
                       if tau_old > self.tau_end else x_old)
            t_final = self.t_end
        else:
            x_final, t_final = x_old, self.t_nd(tau_old)
        self.stats.update({"steps": n_steps, "time_step": h * self.alpha})
        return self.finish(status, message, t_final, x_final)

    @staticmethod
    def interpolate(sa, xa, sb, xb, s):
        w = (s - sa) / (sb - sa) if sb > sa else 1.0
        return (1.0 - w) * np.asarray(xa) + w * np.asarray(xb)

    def record_between(self, sa, xa, sb, xb):
        self._x_prev = xa
        tiny = 1e-12 * max(1.0, abs(self.t_end))
        while self.gi < len(self.grid) and self.grid[self.gi] <= self.t_nd(sb) + tiny:
            t = float(self.grid[self.gi])
            s = min(t / self.alpha, sb)
            self.samples_t.append(t)
            self.samples_x.append(self.interpolate(sa, xa, sb, xb, s))
            self.gi += 1

    def events(self, context, sa, xa, ga, sb, xb, gb, rows):
        """Onsets (gap through zero downwards) and separations (upwards) over the last step."""
        for i in range(3):
            c = self.open[i]
            if c is None and ga[i] > 0.0 >= gb[i]:
                w = ga[i] / (ga[i] - gb[i])
                s = sa + w * (sb - sa)
                x = self.interpolate(sa, xa, sb, xb, s)
                # the approach speed at onset: the interpolated velocity on this step's normal row
                speed = max(-float(rows[i] @ self.eng.to_internal(x)[3:]), 0.0)
                m_eff = self.effective_mass(self.pctx(context), rows[i])
                self.open_contact(context, i, self.t_nd(s), x, speed, m_eff)
            elif c is not None and ga[i] < 0.0 <= gb[i]:
                w = -ga[i] / (gb[i] - ga[i])
                s = sa + w * (sb - sa)
                x = self.interpolate(sa, xa, sb, xb, s)
                self.end_contact(i, self.t_nd(s), x[3:])
