"""Impact and contact-phase sequences of two runs, matched.

Impact sequences are matched per constraint index (1, 2, 3 = O2, O3, O4,
Eq. 36), monotone in time, pairs at most ``match_window`` apart, the most
matches first and then the smallest total time error (:func:`match_impacts`):
missed (reference only) and spurious (engine only) impacts, the time error per
matched impact, and the first divergence of the sequences.  Impacts slower than
``impact_speed_floor`` (|ḣ⁻| = |∇h·ψ̇⁻|, grazing or the tail of a rattling
sequence) are ill-conditioned: whether they happen at all, and when, depends
on δ like δ^(1/2); when unmatched they are counted as ``ignored`` and their
time errors are not part of the maximum.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import lengths
from mbxval.reference.results import Result

__all__ = ["impact_speeds", "ImpactMatch", "match_impacts", "contact_mismatch", "ContactMatch",
           "match_contacts"]

def impact_speeds(impacts, params) -> np.ndarray:
    """|ḣ⁻| = |∇h_i(ψ) · ψ̇⁻| of each impact (Eq. 36: ∂h_i/∂ψ_k = λ_k sin ψ_k, k <= i); shape (k,)."""
    lam = lengths(params)
    out = np.empty(len(impacts))
    for n, imp in enumerate(impacts):
        i = int(imp.constraint)
        grad = lam[:i] * np.sin(np.asarray(imp.psi, float)[:i])
        out[n] = abs(float(grad @ np.asarray(imp.dpsi_minus, float)[:i]))
    return out


@dataclass
class ImpactMatch:
    """Result of :func:`match_impacts`.

    pairs: (i_ref, i_other) index pairs into the two impact lists;
    dt: (len(pairs),) time errors t_other − t_ref; missed / spurious: indices
    of unmatched reference / other impacts (above the speed floor, before the
    stop time); ignored: unmatched impacts below the speed floor;
    first_divergence: the earliest disagreement or None.
    """

    pairs: list
    dt: np.ndarray
    missed: list
    spurious: list
    ignored: dict
    slow_pairs: list
    first_divergence: dict | None
    max_time_error: float

    @property
    def matched(self) -> int:
        return len(self.pairs)


def _monotone_match(a: np.ndarray, b: np.ndarray, window: float):
    """Best monotone matching of sorted times a, b with |a_i − b_j| <= window.

    Most matches first, then the smallest total |Δt|.  Exact dynamic
    programme on each cluster (a maximal run of events closer than the
    window: no pair can straddle a larger gap); a greedy scan for clusters
    of more than 400 events on a side (long rattling sequences).
    """
    events = sorted([(t, 0, i) for i, t in enumerate(a)] + [(t, 1, j) for j, t in enumerate(b)])
    pairs = []
    start = 0
    for k in range(1, len(events) + 1):
        if k == len(events) or events[k][0] - events[k - 1][0] > window:
            ia = [e[2] for e in events[start:k] if e[1] == 0]
            ib = [e[2] for e in events[start:k] if e[1] == 1]
            if ia and ib:
                pairs.extend(_match_cluster(a, b, ia, ib, window))
            start = k
    return sorted(pairs)


def _match_cluster(a, b, ia, ib, window):
    if len(ia) > 400 or len(ib) > 400:
        out, j = [], 0
        for i in ia:
            while j < len(ib) and b[ib[j]] < a[i] - window:
                j += 1
            if j < len(ib) and abs(b[ib[j]] - a[i]) <= window:
                out.append((i, ib[j]))
                j += 1
        return out
    n, m = len(ia), len(ib)
    # score[p][q] = (matches, -total |dt|) for prefixes ia[:p], ib[:q]
    score = [[(0, 0.0)] * (m + 1) for _ in range(n + 1)]
    move = [[0] * (m + 1) for _ in range(n + 1)]
    for p in range(1, n + 1):
        for q in range(1, m + 1):
            best, mv = score[p - 1][q], 1
            if score[p][q - 1] > best:
                best, mv = score[p][q - 1], 2
            d = abs(a[ia[p - 1]] - b[ib[q - 1]])
            if d <= window:
                s = score[p - 1][q - 1]
                cand = (s[0] + 1, s[1] - d)
                if cand > best:
                    best, mv = cand, 3
            score[p][q], move[p][q] = best, mv
    out, p, q = [], n, m
    while p > 0 and q > 0:
        mv = move[p][q]
        if mv == 3:
            out.append((ia[p - 1], ib[q - 1]))
            p, q = p - 1, q - 1
        elif mv == 1:
            p -= 1
        else:
            q -= 1
    return out


def match_impacts(ref_impacts, other_impacts, *, window: float, params,
                  speed_floor: float = 0.0, time_tol: float = math.inf,
                  t_stop: float = math.inf) -> ImpactMatch:
    """Match two impact sequences by constraint index and time (see the module docstring).

    Impacts after ``t_stop`` (the horizon) are matched -- so one just before
    it finds its partner just after -- but never counted as missed or
    spurious.  ``time_tol`` only decides the first divergence.
    """
    ref_impacts, other_impacts = list(ref_impacts), list(other_impacts)
    sa, sb = impact_speeds(ref_impacts, params), impact_speeds(other_impacts, params)
    pairs = []
    for c in (1, 2, 3):
        ia = [i for i, imp in enumerate(ref_impacts) if int(imp.constraint) == c]
        ib = [j for j, imp in enumerate(other_impacts) if int(imp.constraint) == c]
        ta = np.array([ref_impacts[i].t for i in ia])
        tb = np.array([other_impacts[j].t for j in ib])
        for p, q in _monotone_match(ta, tb, window):
            pairs.append((ia[p], ib[q]))
    pairs.sort(key=lambda pq: ref_impacts[pq[0]].t)
    matched_a = {p for p, _ in pairs}
    matched_b = {q for _, q in pairs}
    dt = np.array([other_impacts[q].t - ref_impacts[p].t for p, q in pairs])
    slow = [k for k, (p, q) in enumerate(pairs) if max(sa[p], sb[q]) < speed_floor]
    slow_set = set(slow)
    fast_dt = np.array([abs(dt[k]) for k in range(len(pairs)) if k not in slow_set
                        and ref_impacts[pairs[k][0]].t <= t_stop + 1e-12])
    missed, spurious = [], []
    ignored = {"reference": [], "engine": []}
    for i, imp in enumerate(ref_impacts):
        if i not in matched_a and imp.t <= t_stop + 1e-12:
            (missed if sa[i] >= speed_floor else ignored["reference"]).append(i)
    for j, imp in enumerate(other_impacts):
        if j not in matched_b and imp.t <= t_stop + 1e-12:
            (spurious if sb[j] >= speed_floor else ignored["engine"]).append(j)
    events = []
    for i in missed:
        events.append((ref_impacts[i].t, "missed", ref_impacts[i].constraint, i, None))
    for j in spurious:
        events.append((other_impacts[j].t, "spurious", other_impacts[j].constraint, j, None))
    for k, (p, _q) in enumerate(pairs):
        if k not in slow_set and abs(dt[k]) > time_tol and ref_impacts[p].t <= t_stop + 1e-12:
            events.append((ref_impacts[p].t, "time_error", ref_impacts[p].constraint, p, float(dt[k])))
    first = None
    if events:
        t, kind, c, idx, d = min(events, key=lambda e: e[0])
        first = {"t": float(t), "kind": kind, "constraint": int(c), "index": int(idx)}
        if d is not None:
            first["dt"] = d
    return ImpactMatch(pairs=pairs, dt=dt, missed=missed, spurious=spurious, ignored=ignored,
                       slow_pairs=slow, first_divergence=first,
                       max_time_error=float(fast_dt.max()) if fast_dt.size else 0.0)


def contact_mismatch(ref: Result, other: Result, t_stop: float) -> float:
    """Summed duration (per constraint) covered by one run's contact phases but not the other's."""
    total = 0.0
    for c in (1, 2, 3):
        phases = {id(r): [ph for ph in r.contacts if ph.constraint == c] for r in (ref, other)}
        cuts = sorted({0.0, t_stop} | {min(v, t_stop) for r in (ref, other) for ph in phases[id(r)]
                                       for v in (ph.t_start, ph.t_end)})
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            mid = 0.5 * (lo + hi)
            inside = [any(ph.t_start <= mid <= ph.t_end for ph in phases[id(r)]) for r in (ref, other)]
            if hi > lo and inside[0] != inside[1]:
                total += hi - lo
    return total


@dataclass
class ContactMatch:
    """Result of :func:`match_contacts`: contact phases paired like impacts.

    pairs: (i_ref, i_other) index pairs; dt_start, dt_end: (len(pairs),) start and end
    time errors (other - reference); missed / spurious: unmatched phases of the
    reference / the other run, before the stop time; force_error: per pair, the largest
    difference of the normal forces over the common part of the two phases, relative
    to the reference's largest force there (nan where either run has no force samples).
    """

    pairs: list
    dt_start: np.ndarray
    dt_end: np.ndarray
    missed: list
    spurious: list
    force_error: np.ndarray

    @property
    def max_time_error(self) -> float:
        if not self.pairs:
            return 0.0
        return float(max(np.abs(self.dt_start).max(), np.abs(self.dt_end).max()))

    @property
    def max_force_error(self) -> float:
        f = self.force_error[np.isfinite(self.force_error)] if self.force_error.size else self.force_error
        return float(f.max()) if f.size else math.nan

    def to_dict(self) -> dict:
        return {"matched": len(self.pairs), "missed": len(self.missed), "spurious": len(self.spurious),
                "max_time_error": self.max_time_error, "max_force_error": self.max_force_error,
                "start_errors": self.dt_start.tolist(), "end_errors": self.dt_end.tolist()}


def _force_error(a, b, window: float) -> float:
    """The difference of the wall's impulse ∫ f dt on the two phases' common interval, relative
    to the reference's: the quantity the motion feels, robust to a soft wall's chatter and to
    force jumps (another point's impact) that the two runs place ``window`` apart.  Both
    integrals are taken on the reference's sample times (the other's force interpolated
    there), so the sampling error of the quadrature cancels."""
    if len(a.force) < 2 or len(b.force) < 2:
        return math.nan
    lo, hi = max(a.t_start, b.t_start), min(a.t_end, b.t_end)
    ta, fa = np.asarray(a.force_t, float), np.asarray(a.force, float)
    tb, fb = np.asarray(b.force_t, float), np.asarray(b.force, float)
    sel = (ta >= lo) & (ta <= hi)
    jumps = np.r_[ta[1:][np.diff(ta) == 0.0], tb[1:][np.diff(tb) == 0.0]]
    if jumps.size:  # leave out both runs' jumps and their neighbourhoods, alike for both
        sel &= np.abs(ta[:, None] - jumps[None, :]).min(axis=1) > window
    if np.count_nonzero(sel) < 2:
        return math.nan
    fb = np.interp(ta[sel], tb, fb)
    ia, ib = float(np.trapezoid(fa[sel], ta[sel])), float(np.trapezoid(fb, ta[sel]))
    return abs(ib - ia) / abs(ia) if ia != 0.0 else math.nan


def match_contacts(ref_contacts, other_contacts, *, window: float,
                   t_stop: float = math.inf, event_window: float = 1e-6) -> ContactMatch:
    """Pair the contact phases of two runs per constraint by their start times (monotone, at most
    ``window`` apart, the most pairs and then the smallest total error, as for impacts).

    Forces are compared away from their jumps (an impact of another point) by more than
    ``event_window`` (the impact-time tolerance: where the two runs' jumps may differ)."""
    ref_contacts, other_contacts = list(ref_contacts), list(other_contacts)
    pairs = []
    for c in (1, 2, 3):
        ia = [i for i, ph in enumerate(ref_contacts) if int(ph.constraint) == c]
        ib = [j for j, ph in enumerate(other_contacts) if int(ph.constraint) == c]
        ta = np.array([ref_contacts[i].t_start for i in ia])
        tb = np.array([other_contacts[j].t_start for j in ib])
        pairs += [(ia[p], ib[q]) for p, q in _monotone_match(ta, tb, window)]
    pairs.sort(key=lambda pq: ref_contacts[pq[0]].t_start)
    ma, mb = {p for p, _ in pairs}, {q for _, q in pairs}
    return ContactMatch(
        pairs=pairs,
        dt_start=np.array([other_contacts[q].t_start - ref_contacts[p].t_start for p, q in pairs]),
        dt_end=np.array([other_contacts[q].t_end - ref_contacts[p].t_end for p, q in pairs]),
        missed=[i for i, ph in enumerate(ref_contacts) if i not in ma and ph.t_start <= t_stop],
        spurious=[j for j, ph in enumerate(other_contacts) if j not in mb and ph.t_start <= t_stop],
        force_error=np.array([_force_error(ref_contacts[p], other_contacts[q], event_window)
                              for p, q in pairs]))
