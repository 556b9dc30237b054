r"""An independent event-driven solver of the reference problem: scipy's DOP853 with terminal events.

The oracle of the compiled driver (:mod:`.flow`, ``solver.c``): the same
problem -- the free flow of Eq. 2 as a first-order system, the gaps of Eq. 36,
the generalised Newton impact map of Eq. 20-23 on an active set, persistent
contact of any set of points -- solved by an event loop of its own around
:func:`scipy.integrate.solve_ivp` (method DOP853, an explicit Runge-Kutta
8(5,3) with its own step control, dense output and event location).  Nothing
of the driver's algorithm is shared: no partial steps, no Hermite grazing
test, no own root finder, no projection of contact states; only the model, the
CasADi functions of :func:`mbxval.engines.reference.compiled.functions`
(``mbx_rhs``, ``mbx_gaps``, ``mbx_hold{m}``, ``mbx_lcp{m}``, ``mbx_newton{m}``
for the subsets m of the constraints, bit i = constraint i + 1), evaluated by
CasADi's own virtual machine (through ``Function.buffer``, no C compiler
involved).

The event loop (:func:`solve`):

* a segment integrates the field of the held set H (the free field of Eq. 2 when H
  is empty, else ``mbx_hold{H}``: the gaps of H held at zero, multipliers Λ_H) with
  terminal events h_j = 0 crossed downwards for every gap j not held, and Λ_k = 0
  crossed downwards (a release) for every k in H; scipy checks event signs at step
  ends only, so the minima of every free gap (hdot_j = 0 crossed upwards, recorded
  as non-terminal events) are checked too: a minimum deeper than :func:`touch_tol`
  below the wall marks a dip inside one step, and the segment is integrated again
  up to that minimum, where the crossing is then seen; a gap that starts a segment
  at the wall without approaching it (just impacted, released, leaving at rest) is
  disarmed until its rate turns negative (its apex), so that scipy does not locate
  the crossing at the segment start again, and armed from then on (a slow rebound's
  apex may lie within the touching tolerance; an apex at or below the wall is a
  touch, resolved there);
* at an event instant the contact rule (the project's CONTACT_RULE) settles the
  state, :meth:`_Problem.resolve`.  Touching: held, the located gap, or
  h_j <= :func:`touch_tol`; at rest: |hdot_j| <= :func:`rest_tol`.
  1. while a touching point approaches (hdot_j < -rest): one impact by the
     generalised Newton rule on the active set: over the touching points T that do
     not separate (held ones included), the largest A ⊆ T (ties: the best margin on
     Newton's law for T \ A) with percussions >= 0 (``mbx_newton{A}``) and every
     point of T \ A separating or at rest afterwards; restitution e on every row,
     except the rattling rule: an approaching point slower than v_stick whose
     acceleration (H held) points into the wall gets e = 0.  One Impact per
     approaching point of A;
  2. then the held set over the touching points at rest R (a point just released
     excluded): the subset H ⊆ R with Λ_H >= 0 and ḧ_k >= 0 on R \ H
     (``mbx_lcp{H}``), by enumeration -- the one whose smallest condition is
     largest.  Points that join H open a contact phase, points that leave close
     one, with the normal force Λ sampled at both ends, at the output times inside
     and before/after every impact or change of H during the phase;
* a point that must rest with ``persistent_contact=False`` stops the run with
  Status.IMPACT_ACCUMULATION; more than ``max_events`` events in the run, or more
  than ``max_events_per_instant`` actions at one instant, with Status.MAX_EVENTS;
  no valid active set (round-off) with Status.ENGINE_FAILURE, as a failure of
  ``solve_ivp``; a non-finite rate of change with Status.NONFINITE.

A sample requested exactly at an event time gets the pre-event state (scipy's
dense output at the event).  It is slow (a Python loop around scipy) and
meant as a yardstick: for tests, and as the speed reference of ``mbxval bench``.
"""
from __future__ import annotations

import math
from itertools import combinations

import numpy as np

from mbxval.reference.geometry import POINT_NAMES
from mbxval.reference.params import NONDIM_FIELDS, NondimParams
from mbxval.reference.results import ContactPhase, Impact, Result, SimulationError, Status

