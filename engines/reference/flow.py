"""Event-driven integration of the impacting triple pendulum (the reference engine's core).

A :class:`Flow` is one trajectory in non-dimensional time: state x (6,),
optionally the variational matrix Phi (6, 6) and the integral of the
divergence tr(df/dx); :meth:`Flow.advance` integrates it over a span
[t, t1] through every impact, sampling on a requested grid.  Everything
inside a span (steps, event location, impact map, persistent contact) runs in
the C driver ``solver.c`` around CasADi-generated code
(:mod:`mbxval.engines.reference.compiled`); its independent check is
the test oracle (``tests/oracle.py``) (scipy's DOP853 with terminal events).

The algorithm (documented in detail at the top of ``solver.c`` and ``contact.c``): fixed-step
RK4 with step 2π/(ω1 N) (grid anchored at the start of each span) or
adaptive Dormand-Prince 5(4); every crossing of a gap h_i = 0 (Eq. 36),
including a penetrating dip inside a step (grazing, found with a cubic
Hermite of h_i and refined), located on the integrator's own partial step to
``event_tol``; a gap that just had an event is never re-fired at the same
instant.  At an event instant the contact rule of the project settles the
state (several points at once; bitmask subsets of the three constraints):

1. impact, while a touching point approaches: the generalised Newton rule on the
   active set (Eq. 20-23 on the rows of A): the largest A of the touching points
   with percussions Λ_A >= 0 and every other touching point separating or at rest
   after it; one :class:`Impact` per approaching point of A (so an exactly
   simultaneous impact of two points is one impact with |A| = 2).  The rattling
   rule: a point approaching slower than ``v_stick`` while its acceleration points
   into the wall gets e = 0 in that impact (one record, post normal rate 0) and
   comes to rest; with ``persistent_contact=False`` the run stops with
   Status.IMPACT_ACCUMULATION instead;
2. resting contact: over the touching points at rest (|hdot| <= 1e-12 (1 + |ψ̇|_1):
   after a projection, a plastic impact, the rattling rule) the held set H of the
   complementarity problem Λ_H >= 0, ḧ_k >= 0 outside H (enumerated); H is
   integrated with the constrained field (every held gap at zero, each segment end
   and sample projected back onto all held manifolds);
3. release: when a multiplier Λ_k of H reaches 0 (located to ``event_tol``), H is
   solved again without k (another point may leave too); nothing is recorded as
   an impact there.

Each held phase of a point is a :class:`ContactPhase` with its normal force Λ
(non-dimensional, units of M1/l1) sampled at the phase start and end, at every
output time inside it, and before and after each impact or change of H during it.
A run of ``max_rattle_impacts`` consecutive single-point impacts on one constraint
with shrinking intervals and rates stops the run with Status.IMPACT_ACCUMULATION
(an e = 1 rattle under damping, which v_stick would end only after ~1/(k v_stick)
impacts).  More than ``max_events_per_step`` events in one step stops it with
Status.MAX_EVENTS.  Samples are partial steps from the last step start (exact
to the integrator's order); a sample exactly at an event time gets the
pre-event state.

Wall-clock limit: the driver pauses every ``pause_evals`` right-hand-side
evaluations (at a step boundary, resumable exactly: the trajectory does not
depend on the pauses) and :meth:`Flow.advance` checks the span's wall time
there; past ``wall_clock_limit`` seconds the span ends with Status.TIME_LIMIT.

Variational part: dΦ/dt = A Φ (Eq. 26-27), Φ ← S Φ at the impacts of an instant
(the saltation matrix of Eq. 32-33 with the Jacobian of the instant's impact maps and
the fields of the held sets before and after; for one point and no held set Müller's
S of Eq. 32-35); entering persistent contact through the rattling rule (e = 0 on the
point's row, the constrained field after) S is singular: two directions per held
point collapse, so a window with contact has exponents of -inf
(:attr:`Flow.span_collapsed_points` says how many: twice the most such points held at
once; ``stats["max_held"]`` is the most constraints held at once); during contact the
full-space Jacobian of the constrained field; at a release nothing.  At an exactly
simultaneous impact of two points (not generic) the flow map is discontinuous, and Φ
is its derivative along the perturbations that keep the impacts simultaneous
(``contact.c``).

Example::

    flow = Flow(params, x0, t0, variational=True)
    for k in range(n_periods):
        flow.reset_tangent(Q)              # Phi <- Q, divergence integral <- 0
        span = flow.advance(flow.t + period)
        Phi = flow.phi                     # (6, 6): tangent map of the period applied to Q
"""
from __future__ import annotations

