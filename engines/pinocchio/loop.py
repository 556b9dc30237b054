"""The Pinocchio engine's event loop: scipy steppers, Brent-located events, rigid wall.

Time stepping is scipy's DOP853 (or RK45, Radau: Radau gets the ABA-derivative
Jacobian) driven step by step by this module's own loop -- independent of the
reference engine's C loop and of the Exudyn loop -- in physical time τ with
state y = (θ, θ') of a :class:`~.chain.PinocchioChain`.  After every accepted
step the gaps (Eq. 36) are checked on the step's dense output:

* **crossing**: a gap that turns negative brackets a root, located by Brent's
  method to ``event_tol`` (non-dimensional);
* **grazing**: a gap positive at both ends but whose cubic Hermite model (end
  values and rates, :func:`~mbxval.engines.plumbing.hermite_min`) comes within
  gap_tol of the wall is sampled on the dense output for a bracket;
* **release**: the multiplier λ_k of a held point reaching 0 (Brent, to ``event_tol``).

At every event (and at the start of a run) the contact rule settles the state
(:meth:`_Run.resolve`, with the solvers of :mod:`.contact`):

1. **impact** (Eq. 20-23): while a touching point approaches the wall, the
   generalised Newton rule on the active set (``impulseDynamics`` with the rows of
   A, restitution e; :func:`~.contact.newton_impact`), over every touching point
   that does not separate, held ones included; simultaneous impacts of two points
   are one impact with |A| = 2.  One :class:`Impact` per approaching point of A (same
   t, the whole state before and after).  The **rattling rule**: a point approaching
   slower than ``v_stick`` while its free acceleration points into the wall gets
   e = 0 in that impact -- one impact record, post normal velocity 0 -- and comes
   to rest; with ``persistent_contact`` False it stops the run
   (Status.IMPACT_ACCUMULATION) instead;
2. **resting contact**: over the touching points at rest (|ḣ| at round-off) the
   held set H of the LCP λ_H >= 0, ḧ_k >= 0 outside H (``forwardDynamics`` with the
   rows of each subset; :func:`~.contact.held_set`); a point at rest after a
   plastic impact enters H without a second record; at a release the released
   point leaves and H is solved again over the others (no impact is recorded: the
   field is continuous there).  H is integrated as bilateral constraints until the
   next event; each phase of a point is a :class:`ContactPhase` with its normal
   force λ (``lambda_c`` [N] / (M1/l1)) sampled at the phase start and end, at the
   output grid times inside it, and on both sides of every change of H or impact.

Guards: ``max_events_per_step`` impacts within one step 2π/(ω̄1 N) stop the run
(MAX_EVENTS); ``max_rattle_impacts`` consecutive impacts of one point, each slower
and sooner than the last (:class:`~mbxval.engines.plumbing.RattleGuard`, the
reference engine's rule and default), stop it with IMPACT_ACCUMULATION; the
``wall_clock_limit`` is checked before every step (Status.TIME_LIMIT).

``gap_tol`` is the one penetration tolerance: an initial gap below -gap_tol is an
error, a point at rest within gap_tol of the wall counts as touching, and held
gaps are projected back once they drift by 0.1 gap_tol (and at every event and
the end of a run, so a restart finds them exactly on the wall).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.integrate import DOP853, RK45, Radau
from scipy.optimize import brentq

from mbxval.reference.results import ContactPhase, Impact, SimulationError, Status

from ..plumbing import RattleGuard, Stop, WallClock, hermite_min
from ..protocol import RawRun
from .chain import PinocchioChain
from .contact import Units, held_set, newton_impact

__all__ = ["INTEGRATORS", "run_event_driven"]

#: the ``integrator`` option's values
INTEGRATORS = {"dop853": DOP853, "rk45": RK45, "radau": Radau}
#: a gap value that is certainly not round-off (units of l1): a fresh gap must exceed it
#: before a return to zero counts as an impact
_POSITIVE = 1e-14
#: the smallest gap (units of l1) that separates an approaching point from the wall at an
#: event instant (the located point itself is at |h| ~ |ḣ| event_tol)
_TOUCH_FLOOR = 1e-13
#: impacts and rest decisions allowed at one instant before Status.MAX_EVENTS
_MAX_ROUNDS = 12


def run_event_driven(chain: PinocchioChain, options: dict, window: float, x0, t0, grid, t_end,
                     *, engine: str = "pinocchio") -> RawRun:
    """Integrate ``chain`` from (x0, t0) to t_end with impacts, samples on ``grid``.

    x0, t0, grid, t_end: non-dimensional (the reference's terms); options: the
    engine's parsed options (:func:`~mbxval.engines.plumbing.parse_options`);
    window: the step 2π/(ω̄1 N) in physical time (for ``max_events_per_step``).
    """
    return _Run(chain, options, window, x0, t0, grid, t_end, engine).execute()


@dataclass
class _Event:
    tau: float
    kind: str  # "gap" or "release"
    constraint: int  # 0-based


def rest_tol(x) -> float:
    """Round-off bound (non-dimensional) on a normal rate or percussion that vanishes in exact
    arithmetic (after a projection, a plastic impact, at a release): 1e-12 (1 + |ψ̇|_1)."""
    return 1e-12 * (1.0 + float(np.abs(x[3:]).sum()))


class _Run:
    """One integration from (x0, t0) to t_end (times non-dimensional outside, τ inside)."""

    def __init__(self, chain: PinocchioChain, options: dict, window: float, x0, t0, grid, t_end,
                 engine: str):
        self.ch, self.name = chain, engine
        o = options
        self.alpha = chain.alpha
        self.units = Units.of(chain)
        self.e = chain.physical.restitution
        self.has_wall = math.isfinite(self.ch.wall)
        self.rtol = o["rtol"]
        # atol on non-dimensional angles and rates -> physical rates are alpha1 times larger
        self.atol = np.concatenate((np.full(3, o["atol"]), np.full(3, o["atol"] * self.alpha)))
        self.event_tol = o["event_tol"]
        self.xtol = o["event_tol"] / self.alpha / 4.0
        self.v_stick = o["v_stick"]
        self.gap_tol = o["gap_tol"]
        self.allow_contact = bool(o["persistent_contact"])
        self.max_events = o["max_events_per_step"]
        self.window = float(window)  # one step 2π/(ω̄1 N), physical
        self.rattle = RattleGuard(o["max_rattle_impacts"])
        self.wall_clock_limit = o["wall_clock_limit"]
        self.clock: WallClock | None = None
        self.last_step = math.nan  # the integrator's last step, non-dimensional
        self.solver_cls = INTEGRATORS[o["integrator"]]
        self.t_end = float(t_end)
        self.tau0, self.tau_end = t0 / self.alpha, t_end / self.alpha
        self.grid = np.asarray(grid, float)
        self.grid_tau = self.grid / self.alpha
        self.y = chain.to_internal(x0)
        self.tau = self.tau0
        self.held: list[int] = []          # the held set H (sorted), bilateral constraints
        self.held_since: dict[int, float] = {}
        self.force_t: dict[int, list] = {}  # normal-force samples of the open phases
        self.force: dict[int, list] = {}
        self.fresh: set[int] = set()       # gaps that start a segment at ~0 moving away
        self.impacts: list[Impact] = []
        self.contacts: list[ContactPhase] = []
        self.recent = deque()
        self.samples = np.full((len(self.grid), 6), np.nan)
        self.k = 0
        self.stats = {"integrator": o["integrator"], "rtol": self.rtol, "atol": o["atol"],
                      "steps": 0, "rhs_evaluations": 0, "segments": 0, "contact_phases": 0,
                      "simultaneous_impacts": 0, "max_event_residual": 0.0,
                      "max_contact_drift": 0.0, "projections": 0}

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

    def slowness(self) -> str:
        """Why a run is slow (for the wall-clock limit's message)."""
        step = (f"integrator step {self.last_step:.3g} (non-dimensional)"
                if math.isfinite(self.last_step) else "no integrator step yet")
        return f"{self.clock.recent()} impacts in the last second, {step}, {len(self.impacts)} impacts in all"

    def gap_values(self, y):
        h, hdot, Jn = self.ch.gaps(y[:3], y[3:])
        return h, hdot / self.alpha, Jn  # hdot non-dimensional (dh/dt)

    def gap_accelerations(self, tau, y):
        """d²h/dt² (non-dimensional, (3,)) with the held set H held, at state y."""
        a, _ = self.ch.constrained_acceleration(tau, y[:3], y[3:], self.held)
        return self.ch.gap_accelerations(y[:3], y[3:], a) / self.units.acceleration

    def free_gap_acceleration(self, tau, y, k):
        """d²h_k/dt² (non-dimensional) with the currently held gaps held, at state y."""
        return float(self.gap_accelerations(tau, y)[k])

    def forces(self, tau, y, rows) -> np.ndarray:
        """Normal forces λ (non-dimensional, M1/l1) with ``rows`` held, at state y."""
        if not rows:
            return np.zeros(0)
        return self.ch.constrained_acceleration(tau, y[:3], y[3:], rows)[1] / self.units.force

    def add_force(self, k, t, value, *, jump=False):
        """A normal-force sample of held point k; at the time of the last one it replaces it,
        unless ``jump`` (the value after an impact or a change of H, kept beside the one before)."""
        ts, fs = self.force_t[k], self.force[k]
        if ts and ts[-1] == t and not jump:
            fs[-1] = float(value)
            return
        ts.append(float(t))
        fs.append(float(value))

    def record(self, upto_tau, dense=None):
        """Write output samples at grid times <= upto_tau (from ``dense``, or the current y),
        with the normal forces of the held points."""
        while self.k < len(self.grid_tau):
            tg = self.grid_tau[self.k]
            if tg > upto_tau:
                break
            yk = self.y if dense is None else dense(tg)
            self.samples[self.k] = self.ch.to_external(yk)
            if self.held:
                for k, lam in zip(self.held, self.forces(tg, yk, self.held)):
                    self.add_force(k, self.grid[self.k], lam)
            self.k += 1

    # -- main loop ------------------------------------------------------------
    def execute(self) -> RawRun:
        status, message = Status.SUCCESS, ""
        self.clock = WallClock(self.name, self.wall_clock_limit, self.slowness)
        try:
            if self.has_wall:
                h, _, _ = self.gap_values(self.y)
                worst = int(np.argmin(h))
                if h[worst] < -self.gap_tol:
                    raise SimulationError(
                        f"{self.name}: the initial state penetrates the wall: h{worst + 1} = "
                        f"{h[worst]:.6g} < 0 (Eq. 36)")
            # samples at (or, by round-off, just before) the start
            self.record(self.tau + 1e-12 * max(1.0, abs(self.tau)))
            if self.has_wall:
                self.resolve()
            while self.tau < self.tau_end:
                self.segment()
        except Stop as stop:
            status, message = stop.status, stop.message
        if self.held:  # a restart finds the held points exactly on the wall
            self.project()
        t_final = self.t_end if status.ok else self.t_nd(self.tau)
        if status.ok:
            self.record(self.tau_end + 1e-9 * max(1.0, abs(self.tau_end)))
        x_final = self.ch.to_external(self.y)
        final = self.forces(self.tau, self.y, self.held)
        for k, lam in zip(list(self.held), final):  # contact phases still open at the end
            self.close_phase(k, t_final, lam)
        n = self.k
        self.stats["impacts"] = len(self.impacts)
        return RawRun(t=self.grid[:n].copy(), x=self.samples[:n].copy(), t_final=t_final,
                      x_final=x_final, impacts=self.impacts, contacts=self.contacts,
                      stats=self.stats, status=status, message=message)

    def first_step(self):
        """A first step short enough to resolve the flight of a fresh gap (None: default)."""
        if not self.fresh:
            return None
        best = None
        _, hdot, _ = self.gap_values(self.y)
        acc = self.gap_accelerations(self.tau, self.y)
        for k in self.fresh:
            if acc[k] < 0.0 and hdot[k] > 0.0:
                flight = 2.0 * hdot[k] / -acc[k] / self.alpha  # physical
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
            self.clock.check(self.t_nd(self.tau), self.t_end)  # self.tau: the last accepted step
            msg = solver.step()
            self.stats["steps"] += 1
            self.last_step = float(solver.step_size) * self.alpha
            if solver.status == "failed":
                raise Stop(Status.ENGINE_FAILURE, f"{self.name}: integrator failed at "
                                                   f"t = {self.t_nd(solver.t):.12g}: {msg}")
            tau_new, y_new = solver.t, solver.y.copy()
            if not np.all(np.isfinite(y_new)):
                self.y, self.tau = y_old, tau_old
                raise Stop(Status.NONFINITE, f"{self.name}: non-finite state at "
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
                self.resolve(released=event.constraint)
            else:
                h, hdot, _ = self.gap_values(self.y)
                k = event.constraint
                if abs(hdot[k]) > 0:
                    self.stats["max_event_residual"] = max(self.stats["max_event_residual"],
                                                           float(abs(h[k] / hdot[k])))
                self.resolve(primary=k)
            return

    def event_values(self, tau, y):
        if not self.has_wall:
            return None
        h, hdot, _ = self.gap_values(y)
        return {"h": h, "hdot": hdot, "lam": self.forces(tau, y, self.held)}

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
            if gb["lam"][j] > 0.0:
                continue
            if ga["lam"][j] > 0.0:
                def f(t, j=j):
                    y = dense(t)
                    return self.ch.constrained_acceleration(t, y[:3], y[3:], self.held)[1][j]
                found.append(_Event(self.root(f, ta, tb), "release", k))
            elif gb["lam"][j] < 0.0:  # λ never positive in this step (round-off at the start)
                found.append(_Event(ta, "release", k))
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
        suspicious = h_b <= 0.0 or hermite_min(h_a, d_a, h_b, d_b) <= margin
        if not suspicious:
            return None
        if not fresh and h_b <= 0.0 and h_a > 0.0 and d_a < 0.0 and d_b < 0.0 \
                and hermite_min(h_a, d_a, h_b, d_b) >= h_b:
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
            raise Stop(Status.ENGINE_FAILURE,
                        f"{self.name}: constraint {k + 1} penetrates the wall right after "
                        f"t = {self.t_nd(ta):.12g} (h{k + 1} = {h_b:.3g}); the step was too "
                        "long to resolve the flight")
        return None

    # -- the contact rule at an instant ---------------------------------------
    def touching(self, primary):
        """The touching points that do not separate: h_k within the event tolerance of 0
        (a point at rest: within gap_tol), and ḣ_k <= round-off; the held ones are among
        them (projected onto h = 0, ḣ = 0)."""
        h, hdot, _ = self.gap_values(self.y)
        rt = rest_tol(self.ch.to_external(self.y))
        out = []
        for k in range(3):
            if hdot[k] > rt:
                continue  # separating
            near = self.gap_tol if hdot[k] >= -rt else max(_TOUCH_FLOOR,
                                                          4.0 * self.event_tol * abs(hdot[k]))
            if k == primary or k in self.held or h[k] <= near:
                out.append(k)
        return out, hdot, rt

    def resolve(self, primary=None, released=None):
        """Settle the state at the current instant by the contact rule.

        While a touching point approaches: one generalised Newton impact over the touching
        points (:meth:`impact`); then the held set over the touching points at rest
        (:func:`~.contact.held_set`; ``released``, the point whose multiplier just reached
        0, is left out), contact phases opened and closed accordingly.
        primary: the point whose gap event was located (0-based), if any.
        """
        before = list(self.held)
        t = self.t_nd(self.tau)
        force_before = self.forces(self.tau, self.y, before)  # (at a release: the located 0)
        if before:
            self.project()
        impacted = False
        for _ in range(_MAX_ROUNDS):
            touching, hdot, rt = self.touching(primary)
            if not any(hdot[k] < -rt for k in touching):
                break
            self.impact(touching, hdot, rt)
            impacted, primary = True, None
        else:
            raise Stop(Status.MAX_EVENTS, f"{self.name}: simultaneous impacts do not resolve at "
                                           f"t = {t:.12g}")
        resting = [k for k in touching if k != released]
        hs = held_set(self.ch, self.tau, self.y[:3], self.y[3:], resting, self.units)
        rows = list(hs.rows)
        if rows and not self.allow_contact:  # (then nothing is ever held before)
            k = rows[0]
            raise Stop(Status.IMPACT_ACCUMULATION,
                       f"{self.name}: impacts accumulate at t = {t:.12g} on constraint {k + 1} "
                       f"(point O{k + 2} resting on the wall) and persistent contact is disabled")
        self.set_held(rows, before, force_before, hs.force, t, impacted)
        h, _, _ = self.gap_values(self.y)
        self.fresh = {k for k in range(3) if k not in self.held and h[k] <= self.gap_tol}

    def set_held(self, rows, before, force_before, force_after, t, impacted):
        """Make ``rows`` the held set: close the phases of the points that leave (force sample
        before the instant), open those of the points that join, and sample the forces of
        the points that stay on both sides of a change."""
        changed = impacted or rows != before
        for j, k in enumerate(before):
            if k not in rows:
                self.close_phase(k, t, force_before[j])
            elif changed:
                self.add_force(k, t, force_before[j])
        self.held = list(rows)
        for j, k in enumerate(rows):
            if k not in before:
                self.held_since[k] = t
                self.force_t[k], self.force[k] = [], []
                self.stats["contact_phases"] += 1
            self.add_force(k, t, force_after[j], jump=changed and k in before)
        if rows != before:
            self.rattle.reset()
        if rows:
            self.project()

    def close_phase(self, k, t, force):
        self.add_force(k, t, force)
        self.contacts.append(ContactPhase(t_start=self.held_since.pop(k), t_end=t,
                                          constraint=k + 1, force_t=tuple(self.force_t.pop(k)),
                                          force=tuple(self.force.pop(k))))
        if k in self.held:
            self.held.remove(k)

    def impact(self, touching, hdot, rt):
        """One impact (Eq. 20-23) over ``touching`` by the generalised Newton rule on the active
        set, the rattling rule giving e = 0 to a slow point pressed into the wall."""
        tau, y = self.tau, self.y
        t = self.t_nd(tau)
        restitution, slow, acc = {}, [], None
        for k in touching:
            restitution[k] = self.e
            if -self.v_stick < hdot[k] < -rt and k not in self.held:
                acc = self.gap_accelerations(tau, y) if acc is None else acc
                if acc[k] < 0.0:  # the rattling rule
                    if not self.allow_contact:
                        raise Stop(Status.IMPACT_ACCUMULATION,
                                   f"{self.name}: impacts accumulate at t = {t:.12g} on constraint "
                                   f"{k + 1} (point O{k + 2} resting on the wall) and persistent "
                                   "contact is disabled")
                    restitution[k] = 0.0
                    slow.append(k)
        sol = newton_impact(self.ch, y[:3], y[3:], touching, restitution, self.units, rt)
        if not sol.valid:
            raise Stop(Status.ENGINE_FAILURE,
                       f"{self.name}: no active set meets the impact rule at t = {t:.12g} "
                       f"(touching constraints {[k + 1 for k in touching]}, margin {sol.margin:.3g})")
        x_minus = self.ch.to_external(y)
        self.y = np.concatenate((y[:3], sol.v_plus))
        x_plus = self.ch.to_external(self.y)
        hits = [k for k in sol.active if hdot[k] < -rt]
        if len(hits) > 1:
            self.stats["simultaneous_impacts"] += 1
        for k in hits:
            self.impacts.append(Impact(t=t, constraint=k + 1, psi=x_minus[:3].copy(),
                                       dpsi_minus=x_minus[3:].copy(), dpsi_plus=x_plus[3:].copy()))
            self.clock.event()
            self.count_impact(t, k)
        if len(hits) == 1 and not slow:
            k = hits[0]
            if self.rattle.update(k + 1, t, abs(hdot[k])):
                raise Stop(Status.IMPACT_ACCUMULATION, self.rattle.message(self.name, f"O{k + 2}"))
        else:
            self.rattle.reset()

    def count_impact(self, t, k):
        self.recent.append(t)
        while self.recent and self.recent[0] < t - self.window * self.alpha:
            self.recent.popleft()
        if len(self.recent) > self.max_events:
            raise Stop(Status.MAX_EVENTS,
                        f"{self.name}: more than {self.max_events} impacts within one step "
                        f"({self.window * self.alpha:.3g}) at t = {t:.12g}, constraint {k + 1} "
                        f"(point O{k + 2})")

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
