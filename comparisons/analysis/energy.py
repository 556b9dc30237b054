"""The energy balance of one run, from the engine's own output (no reference).

E(t) − E(t0) − (W_forcing(t) − W_dampers(t) − L(t)), L the energy the impacts took, is zero
along an exact trajectory; on an engine's run it is what its integration adds or loses in flight.

* E = ½ ψ̇ᵀ M ψ̇ − (cos ψ1 + μ2 cos ψ2 + μ3 cos ψ3) (:func:`mbxval.reference.geometry.energy`,
  Eq. 4 and 7 with erratum E2);
* its rate in flight is P = F·ψ̇ − ψ̇ᵀ C ψ̇ (:func:`_powers`; Eq. 8 forcing q1 cos(ω1 t) on rod 1,
  Eq. 6 dampers: ψ̇ᵀ C ψ̇ = c1 ψ̇1² + c2 (ψ̇2 − ψ̇1)² + c3 (ψ̇3 − ψ̇2)²); B's terms (Eq. 5) are
  gyroscopic and do no work, and a held point's wall force does none either (λ ḣ = 0);
* the run is cut into flight pieces at the impact records (a group of records at one instant,
  a simultaneous impact, is one cut; the piece ends at the records' state before and the next
  begins at the state after, so the impacts' own jumps, L, are excluded here: what the impact
  law loses is judged in :mod:`.audit` against the Newton rule); on a compliant wall the
  samples inside the wall (a gap < 0: the contact's spring energy is in no record) are left
  out too and the pieces cut there;
* inside a piece ∫ P dt is the integral of the interpolating spline of the highest odd degree
  <= 5 through the samples (:func:`_cumulative`), split where a contact phase starts or ends
  (the acceleration jumps there); its error is the quadrature's, O(Δt⁶) for samples Δt apart,
  far below an integrator's at samples as dense as its steps.

:func:`energy_balance` gives the residual as a series over the run (its largest magnitude is
the audit's ``balance_residual_max`` and the work-precision study's ``energy`` metric).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import energy, gaps

__all__ = ["Balance", "energy_balance", "impact_groups"]

_NAN = math.nan
#: two samples or events closer than this are one instant (non-dimensional time)
TINY = 1e-9


def _powers(params, t, x) -> tuple[np.ndarray, np.ndarray]:
    """(F·ψ̇, ψ̇ᵀ C ψ̇) (Eq. 8, Eq. 6): the power of the forcing and the dampers' dissipation;
    x (n, 6) -> two (n,)."""
    w = x[:, 3:]
    c1, c2, c3 = params.c1, params.c2, params.c3
    damp = c1 * w[:, 0] ** 2 + c2 * (w[:, 1] - w[:, 0]) ** 2 + c3 * (w[:, 2] - w[:, 1]) ** 2
    return params.q1 * np.cos(params.omega1 * np.asarray(t, float)) * w[:, 0], damp


def _power(params, t, x) -> np.ndarray:
    """P = F·ψ̇ − ψ̇ᵀ C ψ̇ (Eq. 6, 8): the power of the forcing and the dampers; x (n, 6) -> (n,)."""
    forcing, damp = _powers(params, t, x)
    return forcing - damp


def _cumulative(t, y, a: float, b: float) -> tuple[np.ndarray, float]:
    """(∫_a^{t_k} y dt at each sample t_k, ∫_a^b y dt) from samples (t, y) in [a, b]: the
    interpolating spline of the highest odd degree <= 5 the points allow, extrapolated to a
    and b where the samples stop short."""
    from scipy.interpolate import make_interp_spline
    t, y = np.asarray(t, float), np.asarray(y, float)
    if len(t) == 0 or b <= a:
        return np.zeros(len(t)), 0.0
    # an engine may report one instant twice (a sample at an event and on the grid): the
    # spline takes each instant once, every sample gets the integral at its instant
    knots, first = np.unique(t, return_index=True)
    if len(knots) == 1:
        return np.full(len(t), float(y[0]) * (t[0] - a)), float(y[0]) * (b - a)
    k = min(5, len(knots) - 1)
    k -= 1 - k % 2
    anti = make_interp_spline(knots, y[first], k=k).antiderivative()
    base = float(anti(a, extrapolate=True))
    return np.asarray(anti(t, extrapolate=True), float) - base, float(anti(b, extrapolate=True)) - base


def impact_groups(impacts, t0: float = -math.inf, t_end: float = math.inf) -> list[list]:
    """The impact records in (t0, t_end) grouped by instant: records within :data:`TINY` of each
    other are one impact (the generalised rule's simultaneous impact: one record per point of
    its active set, all with the same velocities)."""
    groups: list[list] = []
    for imp in sorted((i for i in impacts if t0 < i.t < t_end), key=lambda i: i.t):
        if groups and imp.t - groups[-1][0].t <= TINY:
            groups[-1].append(imp)
        else:
            groups.append([imp])
    return groups


@dataclass(frozen=True)
class Balance:
    """The energy balance of a run (non-dimensional: energies in units of M1, Eq. 9-13).

    t, residual: the series r(t) = Σ over the flight pieces up to t of [E(end) − E(start) −
    ∫ P dt], at the pieces' samples; forcing_work, damper_dissipation: ∫ F·ψ̇ dt and
    ∫ ψ̇ᵀ C ψ̇ dt over the pieces; impact_loss: Σ of E before − E after over the impact
    groups (their jumps, which r excludes).
    """

    t: np.ndarray
    residual: np.ndarray
    forcing_work: float
    damper_dissipation: float
    impact_loss: float

    @property
    def max(self) -> float:
        return float(np.abs(self.residual).max()) if self.residual.size else _NAN

    @property
    def final(self) -> float:
        return float(self.residual[-1]) if self.residual.size else _NAN


def _pieces(params, t, x, groups, compliant: bool):
    """Flight pieces: lists of (t, x) from the samples, cut at the impact groups (with the
    records' states before and after on a rigid wall) and, on a compliant wall, at samples
    inside the wall (which are left out)."""
    inside = np.zeros(len(t), bool)
    if compliant and params.has_wall and len(t):
        inside = gaps(params, x).min(axis=-1) < 0.0
    pieces, cur = [], []
    gi = 0
    for k in range(len(t)):
        while gi < len(groups) and groups[gi][0].t < t[k] - TINY:
            g = groups[gi][0]
            if not compliant:
                cur.append((g.t, np.r_[g.psi, g.dpsi_minus]))
            pieces.append(cur)
            cur = [] if compliant else [(g.t, np.r_[g.psi, g.dpsi_plus])]
            gi += 1
        if gi < len(groups) and abs(groups[gi][0].t - t[k]) <= TINY and not compliant:
            continue  # a sample at an impact instant: the records' states stand for it
        if inside[k]:
            pieces.append(cur)
            cur = []
            continue
        cur.append((t[k], x[k]))
    pieces.append(cur)
    return [p for p in pieces if len(p) >= 2]


def energy_balance(params, res, t0: float, t_end: float, *, compliant: bool = False,
                   kinks=None) -> Balance:
    """The balance of ``res`` over [t0, t_end] (see the module docstring).

    compliant: the wall is compliant (samples inside it are left out); kinks: times where the
    acceleration jumps (default: the contact phases' starts and ends).
    """
    sel = (res.t >= t0 - TINY) & (res.t <= t_end + TINY)
    t, x = res.t[sel], res.x[sel]
    groups = impact_groups(res.impacts, t0, t_end)
    if kinks is None:
        kinks = [v for ph in res.contacts for v in (ph.t_start, ph.t_end)]
    kinks = sorted(v for v in kinks if t0 < v < t_end)
    ts_all, r_all = [], []
    r0, forcing, damping = 0.0, 0.0, 0.0
    for piece in _pieces(params, t, x, groups, compliant):
        ts = np.array([p[0] for p in piece])
        xs = np.array([p[1] for p in piece])
        pf, pd = _powers(params, ts, xs)
        lo_hi = [ts[0]] + [v for v in kinks if ts[0] + TINY < v < ts[-1] - TINY] + [ts[-1]]
        work = np.zeros(len(ts))
        done = np.zeros(len(ts), bool)
        acc_f = acc_d = 0.0
        for lo, hi in zip(lo_hi[:-1], lo_hi[1:]):
            part = (ts >= lo - TINY) & (ts <= hi + TINY)
            cf, wf = _cumulative(ts[part], pf[part], lo, hi)
            cd, wd = _cumulative(ts[part], pd[part], lo, hi)
            new = part & ~done
            work[new] = (acc_f + cf - acc_d - cd)[new[part]]
            done |= part
            acc_f, acc_d = acc_f + wf, acc_d + wd
        e = energy(params, xs)
        ts_all.append(ts)
        r_all.append(r0 + (e - e[0]) - work)
        r0 = float(r_all[-1][-1])
        forcing, damping = forcing + acc_f, damping + acc_d
    loss = 0.0
    for g in groups:
        e = energy(params, np.array([np.r_[g[0].psi, g[0].dpsi_minus], np.r_[g[0].psi, g[0].dpsi_plus]]))
        loss += float(e[0] - e[1])
    cat = (lambda a: np.concatenate(a) if a else np.zeros(0))
    return Balance(t=cat(ts_all), residual=cat(r_all), forcing_work=forcing, damper_dissipation=damping,
                   impact_loss=loss)
