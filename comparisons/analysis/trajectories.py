"""Trajectory errors on a common grid and the predictability horizon of a chaotic pair.

* :func:`state_error`: on the common output grid, the error per sample
  e(t_k) = max_j |Δx_j(t_k)| over the six state components, angle differences
  wrapped to (-π, π] (ψ lives on a torus).  Samples lying between the two
  engines' times of one matched impact are left out (widened by
  ``impact_exclusion``): there the velocity error is the jump of Eq. 22-23 times
  an impact-time error, which the impact comparison measures.
* :func:`predictability_horizon`: two runs of a chaotic system that differ by δ0
  drift apart like δ0 exp(λ1 t) (Eq. 28), so pointwise agreement to ``state_tol``
  can only be asked for up to t_h = t_s + s ln(state_tol / δ0) / λ1, or, with the
  reference's finite-time growth curve, where that curve has risen by
  s ln(state_tol / δ0).  δ0 (:func:`initial_discrepancy`) is the largest error
  over the first periods [t0, t_s]: measured, not assumed (two correct engines
  keep injecting truncation and event-location errors, most of it at the first
  impacts); this cannot excuse a fault, since [t0, t_s] is inside the horizon.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.geometry import wrap_angle
from mbxval.reference.results import Result

__all__ = ["TrajectoryError", "state_error", "initial_discrepancy", "predictability_horizon",
           "error_growth"]

@dataclass(frozen=True)
class TrajectoryError:
    """Per-sample error on the common grid.

    t: (n,) common sample times; err: (n,) max_j |Δx_j|; psi, dpsi: (n,)
    max over angles / rates; excluded: (n,) bool, samples between two
    matched impact times (not part of the maxima).
    """

    t: np.ndarray
    err: np.ndarray
    psi: np.ndarray
    dpsi: np.ndarray
    excluded: np.ndarray

    def max_until(self, t_stop: float) -> tuple[float, float, float]:
        """(max state, max ψ, max ψ̇ error) over included samples with t <= t_stop."""
        sel = (self.t <= t_stop + 1e-12) & ~self.excluded
        if not np.any(sel):
            return 0.0, 0.0, 0.0
        return float(self.err[sel].max()), float(self.psi[sel].max()), float(self.dpsi[sel].max())


def _common_samples(ref: Result, other: Result):
    """(t, x_ref, x_other) on the reference's grid where both runs have samples."""
    if ref.t.size == 0 or other.t.size == 0:
        empty = np.zeros((0, 6))
        return np.zeros(0), empty, empty
    if ref.t.shape == other.t.shape and np.allclose(ref.t, other.t, rtol=0, atol=1e-9):
        return ref.t, ref.x, other.x
    # grids differ (an engine stopped early or wrote its own grid): use the
    # reference's samples inside the other run, the other's samples at the
    # same times (within 1e-9) -- no interpolation across possible impacts
    idx = np.searchsorted(other.t, ref.t)
    idx = np.clip(idx, 0, other.t.size - 1)
    left = np.clip(idx - 1, 0, other.t.size - 1)
    pick = np.where(np.abs(other.t[left] - ref.t) < np.abs(other.t[idx] - ref.t), left, idx)
    ok = np.abs(other.t[pick] - ref.t) <= 1e-9 * max(1.0, float(np.abs(ref.t).max()))
    return ref.t[ok], ref.x[ok], other.x[pick[ok]]


def state_error(ref: Result, other: Result, *, exclude: list[tuple[float, float]] = ()) -> TrajectoryError:
    """The error of ``other`` against ``ref`` on their common grid.

    exclude: time intervals (a, b) whose samples are left out of the maxima
    (the intervals between the two times of each matched impact).
    """
    t, xa, xb = _common_samples(ref, other)
    d = xb - xa
    d[:, :3] = wrap_angle(d[:, :3])
    d = np.abs(d)
    excluded = np.zeros(t.shape, dtype=bool)
    for a, b in exclude:
        lo, hi = min(a, b), max(a, b)
        excluded |= (t >= lo - 1e-12) & (t <= hi + 1e-12)
    return TrajectoryError(t=t, err=d.max(axis=1) if d.size else np.zeros(0),
                           psi=d[:, :3].max(axis=1) if d.size else np.zeros(0),
                           dpsi=d[:, 3:].max(axis=1) if d.size else np.zeros(0), excluded=excluded)


