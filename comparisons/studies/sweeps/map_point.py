"""One point of a parameter map: the attractor from a start state, stopped early on the neighbour's.

The rules are a basin cell's (:func:`~mbxval.comparisons.studies.sweeps.basins.basin_cell`,
:mod:`..sections.classify`): every ``chunk`` periods from ``min_periods`` on, a period found
twice in a row (:func:`~mbxval.comparisons.studies.sections.classify.detect_period`) stops
the run as periodic; from ``settle_periods`` on, a tail that shows no sign of converging
(:func:`~mbxval.comparisons.studies.sections.classify.settled_nonperiodic`) stops it as
non-periodic; ``max_periods`` stops it anyway.  What differs from a basin cell is how the
attractor of the row neighbour (one parameter step away) is recognised:

* a periodic neighbour by the bifurcation sweep's test
  (:func:`~mbxval.comparisons.studies.sections.sections.run_section` with a reference): the
  tail's own period detection finds the neighbour's period, with a cycle within
  ``recognition.radius`` of the neighbour's and the same impacts per cycle -- a test that a
  torus grown out of the neighbour's orbit past a Neimark-Sacker point (Fig. 4c, q1 <
  0.78826) does not pass, though its section stays near the orbit for hundreds of periods;
  an extrapolated cycle counts once two looks in a row agree, a converged one at once;
* a non-periodic neighbour by the basins' recurrence
  (:class:`~mbxval.comparisons.studies.sections.recurrence.Recogniser`): ``consecutive``
  section points in a row near the net of the neighbour's section points, impacting as it
  does.  That net comes from the last point of the row classified by its own rules, for at
  most ``refresh`` points (then a point runs by its own rules and makes a new one), so a
  periodic window inside a chaotic region is seen where a point runs by its own rules.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import gaps

from .._records import states
from ..sections.classify import confirm_period, settled_nonperiodic
from ..sections.recurrence import KnownAttractor, Recogniser, point_net
from ..sections.sections import Settling, event_times, make_study_engine

__all__ = ["classify_point"]


def classify_point(sc, x0, *, engine: str, options: dict, cell, known: KnownAttractor | None
                   ) -> dict:
    """The attractor of scenario ``sc`` from ``x0`` (forcing periods, t0 = 0), as ``cell``
    (:class:`~mbxval.comparisons.studies.sweeps.basins.BasinSettings`) says, ``known``: the
    neighbour's attractor (None: own rules only).  Returns ``{"status", "kind", "period",
    "impacts_per_period", "how", "periods_run", "message", "x_final", "attractor"}`` --
    attractor: what the next point may recognise (a :class:`KnownAttractor` or None)."""
    x0 = np.asarray(x0, float)
    out = {"status": "ok", "kind": "non-periodic", "period": None, "impacts_per_period": 0.0,
           "how": "", "periods_run": 0, "message": "", "x_final": None, "attractor": None}
    if sc.params.has_wall and np.any(gaps(sc.params, x0) < 0):
        return {**out, "status": "infeasible", "kind": "infeasible"}
    s, r = cell.classify, cell.recognition
    T = sc.period
    eng = make_study_engine(engine, sc, options)
    flow = eng.flow(x0, 0.0)
    chunk, max_p, min_p, settle = cell.chunk, cell.max_periods, cell.min_periods, cell.settle_periods
    window = cell.window
    use = cell.recurrence and known is not None
    watch = Settling(known, r, s, T) if use and known.periodic else None
    rec = Recogniser([known], r) if use and not known.periodic else None
    if watch is not None:
        watch.add(x0, ())
    sec, impact_t = [x0], []
    tail_len = max(window, s.window, s.fit_points * s.max_period) + s.max_period + 1
    x, k, prev, looked = x0, 0, None, False

    def rate(w):
        return sum(1 for t in impact_t if t > (k - w) * T) / w

    def done(**kw):
        return {**out, "periods_run": k, "x_final": tuple(x.tolist()), **kw}

    while k < max_p:
        nxt = min(chunk * (k // chunk + 1), max_p)
        if watch is not None:
            nxt = min(nxt, k + r.span)
        if rec is not None:
            nxt = min(nxt, k + rec.wanted())
        k0, m = k, nxt - k
        try:
            res = flow.advance(nxt * T, t_out=T * np.arange(k + 1, nxt + 1))
        except Exception as exc:  # noqa: BLE001 - an engine error ends nothing but this point
            return {**out, "status": "failed", "kind": "failed", "periods_run": k,
                    "message": f"{type(exc).__name__}: {exc}"}
        if not res.status.ok:
            return {**out, "status": "failed", "kind": "failed", "periods_run": k,
                    "message": res.message or res.status.message}
        ev = event_times(res)
        sec.extend(res.x)
        impact_t.extend(ev)
        x, k = np.asarray(res.x[-1], float), nxt
        del sec[:-tail_len]
        if watch is not None:
            watch.add(res.x, ev)
            got = watch.settled(converged_only=True)
            again = watch.settled() if got is None else got
            if got is None and again is not None and not looked:
                looked = True  # an extrapolated cycle: once more, a span later
            elif again is not None:
                tail, n_imp = again
                p = int(known.period)
                ipp = n_imp / (len(tail) - 1)
                return done(kind="periodic", period=p, impacts_per_period=ipp, how="recurrence",
                            attractor=KnownAttractor("periodic", states(tail[-p:]), ipp, p,
                                                     known.residual))
            else:
                looked = False
        if rec is not None:
            per = [0] * m
            for t in ev:
                per[min(max(math.ceil(t / T) - k0 - 1, 0), m - 1)] += 1
            if any(rec.feed(xi, int(per[i])) is not None for i, xi in enumerate(res.x)):
                return done(impacts_per_period=known.impacts_per_period, how="recurrence",
                            attractor=known)
        if k < min_p or (k % chunk and k < max_p):
            continue
        tail = np.array(sec)
        prev, confirmed, (p, how, resid, cyc) = confirm_period(tail, prev, s)
        if confirmed:
            ipp = rate(max(s.repeats, 1) * p)
            return done(kind="periodic", period=p, impacts_per_period=ipp, how=how,
                        attractor=KnownAttractor("periodic", states(cyc), ipp, p, resid))
        if p is None and k >= settle and k >= window and settled_nonperiodic(tail, s):
            break
    w = min(window, k)
    net = point_net(np.array(sec[-w:]), r.radius / 2, r.net_points)
    ipp = rate(w)
    return done(impacts_per_period=ipp, attractor=KnownAttractor("non-periodic", states(net), ipp))