__all__ = ["solve", "touch_tol", "rest_tol", "ENGINE", "DEFAULT_GAP_TOL"]

#: the engine name of the oracle's results
ENGINE = "oracle"
#: a start state with a gap below -gap_tol is an error (units of l1)
DEFAULT_GAP_TOL = 1e-9
_E_INDEX = NONDIM_FIELDS.index("e")


def touch_tol(rtol: float, atol: float) -> float:
    """A gap h_j <= this at an event instant is touching the wall (units of l1).

    Ten times the local accuracy the integration is asked for: a gap that
    crosses at the same instant in exact arithmetic lies within the
    interpolation error of the located state, which is of that order.
    """
    return 10.0 * (rtol + atol)


def rest_tol(x) -> float:
    """|hdot_j| <= this is a point at rest on the wall: 1e-9 (1 + max |ψ̇|).

    Far above the round-off of the e = 0 map (1e-16) and the drift of the
    normal rate while a contact is integrated at rtol <= 1e-10, far below any
    v_stick in use.
    """
    return 1e-9 * (1.0 + float(np.max(np.abs(x[3:]))))


class _Eval:
    """A CasADi Function evaluated through its buffer: ``f(*inputs)`` -> list of output arrays."""

    def __init__(self, fn):
        self._buf, self._run = fn.buffer()
        self._ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._views = [memoryview(a) for a in self._ins + self._outs]
        for i in range(fn.n_in()):
            self._buf.set_arg(i, self._views[i])
        for i in range(fn.n_out()):
            self._buf.set_res(i, self._views[fn.n_in() + i])
        self.calls = 0

    def __call__(self, *args):
        for a, v in zip(self._ins, args):
            a[:] = v
        self._run()
        self.calls += 1
        return [o.copy() for o in self._outs]


class _NonFinite(Exception):
    def __init__(self, t: float):
        super().__init__(t)
        self.t = t


