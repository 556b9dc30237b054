"""Integration with the compliant wall of exudyn-penalty, and its contact records.

The contact forces are part of Exudyn's own right-hand side (the tree's symbolic force law,
see :func:`~.build.add_penalty_contacts`), so Exudyn's DOPRI5 integrates them directly;
this loop only chooses how far each ``SolveSteps`` call may go and records the contacts.

* Away from the wall one call covers up to the scenario's step h (also DOPRI5's maximum step).
* When a point is within reach of the wall (gap < 2 (|h'| h + 10 h²): a heuristic reach for
  gap accelerations up to 10 in units of l1 α1²) or in contact, a call covers at most T/8 of
  the loading time T = (π/2) sqrt(m*/k) (m* = 1/(nᵀM⁻¹n) from Exudyn's mass matrix and
  marker Jacobian, taken when the point comes near), so no contact starts and ends inside
  one call and DOPRI5 cannot step over one.
* Each contact phase of point i becomes an :class:`Impact` record, so penalty results line
  up with the event-driven engines' impact lists: ``t`` = time of maximum penetration (the
  instant the normal velocity reverses -- where a rigid impact happens in the limit),
  ``psi`` there, ``dpsi_minus`` at first touch (gap = 0 going in), ``dpsi_plus`` at
  separation (gap = 0 going out).  Onset, maximum and separation are located by Brent's
  method on partial DOPRI5 steps to ``event_tol``.
* The ``wall_clock_limit`` is checked once per call (Status.TIME_LIMIT).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from scipy.optimize import brentq

from mbxval.reference.results import Impact, Status

from ..plumbing import Stop, WallClock
from ..protocol import RawRun

__all__ = ["run_penalty"]


class _Contact:
    """An open contact phase of one point."""

    def __init__(self, t_in, dpsi_in):
        self.t_in, self.dpsi_in = t_in, dpsi_in
        self.t_max = None
        self.psi_max = None
        self.depth = 0.0


def run_penalty(stepper, x0, t0, grid, t_end, *, engine: str, has_wall: bool, stiffness_physical: float,
                event_tol: float, wall_clock_limit: float = 3600.0, progress_every: float = 10.0) -> RawRun:
    """Integrate from (x0, t0) to t_end on the engine's :class:`TreeStepper`, samples on grid."""
    s = stepper
    s.reset_stats()
    s.set_state(np.asarray(x0, float), float(t0))
    grid = np.asarray(grid, float)
    tiny = 1e-13 * max(1.0, abs(t_end), abs(t0))
    samples_t, samples_x = [], []
    gi = 0
    while gi < len(grid) and grid[gi] <= t0 + tiny:
        samples_t.append(float(grid[gi]))
        samples_x.append(np.asarray(x0, float))
        gi += 1
    h = s.h
    open_ = [None, None, None]
    impacts = []
    max_depth = 0.0
    evaluations = 0
    t = float(t0)
    start = last = time.perf_counter()

    def after(snap, t_a, ds, what):
        nonlocal evaluations
        evaluations += 1
        s.restore(snap)
        if ds > 0.0:
            s.advance(t_a + ds)
        return s.gap_values() if what == "g" else s.gap_rates()

    def locate(snap, t_a, i, a, b, what):
        f = lambda ds: float(after(snap, t_a, ds, what)[i])  # noqa: E731
        return brentq(f, a, b, xtol=event_tol, rtol=4 * np.finfo(float).eps, maxiter=200)

    g = gd = None
    if has_wall:
        g, gd = s.gap_values(), s.gap_rates()
    t_load = [None, None, None]  # loading time of each point while it is near the wall
    last_call = math.nan  # the length of the last SolveSteps call (the clock's message)
    clock = WallClock(engine, wall_clock_limit, lambda: f"{clock.recent()} contacts in the last second, "
                                                        f"last call {last_call:.3g} (lattice step h = {h:.4g})")
    while t < t_end - tiny:
        try:
            clock.check(t, t_end)
        except Stop as stop:
            return RawRun(t=np.array(samples_t), x=np.array(samples_x).reshape(-1, 6), t_final=t,
                          x_final=s.state(), impacts=impacts, status=stop.status, message=stop.message,
                          stats={"contacts": len(impacts), "max_penetration": max_depth})
        t_next = min(t_end, grid[gi] if gi < len(grid) else t_end)
        if has_wall:
            dt = h
            for i in range(3):
                reach = 2.0 * (abs(gd[i]) * h + 10.0 * h * h)
                if open_[i] is not None or g[i] < reach:
                    if t_load[i] is None:  # m* changes little while a point stays near the wall
                        m_eff = s.effective_mass(i)
                        t_load[i] = 0.5 * math.pi * math.sqrt(m_eff / stiffness_physical) * s.a1
                    dt = min(dt, t_load[i] / 8.0)
                else:
                    t_load[i] = None
            t_next = min(t_next, t + dt)
        if t_end - t_next < tiny:
            t_next = t_end
        snap = s.snapshot()
        s.advance(t_next)
        if has_wall:
            g1, gd1 = s.gap_values(), s.gap_rates()
            if not np.isfinite(g1.sum() + gd1.sum()):
                return RawRun(t=np.array(samples_t), x=np.array(samples_x).reshape(-1, 6), t_final=t_next,
                              x_final=s.state(), impacts=impacts, status=Status.NONFINITE,
                              message=f"{engine}: non-finite state at t = {t_next:.12g}")
            max_depth = max(max_depth, float(-g1.min()))
            if np.any(g1 < 0.0) or any(c is not None for c in open_):
                end = s.snapshot()
                ds_end = t_next - t
                moved = False
                for i in range(3):
                    c = open_[i]
                    a = 0.0
                    if c is None and g1[i] < 0.0:
                        a = locate(snap, t, i, 0.0, ds_end, "g") if g[i] > 0.0 else 0.0
                        s.restore(snap)
                        if a > 0.0:
                            s.advance(t + a)
                        c = open_[i] = _Contact(t + a, s.state()[3:])
                        moved = True
                    if c is None:
                        continue
                    if c.t_max is None:
                        rate_a = float(after(snap, t, a, "r")[i]) if a > 0.0 else float(gd[i])
                        moved = moved or a > 0.0
                        if rate_a < 0.0 <= gd1[i]:
                            b = locate(snap, t, i, a, ds_end, "r")
                            after(snap, t, b, "g")
                            c.t_max, c.psi_max = t + b, s.state()[:3]
                            c.depth = float(-s.gap_values()[i])
                            moved = True
                            a = b
                    if c.t_max is not None and g1[i] >= 0.0:
                        inside = float(after(snap, t, a, "g")[i]) < 0.0
                        b = locate(snap, t, i, a, ds_end, "g") if inside else a
                        after(snap, t, b, "g")
                        moved = True
                        impacts.append(Impact(t=float(c.t_max), constraint=i + 1, psi=np.array(c.psi_max),
                                              dpsi_minus=np.array(c.dpsi_in), dpsi_plus=s.state()[3:]))
                        clock.event()
                        open_[i] = None
                if moved:
                    s.restore(end)
            g, gd = g1, gd1
        elif not np.isfinite(s.state().sum()):
            return RawRun(t=np.array(samples_t), x=np.array(samples_x).reshape(-1, 6), t_final=t_next,
                          x_final=s.state(), impacts=impacts, status=Status.NONFINITE,
                          message=f"{engine}: non-finite state at t = {t_next:.12g}")
        if gi < len(grid) and grid[gi] <= t_next + tiny:
            x1 = s.state()
            while gi < len(grid) and grid[gi] <= t_next + tiny:
                samples_t.append(float(grid[gi]))
                samples_x.append(x1)
                gi += 1
        last_call = t_next - t
        t = t_next
        now = time.perf_counter()
        if now - last > progress_every:
            last = now
            print(f"{engine}: t = {t:.6g} / {t_end:.6g}, {len(impacts)} contacts, {now - start:.0f} s",
                  file=sys.stderr, flush=True)
    stats = {"contacts": len(impacts), "open_contacts": sum(c is not None for c in open_),
             "max_penetration": max_depth, "event_evaluations": evaluations}
    stats.update(s.stats)
    return RawRun(t=np.array(samples_t), x=np.array(samples_x).reshape(-1, 6), t_final=t,
                  x_final=s.state(), impacts=impacts, stats=stats)
