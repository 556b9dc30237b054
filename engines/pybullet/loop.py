"""The PyBullet engines' loop: ``stepSimulation`` by hand on the grid τ0 + n Δτ, with the contact
records read from PyBullet's own contact points.

PyBullet's step (Bullet's ``btMultiBodyDynamicsWorld``) is semi-implicit Euler with a
velocity-level contact solve: collision detection at q_n; v* = v_n + Δτ M⁻¹(q_n) (u_n - b(q_n, v_n))
(joint damping -c̄ θ̇_n and the forcing torque u_n = q̄1 cos(ω̄1 τ_n), set by ``TORQUE_CONTROL``
before the step, are explicit); then a complementarity problem for the contact impulses
Λ ≥ 0 (projected Gauss-Seidel) with the target normal velocity

    J v_{n+1} = e max(-J v*, 0) [if -J v* ≥ restitution threshold]  - d/Δτ [d > 0, predictive]
                                                                     + ERP |d|/Δτ [d ≤ 0, penetration]

(d the contact distance at q_n, plus the contact slop), v_{n+1} = v* + M⁻¹ Jᵀ Λ,
q_{n+1} = q_n + Δτ v_{n+1}.  Nothing in the loop changes that step: the loop only *records*.

**Records.**  After each step, ``getContactPoints`` of the chain and the wall gives, per point,
the contact distance d_n at q_n and the normal force of the step (impulse / Δτ).  A point's
*contact* is a run of steps in which its force is positive, flights of at most
:func:`gap_steps` (e) steps without force included (a point resting on a wall with
restitution rattles: it leaves it for 2 e / (1 - e) steps or so between impulses);

* each contact that starts in the run is an :class:`Impact`: ``t`` the onset, the zero of the
  gap's linear model through PyBullet's distances -- between q_{n-1} and q_n where d_{n-1} > 0 ≥ d_n
  (the point reached the wall during the step before the impulse), ahead of q_n by
  d_n / ((d_{n-1} - d_n)/Δτ) (at most a step) where d_n > 0 (a predictive contact: the solver
  acted before the point reached the wall); ``psi`` interpolated there; ``dpsi_minus`` = v_n
  (the velocity the impulse step starts from) and ``dpsi_plus`` the velocity after the first
  run of impulse steps after which the point moves away from the wall (its gap grows; one
  step with the corrected settings, several with predictive contacts, the contact's end if
  it never does), so -ḣ⁺/ḣ⁻ (stats ``restitution``, with PyBullet's Jacobian at the onset)
  is the restitution PyBullet produced;
* a contact lasting more than max(PHASE_STEPS, 2 gap_steps(e)) steps is also a :class:`ContactPhase` [onset,
  end of its last impulse step] with the normal force of every step (units of M1/l1; zero in
  the flights within it, so the impulse ∫ f dτ is the wall's); once a flight has ended on the
  wall again the point rests, and its later flights stay within the contact until the free
  motion stops pressing it into the wall (:meth:`StepRun.lifts_off`: the rattle's flights
  grow without bound as the pressing fades, so no length decides the lift-off);
* a run that starts with a point deeper than ``gap_tol`` in the wall goes on with that contact
  (no Impact: the run before it had it); at a gap in [-gap_tol, 0] moving in, an onset at t0.

Output samples and a final time off the step grid are interpolated linearly between steps
(first order, like the scheme).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mbxval.reference.geometry import POINT_NAMES
from mbxval.reference.results import ContactPhase, Impact, SimulationError, Status

from ..plumbing import RattleGuard, Stop, WallClock
from ..protocol import RawRun

__all__ = ["StepRun", "GAP_STEPS", "PHASE_STEPS", "MAX_GAP_STEPS", "MAX_DEPTH", "gap_steps"]

#: flights of at most this many steps without force stay within one contact (the least; see
#: :func:`gap_steps`), and a contact longer than PHASE_STEPS steps (at least) is a contact phase:
#: an impact with the corrected settings takes one step (a few with PyBullet's predictive contacts)
GAP_STEPS, PHASE_STEPS = 3, 10
#: the most steps of flight :func:`gap_steps` merges (e <= 0.96)
MAX_GAP_STEPS = 100
#: a run may start inside the wall, but not deeper than this (units of l1)
MAX_DEPTH = 0.1
#: a contact phase keeps at most this many force samples (means over blocks of steps); the stats
#: at most this many impacts' restitutions
MAX_FORCE_SAMPLES = MAX_IMPACT_STATS = 4000


def gap_steps(e: float) -> int:
    """Flights of at most this many steps stay within one contact, for restitution e.

    A point at rest on the wall (pressed at a gap acceleration a < 0) rattles in PyBullet's
    step with restitution: an impulse step sends it off at e u (u its approach speed), it is
    back after about 2 e u / (|a| Δτ) steps, arriving at e u plus one to two steps' gain
    (the landing's phase in its step, and the impulse step's own v* = v + a Δτ): the rattle is
    stationary at u = c |a| Δτ / (1 - e), 1 <= c <= 2, with flights of 2 c e / (1 - e) steps;
    flights up to 4 e / (1 - e) steps, plus the landing step and one, are merged (38 at e = 0.9;
    measured on unequal-rods-collapse's rest: 20 to 37).  As Δτ → 0 the rattle's amplitude
    ~ u Δτ vanishes: it is PyBullet's resting contact.  At e = 1 there is no rest (each bounce
    gains |a| Δτ), and above e = 0.96 the merged flights would exceed MAX_GAP_STEPS: there a
    resting point is a rattle of impacts.
    """
    if e >= 1.0:
        return GAP_STEPS
    return int(min(MAX_GAP_STEPS, max(GAP_STEPS, math.ceil(4.0 * e / (1.0 - e)) + 2)))


def _block_means(t, f, most: int):
    """At most ``most`` samples of a force sampled every step: means over blocks of consecutive
    steps (times and forces), which keep its impulse -- a rattling point's force is nonzero on
    single steps, so every k-th sample would alias it."""
    t, f = np.asarray(t, float), np.asarray(f, float)
    if t.size <= most:
        return t.tolist(), f.tolist()
    stride = math.ceil(t.size / most)
    starts = np.arange(0, t.size, stride)
    counts = np.diff(np.r_[starts, t.size])
    return (np.add.reduceat(t, starts) / counts).tolist(), (np.add.reduceat(f, starts) / counts).tolist()


@dataclass
class _Contact:
    """One point's contact in progress (times non-dimensional)."""

    t_on: float
    #: (psi, dpsi_minus) of the onset until the rebound gives dpsi_plus (None: resumed from the
    #: run's start, or already recorded)
    onset: tuple | None
    last: int  # index of its last step with force
    t_last: float  # the end of that step
    #: a flight within it has ended on the wall again: the point rests (rattles) on the wall
    resting: bool = False
    #: PyBullet's distances [m] of the point at the starts of the steps of the flight in progress
    flight: list = field(default_factory=list)
    force_t: list = field(default_factory=list)
    force: list = field(default_factory=list)


