"""An independent event-driven solver of the reference problem: scipy's DOP853 with terminal events.

The oracle of the compiled driver (:mod:`.flow`, ``solver.c``): the same
problem -- the free flow of Eq. 2 as a first-order system, the gaps of Eq. 36,
the generalised Newton impact map of Eq. 20-23, persistent contact -- solved by
an event loop of its own around :func:`scipy.integrate.solve_ivp` (method
DOP853, an explicit Runge-Kutta 8(5,3) with its own step control, dense output
and event location).  Nothing of the driver's algorithm is shared: no partial
steps, no Hermite grazing test, no own root finder, no projection of contact
states; only the model, the CasADi functions of
:func:`mbxval.reference.driver.compiled.functions` (``mbx_rhs``, ``mbx_gaps``,
``mbx_gapacc``, ``mbx_impact{i}``, ``mbx_contact{i}``), evaluated by CasADi's
own virtual machine (through ``Function.buffer``, no C compiler involved).

The event loop (:func:`solve`):

* free flight: ``solve_ivp`` on mbx_rhs with terminal events h_i = 0 crossed
  downwards (``direction=-1``), i = 1, 2, 3; scipy checks event signs at step
  ends only, so the minima of every gap (hdot_i = 0 crossed upwards, recorded
  as non-terminal events) are checked too: a minimum deeper than
  :func:`touch_tol` below the wall marks a dip inside one step, and the segment
  is integrated again up to that minimum, where the crossing is then seen; a gap
  that starts a segment at the wall without approaching it (just impacted,
  released, leaving at rest) is disarmed until its rate turns negative (its
  apex), so that scipy does not locate the crossing at the segment start again;
* at an event instant every touching gap (h_j <= :func:`touch_tol`, whatever
  its sign) is resolved one after the other in index order, the rates re-read
  after each action, until none acts: approaching (hdot_j < -rest) -> the
  impact map of Eq. 22-23 with restitution e (or the rattling rule), at rest
  (|hdot_j| <= rest) -> persistent contact if the free gap acceleration points
  into the wall (hddot_j < 0), else nothing; separating -> nothing;
* rattling rule: an impact with |hdot_j-| < v_stick while hddot_j < 0 enters
  persistent contact through the e = 0 map; so does a plastic impact that
  leaves the point at rest with hddot_j < 0;
* persistent contact on gap i: ``solve_ivp`` on the constrained field
  ``mbx_contact{i}`` (gap i held at zero, multiplier Λ_i) with a terminal event
  on Λ_i crossing zero downwards (release) and the gap events of the other
  points; a point released is not re-examined at the release instant; an impact
  of another point that gives the held one a normal rate ends the contact and the
  held point is resolved like any touching gap;
* a second point that would rest while one is held, or any contact with
  ``persistent_contact=False``, stops the run with Status.IMPACT_ACCUMULATION;
  more than ``max_events`` events in the run, or more than
  ``max_events_per_instant`` actions at one instant, with Status.MAX_EVENTS; a
  non-finite rate of change with Status.NONFINITE; a failure of ``solve_ivp``
  with Status.ENGINE_FAILURE.

A sample requested exactly at an event time gets the pre-event state (scipy's
dense output at the event).  It is slow (a Python loop around scipy) and
meant as a yardstick: for tests, and as the speed reference of ``mbxval bench``.
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import POINT_NAMES
from ..params import NONDIM_FIELDS, NondimParams
from ..results import ContactPhase, Impact, Result, SimulationError, Status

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


class _Problem:
    """The model's functions at one parameter vector, and the run's records."""

    def __init__(self, params: NondimParams, v_stick, persistent_contact, max_events,
                 max_events_per_instant, rtol, atol):
        from .compiled import functions
        F = functions()
        self.p = np.asarray(params.vector(), dtype=float)
        self.p_plastic = self.p.copy()
        self.p_plastic[_E_INDEX] = 0.0
        self.q1, self.omega1 = float(params.q1), float(params.omega1)
        self.has_wall = bool(params.has_wall)
        self.rhs = _Eval(F["mbx_rhs"])
        self.gaps = _Eval(F["mbx_gaps"])
        self.gapacc = _Eval(F["mbx_gapacc"])
        self.impact = [_Eval(F[f"mbx_impact{k}"]) for k in (1, 2, 3)]
        self.contact_fn = [_Eval(F[f"mbx_contact{k}"]) for k in (1, 2, 3)]
        self.v_stick, self.persistent_contact = float(v_stick), bool(persistent_contact)
        self.max_events, self.max_events_per_instant = int(max_events), int(max_events_per_instant)
        self.touch = touch_tol(rtol, atol)
        self.mode = 0               # 0 free, i = 1..3: gap i held at zero
        self.contact_t0 = math.nan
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

    def contact_field(self, i):
        fn = self.contact_fn[i]

        def f(t, x):
            out = fn(x, self.u(t), self.p)[0]
            if not math.isfinite(out.sum()):
                raise _NonFinite(t)
            return out
        return f

    def multiplier(self, i, t, x) -> float:
        return float(self.contact_fn[i](x, self.u(t), self.p)[1][0])

    # -- events ------------------------------------------------------------
    def event_functions(self, x):
        """The events of a segment starting at x.

        Terminal: every free gap crossing zero downwards; the held gap's multiplier crossing
        zero downwards (release).  A gap that starts at the wall without approaching it (just
        impacted, released, or leaving at rest) has h = 0 at the segment start, where scipy
        would locate its crossing again: it is disarmed until its rate turns negative (its
        apex, a terminal event after which the segment is restarted with it armed).
        Non-terminal: the minimum of every armed gap (its rate crossing zero upwards), for
        the check of a dip inside one step.
        """
        held = self.mode - 1
        terminal, minima = [], []
        if self.has_wall:
            h, hd = self.h_hd(x)
            rest = rest_tol(x)
            for j in range(3):
                if j == held:
                    continue
                if h[j] <= self.touch and hd[j] >= -rest:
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
        if held >= 0:
            r = lambda t, x: self.multiplier(held, t, x)  # noqa: E731
            r.terminal, r.direction, r.kind, r.gap = True, -1, "release", held
            terminal.append(r)
        return terminal + minima

    # -- actions at one instant ----------------------------------------------
    def _count(self, t, gi):
        self.events += 1
        if self.events > self.max_events:
            raise _Stop(Status.MAX_EVENTS, f"{ENGINE}: more than {self.max_events} events "
                        f"(max_events) at t = {t:.12g} on constraint {gi + 1} "
                        f"(point {POINT_NAMES[gi + 1]})")

    def _record_impact(self, t, gi, xm, xp):
        self.impacts.append(Impact(t=float(t), constraint=gi + 1, psi=xm[:3].copy(),
                                   dpsi_minus=xm[3:].copy(), dpsi_plus=xp[3:].copy()))

    def _enter_contact(self, t, gi, x, approaching: bool):
        """Persistent contact on gap gi: the e = 0 map removes the normal rate (an impact if the
        point approaches); the gap is then held by the constrained field."""
        if not self.persistent_contact or self.mode:
            why = ("persistent contact is disabled (persistent_contact=False)"
                   if not self.persistent_contact else
                   f"constraint {self.mode} is already held")
            raise _Stop(Status.IMPACT_ACCUMULATION,
                        f"{ENGINE}: impacts accumulate on constraint {gi + 1} (point "
                        f"{POINT_NAMES[gi + 1]}) at t = {t:.12g}: {why}")
        xp = self.impact[gi](x, self.p_plastic)[0]
        if approaching:
            self._record_impact(t, gi, x, xp)
        self.mode, self.contact_t0 = gi + 1, float(t)
        return xp

    def _close_contact(self, t):
        self.contacts.append(ContactPhase(t_start=self.contact_t0, t_end=float(t),
                                          constraint=self.mode))
        self.mode, self.contact_t0 = 0, math.nan

    def resolve(self, t, x, primary=-1, released=-1):
        """Act on every touching gap at (t, x), one after the other (see the module docstring)."""
        if not self.has_wall:
            return x
        for _ in range(self.max_events_per_instant):
            h, hd = self.h_hd(x)
            rest = rest_tol(x)
            if self.mode and abs(hd[self.mode - 1]) > rest:
                # an impact of another point moved the held one: it is free again, and
                # touching (resolved below like any other gap)
                self._close_contact(t)
                continue
            acted = False
            for j in range(3):
                if j == self.mode - 1 or (j == released and hd[j] >= -rest):
                    continue
                if not (j == primary or h[j] <= self.touch) or hd[j] > rest:
                    continue  # not at the wall, or leaving it
                pushes = self.gapacc(x, self.u(t), self.p)[0][j] < 0.0
                if hd[j] >= -rest:  # at rest on the wall
                    if not pushes:
                        continue
                    self._count(t, j)
                    x = self._enter_contact(t, j, x, approaching=False)
                elif pushes and -hd[j] < self.v_stick:  # the rattling rule
                    self._count(t, j)
                    x = self._enter_contact(t, j, x, approaching=True)
                else:  # Newton impact, Eq. 22-23
                    self._count(t, j)
                    xp = self.impact[j](x, self.p)[0]
                    self._record_impact(t, j, x, xp)
                    x = xp
                    _, hdp = self.h_hd(x)
                    if abs(hdp[j]) <= rest_tol(x) and self.gapacc(x, self.u(t), self.p)[0][j] < 0.0:
                        x = self._enter_contact(t, j, x, approaching=False)  # plastic: at rest
                acted = True
                break
            if not acted:
                return x
            primary = -1
        raise _Stop(Status.MAX_EVENTS, f"{ENGINE}: more than {self.max_events_per_instant} "
                    f"actions at t = {t:.12g} (max_events_per_instant)")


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
        x (k, 6) (all requested ones unless the run stopped), impacts, contact phases (one
        still open at the end ends at t_final), status and message; stats count rhs
        evaluations (``rhs_evaluations``), ``solve_ivp`` calls (``segments``), impacts and
        contact phases.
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
            fun = P.free_field if P.mode == 0 else P.contact_field(P.mode - 1)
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
                ts += te.tolist()
                xs += list(np.atleast_2d(sol.sol(te)).T.copy())
            t, x = t_new, x_new
            if sol.status == 0:
                if t < t_end:  # stopped at a gap minimum at the wall: a touch
                    x = P.resolve(t, x)
                continue
            k = next(k for k, ev in enumerate(events) if ev.terminal and len(sol.t_events[k]))
            x = np.array(sol.y_events[k][0], dtype=float)
            if events[k].kind == "apex":  # the gap is above the wall again: arm it
                continue
            if events[k].kind == "release":
                P._close_contact(t)
                x = P.resolve(t, x, released=events[k].gap)
            else:
                x = P.resolve(t, x, primary=events[k].gap)
    except _Stop as stop:
        status, message = stop.status, stop.message
    except _NonFinite as nf:
        status = Status.NONFINITE
        message = (f"{ENGINE}: the state became non-finite at t = {nf.t:.12g} "
                   f"(last finite state {x.tolist()} at t = {t:.12g})")
    contacts = list(P.contacts)
    if P.mode:
        contacts.append(ContactPhase(t_start=P.contact_t0, t_end=t, constraint=P.mode))
    rhs_evals = P.rhs.calls + sum(f.calls for f in P.contact_fn)
    return Result(engine=ENGINE, t=np.asarray(ts, float), x=np.asarray(xs, float).reshape(-1, 6),
                  impacts=tuple(P.impacts), t_final=t, x_final=np.asarray(x, float),
                  status=status, message=message, contacts=tuple(contacts),
                  stats={"impacts": len(P.impacts), "contact_phases": len(contacts),
                         "rhs_evaluations": rhs_evals, "segments": segments},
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
