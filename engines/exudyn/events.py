"""Event-driven integration with rigid wall impacts, shared by the Exudyn engines.

The driver walks a lattice t0 + k h (h = the scenario's step 2π/(ω1 N), non-dimensional),
one lattice step per solver call, and after each step looks at the gaps of Eq. 36 *as the
engine computes them* (Exudyn marker positions).  Everything it needs from an engine is the
small :class:`Stepper` interface, so the explicit minimal-coordinate solver and the implicit
redundant-coordinate solver share one event logic (and one set of tests).

Per lattice step [t, t_next] (snapshot S taken at t):

* **crossing**: a gap h_i that is positive at t and negative at t_next brackets a root; it is
  located by Brent's method on s -> h_i(state after one solver step of length s from S), to
  ``event_tol`` in time (the solver's own step, partial, so the located state is exactly the
  engine's trajectory).  Of several gaps crossing in one step the earliest root wins.
* **grazing**: a gap positive at both ends but with a minimum inside the step (h_i' < 0 at t,
  > 0 at t_next, checked only when the point is within reach of the wall) is minimised over
  the step by the same partial steps; a negative minimum brackets a root as above.  A touch
  that stays at h >= 0 is no impact.
* **restart after an impact**: a step that starts on the wall (h_i <= 0, an impact located
  on its far side) with the gap opening, and ends inside it, is a re-entry within one step:
  it is bracketed from the first point where the gap is positive again (halving s).  A gap
  that starts on the wall and does not open means the point rests on the wall.
* **impact**: the engine's generalised Newton rule (Eq. 20-23).  After it every other gap
  that is closing and would reach zero within ``event_tol`` is treated in turn (exactly
  simultaneous impacts are applied one after the other, the located constraint first, then
  by most negative gap rate -- an order-dependent choice, as for any sequential rule); then
  the step is completed to the same lattice node: impacts do not shift the lattice.
* **rattling** (the rattling rule of the reference engine): an impact with |h_i'-| < v_stick
  while the free gap acceleration points into the wall, a gap that cannot reopen after an
  impact, ``max_rattle_impacts`` consecutive impacts of one point (this loop's rule: each
  less than one lattice step after the last, with the free motion pressing the point into
  the wall; default 100, 0: never -- with e = 1 and damping such a sequence would otherwise
  need ~1/(c v_stick) impacts to reach v_stick), or more than ``max_events_per_step``
  impacts in one lattice step stop the run with Status.IMPACT_ACCUMULATION (MAX_EVENTS for
  the last) and a message naming the time and the constraint.  No engine here holds
  persistent contact.
* **penetration**: ``gap_tol`` is the one penetration tolerance; a crossing located to
  event_tol in time leaves the gap up to |h_i'| event_tol inside the wall, so an initial
  state (a restart, possibly from a located crossing) may have h_i down to
  -(gap_tol + |h_i'| event_tol), h_i' its own rates (:func:`allowed_penetration`, the one
  place this bound is made; at the default event_tol 1e-12 it is gap_tol to 1e-11).
* **wall clock**: the ``wall_clock_limit`` is checked once per lattice step
  (Status.TIME_LIMIT, the message names the impacts of the last second and h).

Output samples on the grid are taken by a partial solver step from the lattice state before
them, so the lattice (and the result) does not depend on the output grid.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from mbxval.reference.results import Impact, SimulationError, Status

from ..plumbing import GAP_TOL, Stop, WallClock, hermite_min
from ..protocol import RawRun

__all__ = ["Stepper", "EventOptions", "run_event_driven", "allowed_penetration"]


class Stepper:
    """The solver interface the driver uses; all quantities non-dimensional.

    Attributes:
        h: lattice step (the driver asks :meth:`advance` for at most one lattice step).
        stats: counters the engine adds to the result.
    """

    h: float

    def set_state(self, x: np.ndarray, t: float) -> None:
        """Restart the solver at state x (shape (6,)) and time t."""
        raise NotImplementedError

    def state(self) -> np.ndarray:
        """Current x = (ψ, dψ/dt), shape (6,)."""
        raise NotImplementedError

    def snapshot(self):
        """Everything needed to redo a step from here."""
        raise NotImplementedError

    def restore(self, snap) -> None:
        raise NotImplementedError

    def advance(self, t: float) -> None:
        """Integrate from the current time to t."""
        raise NotImplementedError

    def gap_values(self) -> np.ndarray:
        """Gaps h_i (Eq. 36) at O2, O3, O4, shape (3,), in units of l1."""
        raise NotImplementedError

    def gap_rates(self) -> np.ndarray:
        """dh_i/dt, shape (3,)."""
        raise NotImplementedError

    def apply_impact(self, i: int, e: float) -> None:
        """Generalised Newton rule (Eq. 20-23) on gap i (0-based) at the current state."""
        raise NotImplementedError

    def free_gap_acceleration(self, i: int) -> float:
        """d²h_i/dt² of the free (impact-less) motion at the current state."""
        raise NotImplementedError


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
    progress_every: float = 10.0  # seconds of wall time between progress lines on stderr


def allowed_penetration(gap_tol: float, event_tol: float, rates) -> np.ndarray:
    """The deepest gaps (3,) a state of this loop may have, units of l1: gap_tol plus what a
    crossing located to ``event_tol`` in time leaves, |h_i'| event_tol (rates: h_i', (3,))."""
    return gap_tol + event_tol * np.abs(np.asarray(rates, float))


class _Run:
    """One event-driven run (state of the driver)."""

    def __init__(self, stepper: Stepper, opt: EventOptions):
        self.s, self.opt = stepper, opt
        self.impacts: list[Impact] = []
        self.samples_t: list[float] = []
        self.samples_x: list[np.ndarray] = []
        self.vmax = 1.0  # running bound of |h'| for the grazing test
        self.evaluations = 0
        self.grazing_checks = 0
        self.end_rates = None  # (t, gap rates) at the end of the last step, when known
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

    def root(self, snap, t, i, a, b) -> float:
        """Root of gap i in (a, b] (gap(a) > 0 > gap(b)), to event_tol."""
        f = lambda s: float(self.gaps_after(snap, t, s)[i])  # noqa: E731
        return brentq(f, a, b, xtol=self.opt.event_tol, rtol=4 * np.finfo(float).eps, maxiter=200)

    def sample(self, t: float, x: np.ndarray):
        self.samples_t.append(float(t))
        self.samples_x.append(np.array(x, dtype=float))

    # -- event search within one step --------------------------------------------
    def find_crossing(self, snap, t, t_next, g0, g1):
        """Earliest (s, i) with gap i crossing zero in (0, s_end], s_end = t_next - t, or None.

        The solver is at the end of the step on entry; on a None return it is left there.
        """
        s = self.s
        s_end = t_next - t
        previous = self.end_rates
        # grazing candidates: positive at both ends, within reach of the wall
        near = [i for i in range(3) if g1[i] >= 0.0 and g0[i] > 0.0
                and min(g0[i], g1[i]) < 4.0 * s.h * self.vmax + 1e-3]
        rates1 = s.gap_rates() if near else None
        self.end_rates = (t_next, rates1) if near else None
        end = None
        rates0 = None

        def start_rates():
            nonlocal end, rates0
            if rates0 is None and previous is not None and previous[0] == t:
                rates0 = previous[1]  # the previous step ended here, no impact since
            if rates0 is None:
                if end is None:
                    end = s.snapshot()
                s.restore(snap)
                rates0 = s.gap_rates()
            return rates0

        cands = []
        for i in range(3):
            if g1[i] >= 0.0:
                continue
            if g0[i] > 0.0:
                cands.append((i, 0.0, s_end))
                continue
            # the step started on the wall (an impact located on its far side): only an
            # opening gap may close again
            if start_rates()[i] <= 0.0:
                s.restore(snap)
                raise Stop(Status.IMPACT_ACCUMULATION,
                            self.accumulation_message(t, i, "the point does not leave the wall after the impact"))
            cands.append((i, self.opening(snap, t, i, s_end), s_end))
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
                    cands.append((i, 0.0, float(res.x)))
        if not cands:
            if end is not None:
                s.restore(end)
            return None
        self.end_rates = None  # the step will not reach t_next
        best = None
        for i, a, b in cands:
            root = self.root(snap, t, i, a, b)
            if best is None or root < best[0]:
                best = (root, i)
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
        return (f"{self.opt.engine}: impacts accumulate at t = {t:.12g} on constraint {i + 1} "
                f"(point O{i + 2}): {why}; persistent contact is not supported by this engine")

    # -- impacts at the located crossing ------------------------------------------------
    def resolve(self, t, first):
        count = 0
        while True:
            g = self.s.gap_values()
            gd = self.s.gap_rates()
            self.vmax = max(self.vmax, float(np.max(np.abs(gd))))
            x = self.s.state()
            v_eps = 1e-13 * max(1.0, float(np.max(np.abs(x[3:]))))
            # closing gaps that are at zero -- the located one, and any other that would
            # reach zero within the event tolerance (simultaneous impacts)
            closing = [j for j in range(3) if gd[j] < -v_eps
                       and (j == first or g[j] <= -gd[j] * self.opt.event_tol)]
            if not closing:
                return
            j = first if first in closing else min(closing, key=lambda k: gd[k])
            first = None
            if -gd[j] < self.opt.v_stick and self.s.free_gap_acceleration(j) < 0.0:
                raise Stop(Status.IMPACT_ACCUMULATION, self.accumulation_message(
                    t, j, f"pre-impact gap velocity {gd[j]:.3g} is below v_stick = {self.opt.v_stick:g} "
                          "and the free motion presses the point into the wall"))
            self.s.apply_impact(j, self.opt.restitution)
            self.end_rates = None
            xp = self.s.state()
            self.impacts.append(Impact(t=float(t), constraint=j + 1, psi=x[:3].copy(),
                                       dpsi_minus=x[3:].copy(), dpsi_plus=xp[3:].copy()))
            self.clock.event()
            count += 1
            self.check_rattling(t, j, gd[j])
            if count > 3 * self.opt.max_events_per_step:
                raise Stop(Status.MAX_EVENTS, f"{self.opt.engine}: more than {count} impacts at t = {t:.12g}")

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
        while gi < len(grid) and grid[gi] <= t0 + tiny:
            self.sample(grid[gi], x0)
            gi += 1
        t, k = float(t0), 0
        steps = 0
        events_in_step = 0
        status, message = Status.SUCCESS, ""
        start = last_print = time.perf_counter()
        clock = self.clock = WallClock(opt.engine, opt.wall_clock_limit,
                                       lambda: f"{clock.recent()} impacts in the last second, "
                                               f"lattice step h = {s.h:.4g}")
        g0 = s.gap_values() if opt.has_wall else None
        try:
            while t < t_end - tiny:
                clock.check(t, t_end)
                node = t0 + (k + 1) * s.h
                if node <= t + tiny:  # an impact exactly at the node
                    k += 1
                    events_in_step = 0
                    continue
                t_next = min(node, t_end)
                if t_end - t_next < tiny:
                    t_next = t_end
                snap = s.snapshot()
                s.advance(t_next)
                steps += 1
                hit = None
                if opt.has_wall:
                    g1 = s.gap_values()
                    if not np.isfinite(g1.sum()):
                        raise Stop(Status.NONFINITE, f"{opt.engine}: non-finite state at t = {t_next:.12g}")
                    hit = self.find_crossing(snap, t, t_next, g0, g1)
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
                        del self.samples_t[n_samples:], self.samples_x[n_samples:]
                        i, s_in = missed
                        a = 0.0 if g0[i] > 0.0 else self.opening(snap, t, i, s_in)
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
                else:
                    s_hit, i = hit
                    t_hit = t + s_hit
                    gi, _ = self.sample_between(snap, t, t_hit, grid, gi, tiny)
                    self.gaps_after(snap, t, s_hit)  # solver now at the crossing
                    n_before = len(self.impacts)
                    self.resolve(t_hit, i)
                    events_in_step += len(self.impacts) - n_before
                    if events_in_step > opt.max_events_per_step:
                        raise Stop(Status.MAX_EVENTS, f"{opt.engine}: more than {opt.max_events_per_step} "
                                    f"impacts in one step at t = {t_hit:.12g} (constraint {i + 1}); "
                                    "impacts accumulate")
                    t = t_hit
                    g0 = s.gap_values()
                now = time.perf_counter()
                if now - last_print > opt.progress_every:
                    last_print = now
                    print(f"{opt.engine}: t = {t:.6g} / {t_end:.6g} ({100 * (t - t0) / (t_end - t0):.0f}%), "
                          f"{len(self.impacts)} impacts, {now - start:.0f} s", file=sys.stderr, flush=True)
        except Stop as stop:
            status, message = stop.status, stop.message
            t = s.t  # where the solver was left: the step start or the last impact
        x_final = s.state()
        if status is Status.SUCCESS and not np.all(np.isfinite(x_final)):
            status, message = Status.NONFINITE, f"{opt.engine}: non-finite state at t = {t:.12g}"
        stats = {"steps": steps, "impacts": len(self.impacts), "event_evaluations": self.evaluations,
                 "grazing_checks": self.grazing_checks}
        stats.update(getattr(s, "stats", {}))
        return RawRun(t=np.array(self.samples_t), x=np.array(self.samples_x).reshape(-1, 6),
                      t_final=t, x_final=x_final, impacts=self.impacts, stats=stats,
                      status=status, message=message)

    def sample_between(self, snap, t, t_stop, grid, gi, tiny, check=False):
        """Samples at grid times in (t, t_stop) by partial steps from ``snap``.

        Returns (new gi, missed): with ``check``, sampling stops at the first sample with a
        negative gap and ``missed`` = (constraint, offset from t) -- a crossing the step-end
        tests did not see (the samples taken are then discarded by the caller).
        """
        while gi < len(grid) and grid[gi] < t_stop - tiny:
            self.s.restore(snap)
            if grid[gi] > t + tiny:
                self.s.advance(grid[gi])
            self.sample(grid[gi], self.s.state())
            gi += 1
            if check:
                g = self.s.gap_values()
                if g.min() < 0.0:
                    return gi, (int(np.argmin(g)), float(grid[gi - 1] - t))
        return gi, None


def run_event_driven(stepper: Stepper, x0, t0, grid, t_end, opt: EventOptions) -> RawRun:
    """Integrate with impacts (see the module docstring); non-dimensional in and out."""
    return _Run(stepper, opt).run(np.asarray(x0, float), float(t0), grid, float(t_end))
