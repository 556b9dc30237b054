"""Event-driven integration with a rigid wall, shared by the Exudyn engines: impacts, resting
contact held by Exudyn's joints, releases.

The driver walks a lattice t0 + k h (h = the scenario's step 2π/(ω1 N), non-dimensional)
and after each step looks at the gaps of Eq. 36 *as the engine computes them* (Exudyn marker
positions) and, for held points, at the wall's normal forces *as Exudyn's solver computes
them* (the wall joints' Lagrange multipliers).  Everything it needs from an engine is the
small :class:`Stepper` interface, so the explicit minimal-coordinate solver and the implicit
redundant-coordinate solver share one event logic.  The contact rules are those of
CONTACT_RULE.md (:mod:`.contact`).

Two paths walk the lattice.  In free flight on a fixed step (every point free, none just
released, every gap positive, at a lattice node) Exudyn takes a *chunk* of lattice steps in
one solver call and records the points' positions and the coordinates after every step
(:mod:`.chunks`); the loop keeps the chunk's steps up to the first one that needs a closer
look -- a gap that closes, one that comes within grazing distance, a non-finite state --
rewinds to the node before it (the recorded state, exactly) and takes that step by the
*step-by-step* path below, one lattice step per solver call (while points are held the
engine's implicit solver takes that call in substeps of its own, ``Stepper.hs``).  Both
paths give the same lattice states (to round-off; exudyn-redundant projects its joints once
per chunk instead of after every step, see :mod:`.redundant`), and the step-by-step path
decides every event.

Per step [t, t_next] (snapshot S taken at t):

* **crossing**: a free gap h_i that is positive at t and negative at t_next brackets a root;
  it is located by Brent's method on s -> h_i(state after one solver step of length s from
  S), to ``event_tol`` in time (the solver's own step, partial, so the located state is
  exactly the engine's trajectory).  Of several gaps crossing in one step the earliest wins.
* **grazing**: a gap positive at both ends but with a minimum inside the step (h_i' < 0 at t,
  > 0 at t_next, checked only when the point is within reach of the wall) is minimised over
  the step by the same partial steps; a negative minimum brackets a root as above.
* **restart after an impact**: a step that starts on the wall (h_i <= 0, an impact located
  on its far side) with the gap opening, and ends inside it, is a re-entry within one step:
  it is bracketed from the first point where the gap is positive again (halving s).  A point
  that has just left the wall with zero rate (a release) counts as still touching until its
  gap is positive beyond round-off; only a penetration deeper than ``gap_tol`` is a re-entry.
* **impact** (rule 1): the touching points T (the located one, the held ones, any other
  within ``event_tol`` of the wall) take the generalised Newton rule of Eq. 20-23 on the
  active set (:func:`~.contact.impact_active_set`); exactly simultaneous impacts are one
  impact with |A| = 2.  An approaching point slower than ``v_stick`` whose free motion
  presses it into the wall sticks (e = 0 for it: recorded as one impact with post-impact
  normal rate 0).  One Impact per approaching point of A.  The step is then completed to
  the same lattice node: events do not shift the lattice.
* **resting contact** (rule 2): after every event (and at the start) the touching points at
  rest (|h_i'| at round-off) are settled by the LCP of :func:`~.contact.held_set`; the held
  set H is handed to the stepper (:meth:`Stepper.hold`: Exudyn's wall joints of H active,
  implicit solver, consistent accelerations and multipliers).
* **release** (rule 3): a held point whose normal force (Exudyn's multiplier after each
  step) changes sign is released at the root of s -> N_k(partial step from S), located by
  Brent's method to ``event_tol``; the held set is then recomputed without it.  No impact.
* **records** (rule 4): a ContactPhase per held phase of a point, with normal-force samples
  (non-dimensional, units of M1/l1) at its start, at the output grid times inside it and at
  its end.
* **rattling**: with ``persistent_contact`` False an impact with |h_i'-| < v_stick while the
  free motion presses the point into the wall, or a resting start, stops the run
  (Status.IMPACT_ACCUMULATION).  ``max_rattle_impacts`` consecutive impacts of one point,
  each less than one lattice step after the last, with the free motion pressing the point
  into the wall (an e = 1 rattle under damping never reaches v_stick), stop it too, and more
  than ``max_events_per_step`` impacts in one lattice step give Status.MAX_EVENTS.
* **penetration**: ``gap_tol`` is the one penetration tolerance; a crossing located to
  event_tol in time leaves the gap up to |h_i'| event_tol inside the wall, so an initial
  state may have h_i down to -(gap_tol + |h_i'| event_tol) (:func:`allowed_penetration`).
* **wall clock**: the ``wall_clock_limit`` is checked once per step, held steps included, and
  once per chunk (Status.TIME_LIMIT, the message names the impacts of the last second and
  the step); each check also reports the time reached to the caller's progress callback
  (:class:`~mbxval.engines.plumbing.WallClock`).

Output samples on the grid are taken by a partial solver step from the lattice state before
them, so the lattice (and the result) does not depend on the output grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from mbxval.reference.results import ContactPhase, Impact, SimulationError, Status

from ..plumbing import GAP_TOL, Stop, WallClock, hermite_min
from ..protocol import RawRun
from .chunks import RecordedSteps
from .contact import Stepper, held_set, impact_active_set

__all__ = ["Stepper", "EventOptions", "run_event_driven", "allowed_penetration"]


@dataclass(frozen=True)
class EventOptions:
    """The loop's settings (the engine's parsed options; see the module docstring)."""

    engine: str
    restitution: float
    has_wall: bool
    event_tol: float = 1e-12
    v_stick: float = 1e-6
    max_events_per_step: int = 1000
    max_rattle_impacts: int = 100  # 0: off
    gap_tol: float = GAP_TOL
    wall_clock_limit: float = 3600.0
    persistent_contact: bool = True


def allowed_penetration(gap_tol: float, event_tol: float, rates) -> np.ndarray:
    """The deepest gaps (3,) a state of this loop may have, units of l1: gap_tol plus what a
    crossing located to ``event_tol`` in time leaves, |h_i'| event_tol (rates: h_i', (3,))."""
    return gap_tol + event_tol * np.abs(np.asarray(rates, float))


class _Phase:
    """An open contact phase of one point: start time and force samples."""

    def __init__(self, t: float, force: float):
        self.t0 = t
        self.force_t, self.force = [t], [force]


class _Run(RecordedSteps):
    """One event-driven run (state of the driver; chunks of quiet steps: :class:`.chunks.RecordedSteps`)."""

    def __init__(self, stepper: Stepper, opt: EventOptions):
        self.s, self.opt = stepper, opt
        self.impacts: list[Impact] = []
        self.contacts: list[ContactPhase] = []
        self.phases: dict[int, _Phase] = {}
        self.fresh: set[int] = set()  # points that left the wall with zero rate (released)
        self.samples_t: list[float] = []
        self.samples_x: list[np.ndarray] = []
        self.samples_f: list[dict] = []
        self.vmax = 1.0  # running bound of |h'| for the grazing test
        self.evaluations = 0
        self.grazing_checks = 0
        self.releases = 0
        self.end_rates = None  # (t, gap rates) at the end of the last step, when known
        self.forces0 = np.zeros(3)  # held points' forces at the start of the step
        self.last_impact = [None, None, None]
        self.rattle = [0, 0, 0]
        self.clock: WallClock | None = None

    # -- helpers ---------------------------------------------------------------
    def gaps_after(self, snap, t: float, s: float) -> np.ndarray:
        """Gaps after a solver step of length s from snapshot ``snap`` taken at time t."""
        self.evaluations += 1
        self.s.restore(snap)
        if s > 0.0:
            self.s.advance(t + s)
        return self.s.gap_values()

    def forces_after(self, snap, t: float, s: float) -> np.ndarray:
        self.gaps_after(snap, t, s)
        return self.s.contact_forces()

    def root(self, snap, t, i, a, b, fb=None) -> float:
        """Root of gap i in (a, b] (gap(a) > 0 > gap(b); ``fb``: gap(b) if known), to event_tol."""
        def f(s):
            if s == b and fb is not None:
                return float(fb)
            self.evaluations += 1
            self.s.restore(snap)
            if s > 0.0:
                self.s.advance(t + s)
            return self.s.gap_value(i)
        return brentq(f, a, b, xtol=self.opt.event_tol, rtol=4 * np.finfo(float).eps, maxiter=200)

    def sample(self, t: float, x: np.ndarray):
        self.samples_t.append(float(t))
        self.samples_x.append(np.array(x, dtype=float))
        if self.s.held:
            f = self.s.contact_forces()
            self.samples_f.append({k: float(f[k]) for k in self.s.held})
        else:
            self.samples_f.append({})

    def rest_tol(self, x) -> float:
        """A gap rate at round-off (non-dimensional), the reference engine's scale."""
        return 1e-12 * (1.0 + float(np.sum(np.abs(x[3:]))))

    def still_tol(self, x) -> float:
        """The gap rate below which a touching point counts as at rest when it is settled
        (non-dimensional): the round-off of a held state an engine hands back (its implicit
        steps' Newton tolerance, ~1e-12 relative), with margin; far below v_stick."""
        return 1e-10 * (1.0 + float(np.sum(np.abs(x[3:]))))

    def penetrating(self, g, held) -> list:
        """Free points inside the wall, a just-released one only beyond ``gap_tol``."""
        return [i for i in range(3) if i not in held and g[i] < 0.0
                and not (i in self.fresh and g[i] >= -self.opt.gap_tol)]

    # -- event search within one step --------------------------------------------
    def find_crossing(self, snap, t, t_next, g0, g1):
        """Earliest (s, i) with a free gap i crossing zero in (0, s_end], s_end = t_next - t,
        or None.  The solver is at the end of the step on entry; on a None return it is left
        there."""
        s = self.s
        held = s.held
        s_end = t_next - t
        previous = self.end_rates
        # grazing candidates: positive at both ends, within reach of the wall
        near = [i for i in range(3) if i not in held and i not in self.fresh and g1[i] >= 0.0 and g0[i] > 0.0
                and min(g0[i], g1[i]) < 4.0 * s.h * self.vmax + 1e-3]
        rates1 = s.gap_rates() if near else None
        self.end_rates = (t_next, rates1) if near else None
        end = None
        rates0 = None

        def start_rates():
            nonlocal end, rates0
            if rates0 is None and previous is not None and previous[0] == t:
                rates0 = previous[1]  # the previous step ended here, no event since
            if rates0 is None:
                if end is None:
                    end = s.snapshot()
                s.restore(snap)
                rates0 = s.gap_rates()
            return rates0

        cands = []
        for i in self.penetrating(g1, held):
            if g0[i] > 0.0 and i not in self.fresh:
                cands.append((i, 0.0, s_end, g1[i]))
                continue
            # the step started on the wall (an impact located on its far side, or a release):
            # only an opening gap may close again
            if i not in self.fresh and start_rates()[i] <= 0.0:
                s.restore(snap)
                raise Stop(Status.IMPACT_ACCUMULATION,
                           self.accumulation_message(t, i, "the point does not leave the wall after the impact"))
            cands.append((i, self.opening(snap, t, i, s_end), s_end, g1[i]))
        if near:
            r0 = start_rates()
            self.vmax = max(self.vmax, float(np.max(np.abs(r0))), float(np.max(np.abs(rates1))))
            for i in near:
                if not (r0[i] < 0.0 < rates1[i]):
                    continue
                if hermite_min(g0[i], r0[i] * s_end, g1[i], rates1[i] * s_end) > 1e-6:
                    continue
                self.grazing_checks += 1
                res = minimize_scalar(lambda x, i=i: float(self.gaps_after(snap, t, x)[i]), bounds=(0.0, s_end),
                                      method="bounded", options={"xatol": 1e-9 * s_end})
                if res.fun < 0.0:
                    cands.append((i, 0.0, float(res.x), float(res.fun)))
        if not cands:
            if end is not None:
                s.restore(end)
            return None
        self.end_rates = None  # the step will not reach t_next
        best = None
        for i, a, b, fb in cands:
            root = self.root(snap, t, i, a, b, fb)
            if best is None or root < best[0]:
                best = (root, i)
        return best

    def find_release(self, snap, t, s_end, forces1):
        """Earliest (s, k) in (0, s_end] where a held point's normal force reaches zero, or None
        (located by Brent's method on partial steps; the solver is moved)."""
        best = None
        for k in self.s.held:
            if forces1[k] > 0.0:
                continue
            if self.forces0[k] <= 0.0:  # held at a force already at zero (round-off): leaves now
                r = 0.0
            else:
                f = lambda x, k=k: float(self.forces_after(snap, t, x)[k])  # noqa: E731
                r = brentq(f, 0.0, s_end, xtol=self.opt.event_tol, rtol=4 * np.finfo(float).eps, maxiter=200)
            if best is None or r < best[0]:
                best = (r, k)
        return best

    def opening(self, snap, t, i, s_end) -> float:
        """First s = s_end / 2^k with gap i open (> 0) after a step that starts on the wall."""
        trial = 0.5 * s_end
        for _ in range(60):
            if self.gaps_after(snap, t, trial)[i] > 0.0:
                return trial
            trial *= 0.5
        self.s.restore(snap)
        raise Stop(Status.IMPACT_ACCUMULATION, self.accumulation_message(t, i, "the gap does not reopen"))

    def accumulation_message(self, t, i, why):
        tail = ("persistent contact is disabled (persistent_contact = false)" if not self.opt.persistent_contact
                else "the point can neither rebound nor rest")
        return (f"{self.opt.engine}: impacts accumulate at t = {t:.12g} on constraint {i + 1} "
                f"(point O{i + 2}): {why}; {tail}")

    # -- contact phases -------------------------------------------------------------
    def open_phase(self, t, k, force):
        self.phases[k] = _Phase(t, force)

    def close_phase(self, t, k, force):
        ph = self.phases.pop(k)
        inside = [(ts, fd[k]) for ts, fd in zip(self.samples_t, self.samples_f)
                  if ph.t0 < ts < t and k in fd]
        force_t = ph.force_t + [ts for ts, _ in inside] + [float(t)]
        force = ph.force + [f for _, f in inside] + [float(force)]
        self.contacts.append(ContactPhase(t_start=float(ph.t0), t_end=float(t), constraint=k + 1,
                                          force_t=tuple(force_t), force=tuple(force)))
        self.rattle[k] = 0
        self.last_impact[k] = None

    def settle(self, t, exclude=()):
        """Rule 2 after an event: hold the touching points at rest that the LCP holds."""
        s, opt = self.s, self.opt
        if not opt.has_wall:
            return
        g, gd, x = s.gap_values(), s.gap_rates(), s.state()
        tol = self.still_tol(x)
        before = tuple(s.held)
        # the held points (at rest by construction) and the touching points at rest
        resting = [i for i in range(3) if i not in exclude
                   and (i in before or (g[i] <= opt.gap_tol and abs(gd[i]) <= tol))]
        forces = s.contact_forces() if before else np.zeros(3)
        H = ()
        if resting:
            if not s.can_hold:
                raise Stop(Status.IMPACT_ACCUMULATION, self.accumulation_message(
                    t, resting[0], "the point rests on the wall and this stepper cannot hold it"))
            found = held_set(s, resting)
            if found is None:
                raise Stop(Status.ENGINE_FAILURE, f"{opt.engine}: no held set satisfies the contact "
                                                  f"conditions at t = {t:.12g} (points {resting})")
            H = found[0]
            if H and not opt.persistent_contact:
                i = [k for k in H if k not in before][0] if set(H) - set(before) else H[0]
                raise Stop(Status.IMPACT_ACCUMULATION, self.accumulation_message(
                    t, i, "the point rests on the wall, pressed into it"))
        for k in before:
            if k not in H:
                self.close_phase(t, k, forces[k])
                self.fresh.add(k)
        if H != before:
            s.hold(H)
        f = s.contact_forces()
        for k in H:
            if k not in before:
                self.open_phase(t, k, float(f[k]))
                self.fresh.discard(k)
                self.clock.event()
        for k in resting:
            if k not in H:
                self.fresh.add(k)  # at rest on the wall, free motion leaving it
        self.forces0 = f
        self.end_rates = None

    def release(self, t, k):
        """Rule 3: the force of held point k reached zero; recompute the held set without it."""
        self.releases += 1
        self.settle(t, exclude=(k,))

    # -- impacts at the located crossing ------------------------------------------------
    def resolve(self, t, first):
        s, opt = self.s, self.opt
        g, gd, x = s.gap_values(), s.gap_rates(), s.state()
        self.vmax = max(self.vmax, float(np.max(np.abs(gd))))
        v_eps = 1e-13 * max(1.0, float(np.max(np.abs(x[3:]))))
        held = tuple(s.held)
        # touching: the located point, the held ones, any other within event_tol of the wall
        # (a just-released one: within gap_tol)
        touching = sorted(set(held) | {first} | {
            j for j in range(3)
            if g[j] <= (opt.gap_tol if j in self.fresh else max(1e-13, 4.0 * opt.event_tol * abs(gd[j])))})
        approaching = [j for j in touching if j not in held and gd[j] < -v_eps]
        if not approaching:
            self.settle(t)
            return
        e = {j: (0.0 if j in held else opt.restitution) for j in touching}
        for j in approaching:
            if -gd[j] < opt.v_stick and s.free_gap_acceleration(j) < 0.0:
                if not opt.persistent_contact:
                    raise Stop(Status.IMPACT_ACCUMULATION, self.accumulation_message(
                        t, j, f"pre-impact gap velocity {gd[j]:.3g} is below v_stick = {opt.v_stick:g} "
                              "and the free motion presses the point into the wall"))
                e[j] = 0.0  # sticks: a plastic impact, then held
        found = impact_active_set(s, touching, e)
        if found is None:
            raise Stop(Status.ENGINE_FAILURE, f"{opt.engine}: no active set satisfies the impact "
                                              f"conditions at t = {t:.12g} (points {touching})")
        A, vp, _, _ = found
        forces = s.contact_forces() if held else np.zeros(3)
        s.set_velocity(vp)
        xp = s.state()
        for j in A:
            if j in approaching:
                self.impacts.append(Impact(t=float(t), constraint=j + 1, psi=x[:3].copy(),
                                           dpsi_minus=x[3:].copy(), dpsi_plus=xp[3:].copy()))
                self.clock.event()
                self.check_rattling(t, j, gd[j])
        self.end_rates = None
        # held points the impact lifted off end their phase here (at their pre-impact force)
        gd_after = s.gap_rates()
        tol = self.rest_tol(xp)
        lifted = [k for k in held if gd_after[k] > tol]
        for k in lifted:
            self.close_phase(t, k, forces[k])
            self.fresh.add(k)
        if lifted:
            s.hold(tuple(k for k in held if k not in lifted))
        self.settle(t)

    def check_rattling(self, t, j, rate):
        """Stop when ``max_rattle_impacts`` consecutive impacts of one point came less than one
        lattice step apart while the free motion presses it into the wall (with e = 1 and
        damping such a tip bounces ever faster; the v_stick rule alone would wait for
        ~1/(c v_stick) impacts)."""
        last = self.last_impact[j]
        self.rattle[j] = self.rattle[j] + 1 if (last is not None and t - last < self.s.h) else 0
        self.last_impact[j] = t
        n = self.opt.max_rattle_impacts
        if n and self.rattle[j] >= n and self.s.free_gap_acceleration(j) < 0.0:
            raise Stop(Status.IMPACT_ACCUMULATION, self.accumulation_message(
                t, j, f"{self.rattle[j]} consecutive impacts less than one step (h = {self.s.h:.4g}) apart, "
                      f"the last at gap velocity {rate:.3g}, and the free motion presses the point "
                      f"into the wall (rattling; max_rattle_impacts = {n})"))

    # -- main loop ---------------------------------------------------------------
    def run(self, x0, t0, grid, t_end) -> RawRun:
        s, opt = self.s, self.opt
        if hasattr(s, "reset_stats"):
            s.reset_stats()
        s.set_state(x0, t0)
        tiny = 1e-13 * max(1.0, abs(t_end), abs(t0))
        if opt.has_wall:
            g = s.gap_values()
            bound = allowed_penetration(opt.gap_tol, opt.event_tol, s.gap_rates())
            bad = [i for i in range(3) if g[i] < -bound[i]]
            if bad:
                i = bad[0]
                raise SimulationError(f"{opt.engine}: the initial state penetrates the wall: "
                                      f"h{i + 1} = {g[i]:.6g} < -{bound[i]:.3g} (Eq. 36; "
                                      "gap_tol + |dh/dt| event_tol)")
        grid = np.asarray(grid, dtype=float)
        gi = 0
        t, k = float(t0), 0
        steps = 0
        events_in_step = 0
        status, message = Status.SUCCESS, ""
        clock = self.clock = WallClock(opt.engine, opt.wall_clock_limit,
                                       lambda: f"{clock.recent()} impacts in the last second, "
                                               f"lattice step h = {s.h:.4g}"
                                               + (f", held step {s.hs:.4g}" if s.held else ""))
        g0 = None
        while gi < len(grid) and grid[gi] <= t0 + tiny:
            self.sample(grid[gi], x0)
            gi += 1
        try:
            if opt.has_wall:
                # the start: touching points moving into the wall take their impact now (rule 1),
                # resting ones are settled (rule 2)
                g, gd, x = s.gap_values(), s.gap_rates(), s.state()
                hitting = [j for j in range(3) if gd[j] < -self.still_tol(x)
                           and g[j] <= max(1e-13, 4.0 * opt.event_tol * abs(gd[j]))]
                if hitting:
                    self.resolve(t, min(hitting, key=lambda j: gd[j]))
                else:
                    self.settle(t)
            g0 = s.gap_values() if opt.has_wall else None
            while t < t_end - tiny:
                clock.check(t, t_end)
                node = t0 + (k + 1) * s.h
                if node <= t + tiny:  # an event exactly at the node
                    k += 1
                    events_in_step = 0
                    continue
                n = self.chunk_size(t, t0, k, t_end, tiny, g0)
                if n:
                    m, gi, pending = self.recorded_steps(t0, k, n, grid, gi, tiny)
                    steps += m
                    if m:
                        k += m
                        t = t0 + k * s.h
                        events_in_step = 0
                        g0 = self.chunk_gaps
                    if not pending:
                        continue
                    node = t0 + (k + 1) * s.h
                t_next = min(node, t_end)
                if t_end - t_next < tiny:
                    t_next = t_end
                held_now = tuple(s.held)
                snap = s.snapshot()
                s.advance(t_next)
                steps += 1
                hit = None
                forces1 = None
                if opt.has_wall:
                    g1 = s.gap_values()
                    if not np.isfinite(g1.sum()):
                        raise Stop(Status.NONFINITE, f"{opt.engine}: non-finite state at t = {t_next:.12g}")
                    if held_now:
                        forces1 = s.contact_forces()
                    hit = self.find_crossing(snap, t, t_next, g0, g1)  # the solver stays at t_next if None
                    if held_now:
                        rel = self.find_release(snap, t, t_next - t, forces1)  # moves it only if found
                        if rel is not None and (hit is None or rel[0] < hit[0]):
                            hit = (rel[0], rel[1], "release")
                elif steps % 64 == 0 and not np.isfinite(s.state().sum()):
                    raise Stop(Status.NONFINITE, f"{opt.engine}: non-finite state at t = {t_next:.12g}")
                if hit is None and gi < len(grid) and grid[gi] < t_next - tiny:
                    end = s.snapshot()
                    n_samples = len(self.samples_t)
                    gi_new, missed = self.sample_between(snap, t, t_next, grid, gi, tiny, check=opt.has_wall)
                    if missed is None:
                        gi = gi_new
                        s.restore(end)
                    else:  # a touch the grazing test did not expect, seen at a sample: locate it
                        del self.samples_t[n_samples:], self.samples_x[n_samples:], self.samples_f[n_samples:]
                        i, s_in = missed
                        a = 0.0 if (g0[i] > 0.0 and i not in self.fresh) else self.opening(snap, t, i, s_in)
                        hit = (self.root(snap, t, i, a, s_in), i)
                if hit is None:
                    while gi < len(grid) and grid[gi] <= t_next + tiny:
                        self.sample(grid[gi], s.state())
                        gi += 1
                    t = t_next
                    if t_next == node:
                        k += 1
                        events_in_step = 0
                    if opt.has_wall:
                        g0 = g1
                        if self.fresh:
                            self.fresh = {i for i in self.fresh if g1[i] <= 1e-14}
                        if forces1 is not None:
                            self.forces0 = forces1
                else:
                    s_hit, i = hit[0], hit[1]
                    t_hit = t + s_hit
                    gi, _ = self.sample_between(snap, t, t_hit, grid, gi, tiny)
                    self.gaps_after(snap, t, s_hit)  # solver now at the event
                    n_before = len(self.impacts)
                    if len(hit) == 3:
                        self.release(t_hit, i)
                    else:
                        self.resolve(t_hit, i)
                    events_in_step += len(self.impacts) - n_before
                    if events_in_step > opt.max_events_per_step:
                        raise Stop(Status.MAX_EVENTS, f"{opt.engine}: more than {opt.max_events_per_step} "
                                   f"impacts in one step at t = {t_hit:.12g} (constraint {i + 1}); "
                                   "impacts accumulate")
                    t = t_hit
                    g0 = s.gap_values()
        except Stop as stop:
            status, message = stop.status, stop.message
            t = s.t  # where the solver was left: the step start or the last event
        x_final = s.state()
        if self.phases:  # phases still open at the end of the run
            f = s.contact_forces()
            for kk in sorted(self.phases):
                self.close_phase(t, kk, float(f[kk]))
        if status is Status.SUCCESS and not np.all(np.isfinite(x_final)):
            status, message = Status.NONFINITE, f"{opt.engine}: non-finite state at t = {t:.12g}"
        stats = {"steps": steps, "impacts": len(self.impacts), "event_evaluations": self.evaluations,
                 "grazing_checks": self.grazing_checks, "contact_phases": len(self.contacts),
                 "releases": self.releases}
        stats.update(getattr(s, "stats", {}))
        contacts = sorted(self.contacts, key=lambda c: (c.t_start, c.constraint))
        return RawRun(t=np.array(self.samples_t), x=np.array(self.samples_x).reshape(-1, 6),
                      t_final=t, x_final=x_final, impacts=self.impacts, contacts=contacts, stats=stats,
                      status=status, message=message)

    def sample_between(self, snap, t, t_stop, grid, gi, tiny, check=False):
        """Samples at grid times in (t, t_stop) by partial steps from ``snap``.

        Returns (new gi, missed): with ``check``, sampling stops at the first sample with a
        free point inside the wall and ``missed`` = (constraint, offset from t) -- a crossing
        the step-end tests did not see (the samples taken are then discarded by the caller).
        """
        while gi < len(grid) and grid[gi] < t_stop - tiny:
            self.s.restore(snap)
            if grid[gi] > t + tiny:
                self.s.advance(grid[gi])
            self.sample(grid[gi], self.s.state())
            gi += 1
            if check:
                g = self.s.gap_values()
                inside = self.penetrating(g, self.s.held)
                if inside:
                    i = min(inside, key=lambda j: g[j])
                    return gi, (i, float(grid[gi - 1] - t))
        return gi, None


def run_event_driven(stepper: Stepper, x0, t0, grid, t_end, opt: EventOptions) -> RawRun:
    """Integrate with impacts and resting contact (see the module docstring); non-dimensional
    in and out."""
    return _Run(stepper, opt).run(np.asarray(x0, float), float(t0), grid, float(t_end))