def initial_discrepancy(err: TrajectoryError, t0: float, t_stop: float, floor: float) -> float:
    """δ0: the largest error over (t0, t_stop] (the first periods), at least ``floor``."""
    sel = (err.t > t0) & (err.t <= t_stop + 1e-12) & ~err.excluded
    observed = float(err.err[sel].max()) if np.any(sel) else 0.0
    return max(observed, floor)


def predictability_horizon(lambda1: float | None, delta0: float, tol: float, t_start: float,
                           t_end: float, *, safety: float = 0.5, lambda_chaos: float = 1e-3,
                           growth: tuple | None = None) -> float:
    """Where δ0 amplified by the tangent flow reaches (tol/δ0)^safety δ0; capped at t_end.

    With ``growth`` = (t (k,), G (k,)), the reference's finite-time log-growth
    G(t) of the leading tangent direction (Eq. 26-28, increasing through
    impacts by Eq. 32): the first t >= t_start with G(t) − G(t_start) >=
    safety ln(tol/δ0), G interpolated linearly.  Without it, G = λ1 t:
    t_h = t_start + safety ln(tol / δ0) / λ1.  The local growth along an orbit
    can be several times λ1 for a while (near-grazing impacts), which the
    curve follows and the average does not.

    Returns t_end when λ1 is None or at most ``lambda_chaos`` (a regular run);
    t_start when δ0 >= tol already.
    """
    if lambda1 is None or not math.isfinite(lambda1) or lambda1 <= lambda_chaos:
        return float(t_end)
    if delta0 >= tol:
        return float(min(t_start, t_end))
    need = safety * math.log(tol / delta0)
    if growth is not None and len(growth[0]) >= 2:
        tg, g = (np.asarray(v, float) for v in growth)
        rise = g - np.interp(t_start, tg, g)
        after = np.nonzero((tg > t_start) & (rise >= need))[0]
        if after.size == 0:
            if tg[-1] >= t_end:
                return float(t_end)
            # beyond the curve: continue at the average rate
            return float(min(t_end, tg[-1] + (need - rise[-1]) / lambda1))
        k = after[0]
        t_prev, r_prev = max(tg[k - 1], t_start), max(rise[k - 1], 0.0)
        frac = (need - r_prev) / (rise[k] - r_prev) if rise[k] > r_prev else 1.0
        return float(min(t_end, t_prev + frac * (tg[k] - t_prev)))
    return float(min(t_end, t_start + need / lambda1))


def error_growth(err: TrajectoryError, lo: float, hi: float,
                 window: tuple[float, float] | None = None) -> dict | None:
    """The exponential growth rate of the state error while it rises from ``lo`` to ``hi``.

    The window is [t_lo, t_hi]: the first included samples where the running maximum
    of the error reaches ``lo`` and ``hi`` (or the last sample); with ``window`` =
    (t_from, t_to) it is that time window instead (where a predicted rate was derived
    over a known window, the measurement uses the same one).  The rate is the
    least-squares slope of ln e(t) over the window's samples, with its standard
    error.  Returns {"rate", "rate_stderr", "t_from", "t_to", "samples"} (rates per unit
    non-dimensional time) or None when the error never reaches ``lo`` or the window holds
    fewer than 4 samples.
    """
    sel = ~err.excluded & (err.err > 0)
    t, e = err.t[sel], err.err[sel]
    if t.size == 0:
        return None
    if window is not None:
        inside = np.nonzero((t >= window[0]) & (t <= window[1]))[0]
        if inside.size == 0:
            return None
        i0, i1 = int(inside[0]), int(inside[-1])
    else:
        peak = np.maximum.accumulate(e)
        above = np.nonzero(peak >= lo)[0]
        if above.size == 0:
            return None
        i0 = int(above[0])
        top = np.nonzero(peak >= hi)[0]
        i1 = int(top[0]) if top.size else t.size - 1
    if i1 - i0 + 1 < 4:
        return None
    tt, y = t[i0:i1 + 1], np.log(e[i0:i1 + 1])
    A = np.vstack([tt, np.ones_like(tt)]).T
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    n = tt.size
    resid = y - A @ coef
    s2 = float(resid @ resid) / max(n - 2, 1)
    var = s2 / float(((tt - tt.mean()) ** 2).sum())
    return {"rate": float(coef[0]), "rate_stderr": float(math.sqrt(var)), "t_from": float(tt[0]),
            "t_to": float(tt[-1]), "samples": int(n)}