import ctypes
import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from mbxval.reference import clock
from mbxval.reference.geometry import POINT_NAMES, gaps, penetrating
from mbxval.reference.params import NondimParams
from mbxval.reference.results import ContactPhase, Impact, SimulationError, Span, Status

from .compiled import EV_SIZE, DriverCode, MbxOptions, MbxState, Why

__all__ = ["IntegratorOptions", "Flow", "Span", "INTEGRATORS", "PAUSE_EVALS"]

ENGINE = "reference"
INTEGRATORS = ("rk4", "dopri5")
#: right-hand-side evaluations between two wall-clock checks (a few tens of ms of work)
PAUSE_EVALS = 200_000
_EV_CAP_MIN = 4096
#: driver return codes that are run statuses (the others are :class:`DriverCode`)
_RUN_CODES = {s.code for s in Status}
_RESUME = (DriverCode.BUFFER_FULL, DriverCode.PAUSED)
#: event record kinds of the driver (solver.c)
_EV_IMPACT, _EV_START, _EV_END, _EV_FORCE = 0, 1, 2, 3
#: order of force samples at one instant: phase start, grid sample, force record, phase end
_RANK_START, _RANK_SAMPLE, _RANK_FORCE, _RANK_END = 0, 1, 2, 3


def _held_tuple(mask: int) -> tuple[int, ...]:
    """The held constraints (1-3) of the driver's bitmask."""
    return tuple(i + 1 for i in range(3) if (mask >> i) & 1)