class StepRun:
    """One run of the engine's chain from (x0, t0) to t_end, sampled on ``grid``."""

    def __init__(self, engine, x0, t0: float, grid, t_end: float):
        self.eng = eng = engine
        self.ch = eng.chain
        o = eng.options
        self.alpha = eng.alpha
        self.h = self.ch.time_step  # [s]
        self.tau0, self.tau_end = float(t0) / self.alpha, float(t_end) / self.alpha
        self.t0, self.t_end = float(t0), float(t_end)
        self.x0 = np.asarray(x0, float)
        self.grid = np.asarray(grid, float)
        self.gi = 0
        self.samples_t, self.samples_x = [], []
        ph = eng.physical
        self.amplitude, self.omega = ph.forcing_amplitude, ph.forcing_frequency
        self.l1 = ph.length[0]
        self.force_unit = eng.scaling.M1 / self.l1  # N per unit of M1/l1
        self.gap_tol = o["gap_tol"] * self.l1
        self.gap_steps = gap_steps(ph.restitution)
        self.phase_steps = max(PHASE_STEPS, 2 * self.gap_steps)
        self.open: list[_Contact | None] = [None, None, None]
        self.impacts, self.contacts, self.e_eff = [], [], []
        self.d_prev = np.full(3, math.inf)
        self.clock = WallClock(eng.name, o["wall_clock_limit"], self._cause)
        self.rattle = RattleGuard(o["max_rattle_impacts"])
        self.window = 2.0 * math.pi / (eng.scenario.params.omega1 * o["steps_per_period"])
        self.max_events = o["max_events_per_step"]
        self.recent = deque()
        self.stats = {"contacts": 0, "contact_phases": 0, "open_contacts": 0, "max_penetration": 0.0}

    # -- the loop ------------------------------------------------------------------------
    def execute(self) -> RawRun:
        eng, ch, h = self.eng, self.ch, self.h
        y = eng.to_internal(self.x0)
        ch.set_state(y[:3], y[3:])
        if ch.has_wall:
            self.check_start(y)
        self.record(self.t0, self.x0)
        n_steps = int(math.ceil((self.tau_end - self.tau0) / h - 1e-9)) if self.tau_end > self.tau0 else 0
        status, message = Status.SUCCESS, ""
        x_old, tau_old = self.x0, self.tau0
        self.x_prev = x_old
        n = 0
        try:
            for n in range(1, n_steps + 1):
                ch.step(self.amplitude * math.cos(self.omega * tau_old))
                y = ch.state()
                tau_new = self.tau0 + n * h
                if not np.all(np.isfinite(y)):
                    raise Stop(Status.NONFINITE, f"{eng.name}: non-finite state at t = "
                               f"{self.alpha * tau_new:.12g}")
                x_new = eng.to_external(y)
                if ch.has_wall:
                    self.events(n, tau_old, x_old, x_new)
                self.record_between(tau_old, x_old, tau_new, x_new)
                self.x_prev, x_old, tau_old = x_old, x_new, tau_new
                if n % 64 == 0:
                    self.clock.check(self.alpha * tau_new, self.t_end)
        except Stop as stop:
            status, message = stop.status, stop.message
            n_steps = n
        if status.ok:
            t_final = self.t_end
            x_final = (self.interpolate(tau_old - h, self.x_prev, tau_old, x_old, self.tau_end)
                       if tau_old > self.tau_end else x_old)
        else:
            t_final, x_final = self.alpha * tau_old, x_old
        self.stats.update({"steps": n_steps, "time_step": h * self.alpha})
        return self.finish(status, message, t_final, np.asarray(x_final, float))

    # -- samples ---------------------------------------------------------------------------
    @staticmethod
    def interpolate(sa, xa, sb, xb, s):
        w = (s - sa) / (sb - sa) if sb > sa else 1.0
        return (1.0 - w) * np.asarray(xa) + w * np.asarray(xb)

    def record(self, t, x):
        tiny = 1e-12 * max(1.0, abs(self.t_end))
        while self.gi < len(self.grid) and self.grid[self.gi] <= t + tiny:
            self.samples_t.append(float(self.grid[self.gi]))
            self.samples_x.append(np.asarray(x, float).copy())
            self.gi += 1

    def record_between(self, sa, xa, sb, xb):
        tiny = 1e-12 * max(1.0, abs(self.t_end))
        while self.gi < len(self.grid) and self.grid[self.gi] <= self.alpha * sb + tiny:
            t = float(self.grid[self.gi])
            self.samples_t.append(t)
            self.samples_x.append(self.interpolate(sa, xa, sb, xb, min(t / self.alpha, sb)))
            self.gi += 1

    # -- contact records -------------------------------------------------------------------
    def check_start(self, y):
        """Refuse states deep in the wall; resume contacts the run starts inside of (a gap below
        -gap_tol), onsets at t0 for points at the wall moving in (PyBullet's distances and Jacobians)."""
        gaps = self.ch.gaps()
        rates = None
        for i in range(3):
            if gaps[i] < -MAX_DEPTH * self.l1:
                raise SimulationError(f"{self.eng.name}: the initial state is deep in the wall: h{i + 1} = "
                                      f"{gaps[i] / self.l1:.6g} < -{MAX_DEPTH} (Eq. 36)")
            if gaps[i] < -self.gap_tol:
                self.open[i] = _Contact(t_on=self.t0, onset=None, last=0, t_last=self.t0)
            elif gaps[i] <= 0.0:
                if rates is None:
                    rates = self.ch.point_jacobians(y[:3])[:, 1, :] @ y[3:]
                if rates[i] < 0.0:
                    self.start(i, 0, self.t0, self.x0, self.x0, abs(rates[i]))
        self.d_prev = np.full(3, math.inf)  # no step before the first

    def events(self, n, tau_a, x_a, x_b):
        """The contacts of step n (from τ_a, state x_a, to x_b): PyBullet's distances at x_a, forces."""
        dist, force = self.ch.contacts()
        if np.isfinite(dist).any():
            self.stats["max_penetration"] = max(self.stats["max_penetration"], float(-dist.min()) / self.l1)
        h, a = self.h, self.alpha
        for i in range(3):
            c = self.open[i]
            if force[i] > 0.0:
                if c is None:
                    t_on, speed, before = self.onset(i, tau_a, dist[i])
                    x_on = self.interpolate(tau_a - h, self.x_prev, tau_a, x_a, t_on / a) if before else \
                        self.interpolate(tau_a, x_a, tau_a + h, x_b, t_on / a)
                    c = self.start(i, n, t_on, x_on, x_a, speed)
                elif c.last < n - 1:  # a flight ended on the wall again
                    c.resting = True
                c.last, c.t_last = n, a * (tau_a + h)
                c.flight.clear()
                self.sample(c, a * tau_a, force[i])
            elif c is not None:
                if c.onset is not None and c.last == n - 1 and self.separating(i, dist):
                    self.end_impulse(i, c, x_a)  # a run of impulse steps ended and the point moves away
                c.flight.append(dist[i])
                if self.lifts_off(c, n):
                    self.close(i, x_a)
                else:
                    self.sample(c, a * tau_a, 0.0)
        self.d_prev = dist

    def lifts_off(self, c, n) -> bool:
        """Whether the flight in progress ends point i's contact: after gap_steps(e) steps for an
        impact; for a resting (rattling) point once the free motion stops pressing it into the
        wall -- the gap's acceleration in the flight, PyBullet's distances' second difference
        (exact for its semi-implicit Euler step, whose positions move by Δτ v_{k+1}), is
        non-negative (the reference's lift-off condition: its multiplier reaching 0) while the
        point moves away (a rattle bounce on its way down when the pressing ends is the last
        of the rest) -- or the point is out of PyBullet's contact range."""
        if not c.resting:
            return n - c.last > self.gap_steps
        d = c.flight[-3:]
        if not all(math.isfinite(v) for v in d):
            return True
        return len(d) == 3 and d[2] - 2.0 * d[1] + d[0] >= 0.0 and d[2] > d[1]

    def separating(self, i, dist) -> bool:
        """Whether point i's gap grew over the last step (PyBullet's distances at its two ends)."""
        d, dp = dist[i], self.d_prev[i]
        return not (math.isfinite(d) and math.isfinite(dp)) or d >= dp

    def onset(self, i, tau_a, d):
        """(t_on, approach speed [l1 per unit t], onset before the step?) of point i's impulse at step
        from τ_a, its contact distance there ``d`` [m] and the previous one (the gap's linear model)."""
        h, a, dp = self.h, self.alpha, self.d_prev[i]
        rate = (d - dp) / h if math.isfinite(dp) else math.nan  # [m/s], < 0 approaching
        speed = -rate / (a * self.l1) if math.isfinite(rate) else math.nan
        if d <= 0.0 < dp:
            return a * (tau_a - h * d / (d - dp)), speed, True
        if d > 0.0 and math.isfinite(rate) and rate < 0.0:
            return a * (tau_a + min(h, -d / rate)), speed, False
        return a * tau_a, speed, True

    def start(self, i, n, t_on, x_on, x_minus, speed):
        """Open point i's contact: onset at t_on with state x_on; the impulse starts from x_minus."""
        c = _Contact(t_on=t_on, onset=(x_on[:3].copy(), np.asarray(x_minus)[3:].copy()), last=n, t_last=t_on)
        self.open[i] = c
        self.stats["contacts"] += 1
        self.recent.append(t_on)
        while self.recent and self.recent[0] < t_on - self.window:
            self.recent.popleft()
        if len(self.recent) > self.max_events:
            raise Stop(Status.MAX_EVENTS, f"{self.eng.name}: more than {self.max_events} contacts within one "
                       f"step ({self.window:.3g}) at t = {t_on:.12g}, constraint {i + 1}")
        if math.isfinite(speed) and self.rattle.update(i + 1, t_on, speed):
            raise Stop(Status.IMPACT_ACCUMULATION, self.rattle.message(self.eng.name, POINT_NAMES[i + 1]))
        return c

    def end_impulse(self, i, c, x_plus):
        """The impulse run of point i's contact ended: its Impact with the velocity after it."""
        psi, dpsi_minus = c.onset
        c.onset = None
        dpsi_plus = np.asarray(x_plus, float)[3:].copy()
        self.impacts.append(Impact(t=c.t_on, constraint=i + 1, psi=psi, dpsi_minus=dpsi_minus, dpsi_plus=dpsi_plus))
        if len(self.e_eff) < MAX_IMPACT_STATS:
            self.e_eff.append(self.eng.restitution_of(i, psi, dpsi_minus, dpsi_plus))

    def sample(self, c, t, f):
        c.force_t.append(t)
        c.force.append(f / self.force_unit)

    def close(self, i, x, *, at_end=False):
        """End point i's contact (state x at its end: the Impact's post-impact velocity if the
        point never moved away within it)."""
        c = self.open[i]
        if c.onset is not None:
            self.end_impulse(i, c, x)
        self.open[i] = None
        steps = (c.t_last - c.t_on) / (self.alpha * self.h)
        if steps > self.phase_steps:
            k = len(c.force_t)
            while k and c.force_t[k - 1] >= c.t_last:  # the flight after its last impulse is not in it
                k -= 1
            ft, fv = _block_means(c.force_t[:k], c.force[:k], MAX_FORCE_SAMPLES)
            self.stats["contact_phases"] += 1
            self.contacts.append(ContactPhase(t_start=c.t_on, t_end=c.t_last, constraint=i + 1,
                                              force_t=tuple(ft), force=tuple(fv)))
        if at_end:
            self.stats["open_contacts"] += 1

    def _cause(self) -> str:
        n = sum(c is not None for c in self.open)
        return f"{len(self.impacts)} impacts so far" + (f", {n} point(s) on the wall" if n else "")

    def finish(self, status, message, t_final, x_final) -> RawRun:
        for i in range(3):
            if self.open[i] is not None:
                self.close(i, x_final, at_end=True)
        self.impacts.sort(key=lambda imp: imp.t)
        self.contacts.sort(key=lambda ph: ph.t_start)
        self.stats["restitution"] = list(self.e_eff)
        if self.e_eff:
            e = np.array([v for v in self.e_eff if math.isfinite(v)])
            if e.size:
                self.stats.update({"restitution_median": float(np.median(e)), "restitution_min": float(e.min()),
                                   "restitution_max": float(e.max())})
        return RawRun(t=np.array(self.samples_t), x=np.array(self.samples_x).reshape(-1, 6), t_final=t_final,
                      x_final=x_final, impacts=self.impacts, contacts=self.contacts, stats=self.stats,
                      status=status, message=message)