class _Stop(Exception):
    def __init__(self, status: Status, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def _rows(mask: int) -> list[int]:
    return [i for i in range(3) if (mask >> i) & 1]


def _mask(rows) -> int:
    return sum(1 << i for i in rows)


class _Problem:
    """The model's functions at one parameter vector, and the run's records."""

    def __init__(self, params: NondimParams, v_stick, persistent_contact, max_events,
                 max_events_per_instant, rtol, atol):
        from mbxval.engines.reference.compiled import functions
        F = functions()
        self.p = np.asarray(params.vector(), dtype=float)
        self.e = float(params.e)
        self.q1, self.omega1 = float(params.q1), float(params.omega1)
        self.has_wall = bool(params.has_wall)
        self.rhs = _Eval(F["mbx_rhs"])
        self.gaps = _Eval(F["mbx_gaps"])
        self.hold = {m: _Eval(F[f"mbx_hold{m}"]) for m in range(1, 8)}
        self.lcp = {m: _Eval(F[f"mbx_lcp{m}"]) for m in range(8)}
        self.newton = {m: _Eval(F[f"mbx_newton{m}"]) for m in range(1, 8)}
        self.v_stick, self.persistent_contact = float(v_stick), bool(persistent_contact)
        self.max_events, self.max_events_per_instant = int(max_events), int(max_events_per_instant)
        self.touch = touch_tol(rtol, atol)
        self.held = 0               # the held set H (bitmask; bit i: constraint i + 1)
        self.max_held = 0
        self.simultaneous = 0
        self.phases: dict[int, tuple[float, list]] = {}  # open phases: k -> (t0, force samples)
        self.armed: set[int] = set()  # gaps past their apex, armed even within touch of the wall
        self.seq = 0
        self.impacts: list[Impact] = []
        self.contacts: list[ContactPhase] = []
        self.events = 0
        self._gap_key = None
        self._gap_val = None

    # -- model -------------------------------------------------------------
    def u(self, t: float) -> float:
        """The forcing torque q1 cos(ω1 t) (Eq. 8)."""
        return self.q1 * math.cos(self.omega1 * t)

    def h_hd(self, x):
        """(h (3,), hdot (3,)) at x, cached for the event functions of one (t, x)."""
        key = x.tobytes()
        if key != self._gap_key:
            h, hd, _ = self.gaps(x, self.p)
            self._gap_key, self._gap_val = key, (h, hd)
        return self._gap_val

    def free_field(self, t, x):
        f = self.rhs(x, self.u(t), self.p)[0]
        if not math.isfinite(f.sum()):  # any inf or nan
            raise _NonFinite(t)
        return f

    def field(self, mask):
        """The field with the constraints of ``mask`` held (the free field for 0)."""
        if not mask:
            return self.free_field
        fn = self.hold[mask]

        def f(t, x):
            out = fn(x, self.u(t), self.p)[0]
            if not math.isfinite(out.sum()):
                raise _NonFinite(t)
            return out
        return f

    def lcp_values(self, mask, t, x):
        """(Λ (3,), ḧ (3,)) with the constraints of ``mask`` held at (t, x)."""
        lam, hdd = self.lcp[mask](x, self.u(t), self.p)
        return lam, hdd

    def multiplier(self, mask, k, t, x) -> float:
        return float(self.lcp[mask](x, self.u(t), self.p)[0][k])

    # -- events ------------------------------------------------------------
    def event_functions(self, x):
        """The events of a segment starting at x.

        Terminal: every free gap crossing zero downwards; each held gap's multiplier crossing
        zero downwards (release).  A gap that starts at the wall without approaching it (just
        impacted, released, or leaving at rest) has h = 0 at the segment start, where scipy
        would locate its crossing again: it is disarmed until its rate turns negative (its
        apex, a terminal event after which the segment is restarted with it armed).
        Non-terminal: the minimum of every armed gap (its rate crossing zero upwards), for
        the check of a dip inside one step.
        """
        terminal, minima = [], []
        if self.has_wall:
            h, hd = self.h_hd(x)
            rest = rest_tol(x)
            for j in range(3):
                if (self.held >> j) & 1:
                    continue
                if h[j] <= self.touch and hd[j] >= -rest and j not in self.armed:
                    a = lambda t, x, j=j: float(self.h_hd(x)[1][j])  # noqa: E731
                    a.terminal, a.direction, a.kind, a.gap = True, -1, "apex", j
                    terminal.append(a)
                    continue
                g = lambda t, x, j=j: float(self.h_hd(x)[0][j])  # noqa: E731
                g.terminal, g.direction, g.kind, g.gap = True, -1, "gap", j
                m = lambda t, x, j=j: float(self.h_hd(x)[1][j])  # noqa: E731
                m.terminal, m.direction, m.kind, m.gap = False, 1, "minimum", j
                terminal.append(g)
                minima.append(m)
        held = self.held
        for k in _rows(held):
            r = lambda t, x, k=k: self.multiplier(held, k, t, x)  # noqa: E731
            r.terminal, r.direction, r.kind, r.gap = True, -1, "release", k
            terminal.append(r)
        return terminal + minima

    # -- records -------------------------------------------------------------
    def _count(self, t, gi):
        self.events += 1
        if self.events > self.max_events:
            raise _Stop(Status.MAX_EVENTS, f"{ENGINE}: more than {self.max_events} events "
                        f"(max_events) at t = {t:.12g} on constraint {gi + 1} "
                        f"(point {POINT_NAMES[gi + 1]})")

    def _record_impact(self, t, gi, xm, xp):
        self.impacts.append(Impact(t=float(t), constraint=gi + 1, psi=xm[:3].copy(),
                                   dpsi_minus=xm[3:].copy(), dpsi_plus=xp[3:].copy()))

    def force_sample(self, k, t, value, rank):
        self.seq += 1
        self.phases[k][1].append((float(t), rank, self.seq, float(value)))

    def open_phase(self, k, t, value):
        self.phases[k] = (float(t), [])
        self.force_sample(k, t, value, 0)

    def close_phase(self, k, t, value):
        self.force_sample(k, t, value, 3)
        t0, items = self.phases.pop(k)
        items.sort(key=lambda it: it[:3])
        self.contacts.append(ContactPhase(t_start=t0, t_end=float(t), constraint=k + 1,
                                          force_t=tuple(it[0] for it in items),
                                          force=tuple(it[3] for it in items)))

    def sample_forces(self, ts, xs):
        """Force samples of the held points at output times ts inside their phases."""
        if not self.held:
            return
        for t, x in zip(ts, xs):
            lam, _ = self.lcp_values(self.held, t, x)
            for k in _rows(self.held):
                if t > self.phases[k][0]:
                    self.force_sample(k, t, lam[k], 1)

    # -- the contact rule at one instant ---------------------------------------
    def _active_set(self, x, T, e3, hd, rest):
        """The generalised Newton rule on the active set over T (0-based points): (A, x+)."""
        best = None
        for size in range(len(T), 0, -1):
            for A in combinations(T, size):
                xp, perc = self.newton[_mask(A)](x, self.p, e3)
                _, hp, _ = self.gaps(xp, self.p)
                out = [k for k in T if k not in A]
                valid = all(perc[k] >= -rest for k in A) and all(hp[k] >= -rest for k in out)
                margin = min([perc[k] for k in A] + [hp[k] + e3[k] * hd[k] for k in out])
                if valid and (best is None or margin > best[0]):
                    best = (margin, A, xp)
            if best is not None:
                return best[1], best[2]
        return None, None

    def _held_set(self, t, x, R):
        """The held set over the points at rest R: (H bitmask, Λ (3,))."""
        best = None
        for size in range(len(R), -1, -1):
            for H in combinations(R, size):
                lam, hdd = self.lcp_values(_mask(H), t, x)
                conds = [lam[k] for k in H] + [hdd[k] for k in R if k not in H]
                margin = min(conds) if conds else math.inf
                if best is None or margin > best[0]:
                    best = (margin, _mask(H), lam)
        return best[1], best[2]

    def resolve(self, t, x, primary=-1, released=-1):
        """Settle (t, x) by the contact rule (module docstring); returns the state after it."""
        self.armed.clear()
        if not self.has_wall:
            return x
        H0 = self.held
        lam0, _ = self.lcp_values(H0, t, x)
        impacted = False
        for _ in range(self.max_events_per_instant):
            h, hd = self.h_hd(x)
            rest = rest_tol(x)
            T = [j for j in range(3)
                 if hd[j] <= rest and not (j == released and hd[j] >= -rest)
                 and ((H0 >> j) & 1 or j == primary or h[j] <= self.touch)]
            approaching = [j for j in T if hd[j] < -rest]
            if not approaching:
                break
            _, acc = self.lcp_values(H0, t, x)
            e3 = np.full(3, self.e)
            slow = [j for j in approaching if -hd[j] < self.v_stick and acc[j] < 0.0]
            if slow and not self.persistent_contact:
                raise _Stop(Status.IMPACT_ACCUMULATION,
                            f"{ENGINE}: impacts accumulate on constraint {slow[0] + 1} (point "
                            f"{POINT_NAMES[slow[0] + 1]}) at t = {t:.12g}: the point comes to "
                            "rest on the wall and persistent contact is disabled "
                            "(persistent_contact=False)")
            e3[slow] = 0.0
            A, xp = self._active_set(x, T, e3, hd, rest)
            if A is None:
                raise _Stop(Status.ENGINE_FAILURE, f"{ENGINE}: no active set meets the impact "
                            f"rule at t = {t:.12g} (touching {[j + 1 for j in T]})")
            hits = [j for j in A if hd[j] < -rest]
            for j in hits:
                self._count(t, j)
                self._record_impact(t, j, x, xp)
            self.simultaneous += len(hits) > 1
            x, impacted = np.asarray(xp, dtype=float), True
        else:
            raise _Stop(Status.MAX_EVENTS, f"{ENGINE}: more than {self.max_events_per_instant} "
                        f"actions at t = {t:.12g} (max_events_per_instant)")
        h, hd = self.h_hd(x)
        rest = rest_tol(x)
        R = [j for j in range(3) if j != released and abs(hd[j]) <= rest
             and ((H0 >> j) & 1 or j == primary or h[j] <= self.touch)]
        H, lam = self._held_set(t, x, R)
        joined = _rows(H & ~H0)
        if joined and not self.persistent_contact:
            raise _Stop(Status.IMPACT_ACCUMULATION,
                        f"{ENGINE}: impacts accumulate on constraint {joined[0] + 1} (point "
                        f"{POINT_NAMES[joined[0] + 1]}) at t = {t:.12g}: the point rests on the "
                        "wall and persistent contact is disabled (persistent_contact=False)")
        changed = impacted or H != H0
        for k in _rows(H0 & ~H):
            self.close_phase(k, t, lam0[k])
        for k in range(3):
            if (H0 >> k) & 1 and (H >> k) & 1 and changed:
                self.force_sample(k, t, lam0[k], 2)
                self.force_sample(k, t, lam[k], 2)
            if (H >> k) & 1 and not (H0 >> k) & 1:
                self._count(t, k)
                self.open_phase(k, t, lam[k])
        self.held = H
        self.max_held = max(self.max_held, len(_rows(H)))
        return x


def solve(params: NondimParams, x0, t0: float, t_end: float, t_eval=None, *,
          rtol: float = 1e-12, atol: float = 1e-14, v_stick: float = 1e-6,
          persistent_contact: bool = True, max_events: int = 100_000,
          max_events_per_instant: int = 100, max_step: float = math.inf,
          gap_tol: float = DEFAULT_GAP_TOL) -> Result:
    """Integrate from (x0, t0) to t_end with DOP853 and terminal events; samples at ``t_eval``.

    Args:
        params: non-dimensional parameters.
        x0: initial state (ψ, ψ̇), shape (6,); t0, t_end: non-dimensional times.
        t_eval: sample times (ascending, within [t0, t_end]; shape (k,)); default none.
        rtol, atol: DOP853's tolerances (scipy raises rtol to 100 eps if below).
        v_stick, persistent_contact: the rattling rule (see the module docstring).
        max_events, max_events_per_instant: caps before Status.MAX_EVENTS.
        max_step: largest DOP853 step.
        gap_tol: a start state with a gap below -gap_tol raises SimulationError.

    Returns:
        a :class:`~mbxval.reference.results.Result` (engine ``"oracle"``): samples t (k,),
        x (k, 6) (all requested ones unless the run stopped), impacts, contact phases with
        their force samples, in the order they end (those still open at the end end at
        t_final, by constraint), status and message; stats count rhs evaluations
        (``rhs_evaluations``), ``solve_ivp`` calls (``segments``), impacts, contact phases,
        the most constraints held at once (``max_held``) and the impacts with several
        approaching points (``simultaneous_impacts``).
    """
    from scipy import __version__ as scipy_version
    from scipy.integrate import solve_ivp

    x = np.array(x0, dtype=float).ravel()
    if x.shape != (6,) or not np.all(np.isfinite(x)):
        raise SimulationError(f"{ENGINE}: initial state must be 6 finite numbers, got {x.tolist()}")
    t, t_end = float(t0), float(t_end)
    if not (math.isfinite(t) and math.isfinite(t_end)) or t_end < t:
        raise SimulationError(f"{ENGINE}: need finite t0 <= t_end, got {t0}, {t_end}")
    grid = np.zeros(0) if t_eval is None else np.asarray(t_eval, dtype=float).ravel()
    if grid.size and (np.any(np.diff(grid) < 0) or grid[0] < t or grid[-1] > t_end):
        raise ValueError("t_eval: sample times must be ascending and within [t0, t_end]")
    P = _Problem(params, v_stick, persistent_contact, max_events, max_events_per_instant,
                 rtol, atol)
    if P.has_wall:
        h, _ = P.h_hd(x)
        for i in range(3):
            if h[i] < -gap_tol:
                raise SimulationError(
                    f"{ENGINE}: the state at t = {t:.12g} penetrates the wall: h{i + 1} = "
                    f"{h[i]:.6g} < 0 (Eq. 36, point {POINT_NAMES[i + 1]})")
    ts, xs = [], []
    status, message, segments = Status.SUCCESS, "", 0
    try:
        x = P.resolve(t, x)
        n0 = int(np.searchsorted(grid, t, side="right"))
        ts += grid[:n0].tolist()
        xs += [x.copy()] * n0
        while t < t_end:
            events = P.event_functions(x)
            fun = P.field(P.held)
            t_stop = t_end
            while True:  # again up to the first gap minimum found below the wall, if any
                dense = bool(np.any((grid > t) & (grid <= t_stop)))
                sol = solve_ivp(fun, (t, t_stop), x, method="DOP853", rtol=rtol, atol=atol,
                                max_step=max_step, events=events or None, dense_output=dense)
                segments += 1
                if sol.status < 0:
                    raise _Stop(Status.ENGINE_FAILURE, f"{ENGINE}: solve_ivp failed after t = "
                                f"{sol.t[-1]:.12g}: {sol.message}")
                dip = _first_dip(P, events, sol, t, -P.touch)
                if dip is None:
                    break
                t_stop = dip
            t_new, x_new = float(sol.t[-1]), np.array(sol.y[:, -1], dtype=float)
            te = grid[(grid > t) & (grid <= t_new)]
            if te.size:
                xe = list(np.atleast_2d(sol.sol(te)).T.copy())
                ts += te.tolist()
                xs += xe
                P.sample_forces(te, xe)
            t, x = t_new, x_new
            if sol.status == 0:
                if t < t_end:  # stopped at a gap minimum at the wall: a touch
                    x = P.resolve(t, x)
                continue
            k = next(k for k, ev in enumerate(events) if ev.terminal and len(sol.t_events[k]))
            x = np.array(sol.y_events[k][0], dtype=float)
            if events[k].kind == "apex":  # the gap is above the wall again: arm it
                if P.h_hd(x)[0][events[k].gap] > 0.0:
                    P.armed.add(events[k].gap)
                else:  # a flight too short to leave the wall: the point is touching it
                    x = P.resolve(t, x, primary=events[k].gap)
                continue
            if events[k].kind == "release":
                x = P.resolve(t, x, released=events[k].gap)
            else:
                x = P.resolve(t, x, primary=events[k].gap)
    except _Stop as stop:
        status, message = stop.status, stop.message
    except _NonFinite as nf:
        status = Status.NONFINITE
        message = (f"{ENGINE}: the state became non-finite at t = {nf.t:.12g} "
                   f"(last finite state {x.tolist()} at t = {t:.12g})")
    if P.held:  # phases still open at the end end at t_final
        lam, _ = P.lcp_values(P.held, t, x)
        for k in _rows(P.held):
            P.close_phase(k, t, lam[k])
    contacts = list(P.contacts)
    rhs_evals = P.rhs.calls + sum(f.calls for f in P.hold.values())
    return Result(engine=ENGINE, t=np.asarray(ts, float), x=np.asarray(xs, float).reshape(-1, 6),
                  impacts=tuple(P.impacts), t_final=t, x_final=np.asarray(x, float),
                  status=status, message=message, contacts=tuple(contacts),
                  stats={"impacts": len(P.impacts), "contact_phases": len(contacts),
                         "rhs_evaluations": rhs_evals, "segments": segments,
                         "max_held": P.max_held, "simultaneous_impacts": P.simultaneous},
                  provenance={"engine": ENGINE, "method": "DOP853", "rtol": rtol, "atol": atol,
                              "scipy": scipy_version})


def _first_dip(P: _Problem, events, sol, t0: float, depth: float):
    """Earliest recorded gap minimum in (t0, end of sol) below ``depth`` (a dip inside a step)."""
    t_end = float(sol.t[-1])
    dip = None
    for k, ev in enumerate(events):
        if ev.kind != "minimum":
            continue
        for tm, ym in zip(sol.t_events[k], sol.y_events[k]):
            if t0 < tm < t_end and P.h_hd(np.asarray(ym, dtype=float))[0][ev.gap] < depth:
                dip = float(tm) if dip is None else min(dip, float(tm))
                break
    return dip