@dataclass(frozen=True)
class IntegratorOptions:
    """Options of the event-driven integrator (non-dimensional time).

    Names, meanings and defaults follow the engines' common options
    (:data:`mbxval.engines.plumbing.COMMON_OPTIONS`, which the reference engine
    parses before building this); ``h0`` and ``hmax`` are the reference's own.

    integrator: 'rk4' (fixed step 2π/(ω1 steps_per_period)) or 'dopri5'
        (adaptive; rtol/atol on the state, first step ``h0``, largest ``hmax``,
        default a sixteenth of the forcing period).
    event_tol: precision of event times.
    v_stick: rattling threshold on the pre-impact normal rate |hdot-|.
    persistent_contact: apply the rattling rule (else stop with
        Status.IMPACT_ACCUMULATION).
    max_events_per_step: cap on events without an event-free segment.
    max_rattle_impacts: a run of this many consecutive impacts on one
        constraint (no other event between), each with a smaller |hdot-| and
        a shorter interval than the one before, stops the run with
        Status.IMPACT_ACCUMULATION (0: never).  An e = 1 rattle under
        viscous damping has no finite accumulation point (the rates decay
        like 1/n, the intervals too, so the total time diverges): only
        v_stick can end it, after ~1/(k v_stick) impacts; this guard ends it
        early with a message instead.  e < 1 accumulations (rates shrink by
        ~e per impact) reach v_stick within log(v_stick)/log(e) impacts.
    gap_tol: a start state with a gap below -gap_tol is an error (units of l1).
    wall_clock_limit: seconds of wall time one span may take; past it the span
        stops with Status.TIME_LIMIT (checked every :data:`PAUSE_EVALS`
        right-hand-side evaluations).
    build: the compiled code's build, 'default' or 'portable' (no CPU-specific
        instructions, no fused multiply-adds: the other arithmetic of a run's floor,
        :data:`~mbxval.engines.reference.compiled.BUILDS`).
    """

    integrator: str = "rk4"
    steps_per_period: int = 1000
    rtol: float = 1e-10
    atol: float = 1e-12
    event_tol: float = 1e-12
    v_stick: float = 1e-6
    persistent_contact: bool = True
    max_events_per_step: int = 1000
    max_rattle_impacts: int = 20000
    gap_tol: float = 1e-9
    wall_clock_limit: float = 3600.0
    hmax: float | None = None
    h0: float | None = None
    build: str = "default"

    def __post_init__(self):
        def bad(name, what):
            return ValueError(f"{ENGINE}: option {name}: {what}, got {getattr(self, name)!r}")

        if self.integrator not in INTEGRATORS:
            raise bad("integrator", f"expected one of {', '.join(INTEGRATORS)}")
        for name, minimum in (("steps_per_period", 4), ("max_events_per_step", 1),
                              ("max_rattle_impacts", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v < minimum:
                raise bad(name, f"expected an integer >= {minimum}")
        for name in ("rtol", "atol", "event_tol", "v_stick", "gap_tol", "wall_clock_limit"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise bad(name, "must be a positive number")
        for name in ("h0", "hmax"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not (isinstance(v, (int, float))
                                                              and math.isfinite(v) and v > 0)):
                raise bad(name, "must be a positive number (or None)")
        if not isinstance(self.persistent_contact, bool):
            raise bad("persistent_contact", "expected true or false")
        from .compiled import BUILDS
        if self.build not in BUILDS:
            raise bad("build", f"expected one of {', '.join(BUILDS)}")

    def replace(self, **changes) -> IntegratorOptions:
        return dataclasses.replace(self, **changes)


class Flow:
    """One trajectory of the reference model, advanced span by span.

    Args:
        params: non-dimensional parameters.
        x0: initial state (ψ, ψ̇), shape (6,).
        t0: initial non-dimensional time.
        options: :class:`IntegratorOptions`.
        variational: also propagate Phi (6, 6) (Eq. 26 with Müller's rule at
            impacts, Eq. 32-35) and the divergence integral; Phi starts at I.
        pause_evals: right-hand-side evaluations between two wall-clock checks
            (the driver pauses and is resumed exactly: results do not depend on it).

    A span of a variational flow updates Phi in place; call
    :meth:`reset_tangent` to restart it (e.g. with the Q of a QR step).
    """

    def __init__(self, params: NondimParams, x0, t0: float = 0.0, *,
                 options: IntegratorOptions | None = None, variational: bool = False,
                 pause_evals: int = PAUSE_EVALS):
        self.params = params
        self.options = options or IntegratorOptions()
        self.variational = bool(variational)
        self._p = np.ascontiguousarray(params.vector(), dtype=float)
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise SimulationError(f"{ENGINE}: initial state must be 6 finite numbers, got {x0.tolist()}")
        if isinstance(pause_evals, bool) or int(pause_evals) != pause_evals or pause_evals < 1:
            raise ValueError(f"pause_evals: expected an integer >= 1, got {pause_evals!r}")
        self.period = 2.0 * math.pi / params.omega1
        o = self.options
        self._opts = MbxOptions(
            integrator=INTEGRATORS.index(o.integrator), variational=int(self.variational),
            persistent_contact=int(o.persistent_contact),
            max_events_per_step=int(o.max_events_per_step),
            h=(self.period / o.steps_per_period if o.integrator == "rk4"
               else (o.h0 or self.period / 200.0)),
            hmax=o.hmax or self.period / 16.0, rtol=o.rtol, atol=o.atol, event_tol=o.event_tol,
            v_stick=o.v_stick, gap_tol=o.gap_tol, max_rattle=int(o.max_rattle_impacts),
            pause_evals=int(pause_evals))
        self._state = MbxState()
        self._state.t = float(t0)
        self._state.min_gap = math.inf
        self._zview = np.ctypeslib.as_array(self._state.z)
        self._zview[:6] = x0
        self.reset_tangent()
        # the driver returns "buffer full" (and is called again) when fewer than
        # 3 * max_events_per_step + 8 records are free at a step start
        self._ev_cap = max(_EV_CAP_MIN, 4 * int(o.max_events_per_step) + 16)
        self._ev = np.zeros((self._ev_cap, EV_SIZE))
        # open contact phases: constraint (1-3) -> (t_start, [(t, rank, seq, force)])
        self._open: dict[int, tuple[float, list]] = {}
        self._seq = 0
        self._span_collapsed = 0
        self._max_held = 0
        from .compiled import library
        self._lib = library(o.build)
        self._check_start()

    # -- state -------------------------------------------------------------
    @property
    def t(self) -> float:
        return float(self._state.t)

    @property
    def x(self) -> np.ndarray:
        """Current state, shape (6,) (a copy)."""
        return self._zview[:6].copy()

    @property
    def phi(self) -> np.ndarray:
        """Current variational matrix, shape (6, 6) (a copy)."""
        return self._zview[6:42].reshape(6, 6, order="F").copy()

    @property
    def divergence_integral(self) -> float:
        """Integral of tr(df/dx) since the last :meth:`reset_tangent`."""
        return float(self._zview[42])

    @property
    def contact(self) -> int:
        """0 when free, else the constraint (1-3) held at zero; with several held the lowest
        one (:attr:`held` has them all)."""
        held = self.held
        return held[0] if held else 0

    @property
    def held(self) -> tuple[int, ...]:
        """The constraints (1-3) held at zero now, ascending (empty when free)."""
        return _held_tuple(int(self._state.contact))

    @property
    def span_collapsed_points(self) -> int:
        """The most held points at once, during the last :meth:`advance`, whose entry collapsed
        two directions of Φ (an impact that brought them to rest while Φ was propagated; a
        point that joins at rest, or while the tangent part was off, collapses nothing): the
        product of the tangent maps has lost 2 x that many directions for good."""
        return self._span_collapsed

    @property
    def impacts_total(self) -> int:
        return int(self._state.impacts)

    def reset_tangent(self, phi=None):
        """Phi <- phi (default identity, shape (6, 6)); divergence integral <- 0."""
        phi = np.eye(6) if phi is None else np.asarray(phi, dtype=float)
        if phi.shape != (6, 6):
            raise ValueError(f"phi: expected shape (6, 6), got {phi.shape}")
        self._zview[6:42] = phi.ravel(order="F")
        self._zview[42] = 0.0

    def enable_variational(self, phi=None):
        """Switch the tangent part on from now (Phi <- phi, default I); e.g. after a transient."""
        self.variational = True
        self._opts.variational = 1
        self.reset_tangent(phi)

    def set_state(self, x, t: float | None = None):
        """Restart the flow from state x (6,) (and time t); contact mode is cleared."""
        x = np.asarray(x, dtype=float)
        if x.shape != (6,) or not np.all(np.isfinite(x)):
            raise SimulationError(f"{ENGINE}: state must be 6 finite numbers, got {x.tolist()}")
        self._zview[:6] = x
        if t is not None:
            self._state.t = float(t)
        self._state.contact = 0
        self._state.entered = 0
        self._state.run_count = 0
        self._state.just = 0
        self._state.resume = 0
        self._open = {}
        self._check_start()

    @property
    def stats(self) -> dict:
        s = self._state
        return {"steps": int(s.steps), "segments": int(s.segments), "rejected_steps": int(s.rejected),
                "rhs_evaluations": int(s.rhs_evals), "impacts": int(s.impacts),
                "contact_phases": int(s.contact_phases), "root_evaluations": int(s.root_evals),
                "simultaneous_impacts": int(s.simultaneous),
                "max_held": max(self._max_held, len(self.held)),
                "min_gap": float(s.min_gap) if s.min_gap < 1e29 else math.inf,
                "integrator": self.options.integrator}

    def _check_start(self):
        x = np.asarray(self._zview[:6], float)
        inside = penetrating(self.params, x, self.options.gap_tol, skip={k - 1 for k in self.held})
        if inside:
            i = inside[0]
            raise SimulationError(
                f"{ENGINE}: the state at t = {self.t:.12g} penetrates the wall: h{i+1} = "
                f"{gaps(self.params, x)[i]:.6g} < 0 (Eq. 36, point {POINT_NAMES[i+1]}); give a state "
                "with every gap >= 0")

    # -- integration -------------------------------------------------------
    def _call(self, t1, t_out, x_out, f_out, n_done, n_ev) -> int:
        dp = ctypes.POINTER(ctypes.c_double)
        return self._lib.mbx_integrate(
            self._p.ctypes.data_as(dp), ctypes.byref(self._opts), ctypes.byref(self._state),
            float(t1), t_out.ctypes.data_as(dp), int(len(t_out)), x_out.ctypes.data_as(dp),
            f_out.ctypes.data_as(dp), ctypes.byref(n_done), self._ev.ctypes.data_as(dp),
            int(self._ev_cap), ctypes.byref(n_ev))

    def advance(self, t1: float, t_out=None) -> Span:
        """Integrate to t1, sampling at ``t_out`` (ascending, within [t, t1]; shape (k,)).

        The span ends early with a status other than SUCCESS (and a message naming the
        time and the cause) if the run stops, or when it has taken more than
        ``options.wall_clock_limit`` seconds (Status.TIME_LIMIT; the flow is left at a
        step boundary, and a later span continues from there).  The contact phases that
        end in the span carry their force samples; :meth:`open_contacts` gives the ones
        still open.
        """
        t1 = float(t1)
        if not math.isfinite(t1) or t1 < self.t:
            raise ValueError(f"t1: must be finite and >= the current time {self.t}, got {t1}")
        clock.check(f"at t = {self.t:.6g} ({ENGINE})", self.t)  # and at the driver's pauses
        t_out = (np.zeros(0) if t_out is None else
                 np.ascontiguousarray(np.asarray(t_out, dtype=float).ravel()))
        if t_out.size and (np.any(np.diff(t_out) < 0) or t_out[0] < self.t - 1e-12
                           or t_out[-1] > t1 + 1e-12):
            raise ValueError("t_out: sample times must be ascending and within [t, t1]")
        x_out = np.zeros((len(t_out), 6))
        f_out = np.full((len(t_out), 3), np.nan)
        n_done = ctypes.c_int(0)
        impacts, contacts = [], []
        s = self._state
        s.resume = 0  # a new span
        s.held_max = len(self.held)
        s.collapsed_max = bin(int(s.entered) & int(s.contact)).count("1")
        start, steps0, imp0 = time.perf_counter(), int(s.steps), int(s.impacts)
        timed_out = False
        while True:
            n_ev = ctypes.c_int(0)
            k0 = n_done.value
            rc = self._call(t1, t_out, x_out, f_out, n_done, n_ev)
            self._collect(n_ev.value, impacts, contacts, t_out[k0:n_done.value],
                          f_out[k0:n_done.value])
            if rc not in _RESUME:
                break
            if rc == DriverCode.PAUSED:  # the command's deadline (mbxval.reference.clock) ends it all
                clock.check(f"at t = {self.t:.6g} of a span to {t1:.6g} ({ENGINE})", self.t)
            if rc == DriverCode.PAUSED and time.perf_counter() - start > self.options.wall_clock_limit:
                timed_out = True
                break
        self._span_collapsed = int(s.collapsed_max)
        self._max_held = max(self._max_held, int(s.held_max))
        k = n_done.value
        span = Span(t=t_out[:k].copy(), x=x_out[:k], impacts=impacts, contacts=contacts)
        if timed_out:
            span.status = Status.TIME_LIMIT
            span.message = self._time_limit_message(t1, time.perf_counter() - start,
                                                    int(s.steps) - steps0, int(s.impacts) - imp0,
                                                    len(contacts))
            return span
        if rc == DriverCode.BAD_INPUT:
            gi = int(s.status_constraint)
            raise SimulationError(
                f"{ENGINE}: the state at t = {s.status_t:.12g} penetrates the wall "
                f"(h{gi} < -{self.options.gap_tol:g}, Eq. 36, point {POINT_NAMES.get(gi, '?')})")
        if rc in _RUN_CODES:
            span.status = Status.from_code(rc)
            if span.status is not Status.SUCCESS:
                span.message = self._message(span.status)
        else:
            span.status = Status.ENGINE_FAILURE
            span.message = f"{ENGINE}: unknown driver return code {rc} at t = {self.t:.12g}"
        return span

    def _time_limit_message(self, t1, elapsed, steps, impacts, phases) -> str:
        o = self.options
        held = self.held
        now = ("holding " + ", ".join(f"constraint {k} (point {POINT_NAMES[k]})" for k in held)
               + " on the wall" if held else "in free flight")
        how = (f"rk4, {o.steps_per_period} steps per period" if o.integrator == "rk4"
               else f"dopri5, rtol {o.rtol:g}")
        return (f"{ENGINE}: wall-clock limit of {o.wall_clock_limit:g} s (wall_clock_limit) reached "
                f"at t = {self.t:.12g} of {t1:.12g} after {elapsed:.3g} s: the span took {steps} "
                f"steps ({how}) with {impacts} impacts and {phases} finished contact phases, and "
                f"is now {now}; raise wall_clock_limit or shorten the span")

    def _message(self, status: Status) -> str:
        s = self._state
        gi = int(s.status_constraint)
        where = f"constraint {gi} (point {POINT_NAMES[gi]})" if gi in POINT_NAMES else "no constraint"
        t = f"t = {s.status_t:.12g}"
        if status is Status.IMPACT_ACCUMULATION and s.status_reason == Why.RATTLE:
            return (f"{ENGINE}: impacts accumulate on {where} at {t}: {int(s.run_count)} consecutive "
                    f"impacts with shrinking intervals and rates (last interval {s.run_dt:.3g}, "
                    f"|hdot-| = {s.run_v:.3g}, still above v_stick = {self.options.v_stick:g}); "
                    "a rattle that v_stick would end only much later: raise v_stick to let the "
                    "rattling rule hold the point, or max_rattle_impacts")
        if status is Status.IMPACT_ACCUMULATION:
            why = ("the point comes to rest on the wall and persistent contact is disabled "
                   "(persistent_contact=False)" if s.status_reason == Why.NO_CONTACT else
                   "the point can neither rebound (its flight is too short to resolve) nor rest "
                   "(it is not pressed into the wall)")
            return f"{ENGINE}: impacts accumulate on {where} at {t}: {why}"
        if status is Status.ENGINE_FAILURE and s.status_reason == Why.NO_ACTIVE_SET:
            return (f"{ENGINE}: no active set meets the impact rule at {t} (located {where}): "
                    "round-off beyond the rest tolerance")
        if status is Status.NONFINITE:
            return f"{ENGINE}: the state became non-finite at {t} (last finite state {self.x.tolist()})"
        if status is Status.MAX_EVENTS:
            return (f"{ENGINE}: more than {self.options.max_events_per_step} events in one step at "
                    f"{t} on {where} (max_events_per_step): a point rattling on the wall; raise "
                    f"v_stick (now {self.options.v_stick:g}) to let the rattling rule hold it, or "
                    "max_events_per_step")
        return f"{ENGINE}: {status.message} at {t}"

    def _collect(self, n: int, impacts: list, contacts: list, ts, fs):
        """Turn one driver call's event records (and the forces at its samples ts (k,),
        fs (k, 3)) into impacts and finished contact phases with their force samples."""
        block = self._ev[:n].copy()  # the Impact arrays below are views of this copy
        meta = block[:, :3].tolist()
        held = np.isfinite(fs)
        pending = {j: list(zip(ts[held[:, j - 1]].tolist(), fs[held[:, j - 1], j - 1].tolist()))
                   for j in (1, 2, 3)}

        def take_samples(j, upto=math.inf):
            """The pending samples of j inside its open phase up to ``upto`` (exclusive)."""
            t0, items = self._open[j]
            keep = []
            for t, f in pending[j]:
                if t0 < t < upto:
                    self._seq += 1
                    items.append((t, _RANK_SAMPLE, self._seq, f))
                elif t >= upto:
                    keep.append((t, f))
            pending[j] = keep

        for i, (t, kind, gi) in enumerate(meta):
            kind, gi = int(kind), int(gi)
            row = block[i]
            if kind == _EV_IMPACT:
                impacts.append(Impact(t=t, constraint=gi, psi=row[3:6], dpsi_minus=row[6:9],
                                      dpsi_plus=row[9:12]))
                continue
            force = float(row[12])
            self._seq += 1
            if kind == _EV_START:
                pending[gi] = [(ts_, f) for ts_, f in pending[gi] if ts_ > t]
                self._open[gi] = (t, [(t, _RANK_START, self._seq, force)])
            elif gi in self._open:
                if kind == _EV_FORCE:
                    self._open[gi][1].append((t, _RANK_FORCE, self._seq, force))
                else:
                    take_samples(gi, t)
                    t0, items = self._open.pop(gi)
                    items.append((t, _RANK_END, self._seq, force))
                    contacts.append(_phase(t0, t, gi, items))
        for j in list(self._open):
            take_samples(j)

    def open_contacts(self) -> list[ContactPhase]:
        """The contact phases in progress, ending now (with the force at the current state),
        by constraint."""
        out = []
        held = self.held
        if not held:
            return out
        from .compiled import forces
        lam = forces(self._p, int(self._state.contact), self.t, self.x)
        for j in sorted(self._open):
            t0, items = self._open[j]
            items = items + [(self.t, _RANK_END, math.inf, float(lam[j - 1]))]
            out.append(_phase(t0, self.t, j, items))
        return out

    def open_contact(self) -> ContactPhase | None:
        """The first contact phase in progress (ending now), if any (see :meth:`open_contacts`)."""
        phases = self.open_contacts()
        return phases[0] if phases else None


def _phase(t0: float, t1: float, constraint: int, items: list) -> ContactPhase:
    items = sorted(items, key=lambda it: (it[0], it[1], it[2]))
    return ContactPhase(t_start=t0, t_end=t1, constraint=constraint,
                        force_t=tuple(it[0] for it in items), force=tuple(it[3] for it in items))
