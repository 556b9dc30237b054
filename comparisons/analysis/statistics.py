"""Attractor statistics of two runs beyond their predictability horizon.

The stroboscopic Poincaré section at the forcing phase of t0 (the section of
the paper's Figs. 5c, 7b/c), compared coordinate by coordinate with the
two-sample Kolmogorov-Smirnov test; the impact rate with the exact conditional
(binomial) test for two Poisson counts; the mean energy with Welch's t-test on
batch means (the batches absorb the autocorrelation).  The eight tests form one
family at level ``alpha`` (Bonferroni: each at alpha / 8), so a correct engine
fails with probability at most ``alpha``.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference.geometry import energy, wrap_angle
from mbxval.reference.results import Result

from .impacts import impact_speeds
from .tolerances import Tolerances

__all__ = ["STAT_TESTS", "poincare_section", "compare_statistics"]

#: the tests of :func:`compare_statistics` (one family, Bonferroni-corrected)
STAT_TESTS = ("ks_psi1", "ks_psi2", "ks_psi3", "ks_dpsi1", "ks_dpsi2", "ks_dpsi3",
              "impact_rate", "mean_energy")

def poincare_section(result: Result, t0: float, period: float, t_from: float, t_to: float) -> np.ndarray:
    """States at t_k = t0 + k·period in [t_from, t_to]; shape (k, 6), angles wrapped.

    Interpolated between output samples (cubic Hermite for ψ with ψ̇ as slope,
    linear for ψ̇); a section time whose bracketing samples enclose an impact
    or a contact phase boundary is skipped (the state is not smooth there).
    """
    t, x = result.t, result.x
    if t.size < 2:
        return np.zeros((0, 6))
    k0 = math.ceil((max(t_from, t[0]) - t0) / period - 1e-9)
    k1 = math.floor((min(t_to, t[-1]) - t0) / period + 1e-9)
    if k1 < k0:
        return np.zeros((0, 6))
    ts = t0 + period * np.arange(k0, k1 + 1)
    jumps = np.sort(np.r_[result.impact_times,
                          [v for ph in result.contacts for v in (ph.t_start, ph.t_end)]])
    j = np.clip(np.searchsorted(t, ts, side="right"), 1, t.size - 1)
    lo, hi = t[j - 1], t[j]
    exact = np.isclose(ts, lo, rtol=0, atol=1e-12)
    n_jumps = np.searchsorted(jumps, hi, side="left") - np.searchsorted(jumps, lo, side="right")
    keep = exact | (n_jumps == 0)
    ts, j, lo, hi, exact = ts[keep], j[keep], lo[keep], hi[keep], exact[keep]
    xa, xb = x[j - 1], x[j]
    h = (hi - lo)[:, None]
    s = ((ts - lo) / (hi - lo))[:, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    psi = h00 * xa[:, :3] + h10 * h * xa[:, 3:] + h01 * xb[:, :3] + h11 * h * xb[:, 3:]
    dpsi = (1 - s) * xa[:, 3:] + s * xb[:, 3:]
    out = np.hstack([psi, dpsi])
    out[exact] = xa[exact]
    out[:, :3] = wrap_angle(out[:, :3])
    return out


def compare_statistics(ref: Result, other: Result, params, *, t0: float, period: float,
                       t_from: float, t_to: float, tol: Tolerances) -> dict:
    """The attractor tests on [t_from, t_to] (see the module docstring).

    Returns a dict with ``evaluated`` (False and a ``reason`` when a run has
    fewer than ``min_section_points`` section points there), per-test
    statistics and p-values, ``alpha_per_test`` and ``passed``.
    """
    from scipy import stats

    out = {"t_from": float(t_from), "t_to": float(t_to), "alpha": tol.alpha,
           "alpha_per_test": tol.alpha / len(STAT_TESTS), "tests": {}}
    sa = poincare_section(ref, t0, period, t_from, t_to)
    sb = poincare_section(other, t0, period, t_from, t_to)
    out["section_points"] = [int(len(sa)), int(len(sb))]
    if min(len(sa), len(sb)) < tol.min_section_points:
        out.update(evaluated=False, passed=True,
                   reason=f"fewer than {tol.min_section_points} Poincaré points beyond the horizon "
                          f"({len(sa)} reference, {len(sb)} engine): statistics not evaluated")
        return out
    out["evaluated"] = True
    level = out["alpha_per_test"]
    for j, name in enumerate(STAT_TESTS[:6]):
        res = stats.ks_2samp(sa[:, j], sb[:, j])
        out["tests"][name] = {"test": "two-sample Kolmogorov-Smirnov", "statistic": float(res.statistic),
                              "p": float(res.pvalue), "passed": bool(res.pvalue >= level)}
    speeds = (impact_speeds(ref.impacts, params), impact_speeds(other.impacts, params))
    counts = [int(np.sum((r.impact_times > t_from) & (r.impact_times <= t_to) & (s >= tol.impact_speed_floor)))
              if len(r.impacts) else 0 for r, s in zip((ref, other), speeds)]
    span = t_to - t_from
    if sum(counts) == 0:
        p_rate = 1.0
    else:
        p_rate = float(stats.binomtest(counts[0], sum(counts), 0.5).pvalue)
    out["tests"]["impact_rate"] = {"test": "exact conditional test of two Poisson rates",
                                   "rates": [c / span for c in counts], "counts": counts,
                                   "p": p_rate, "passed": bool(p_rate >= level)}
    means, p_e = [], 1.0
    batches = []
    for r in (ref, other):
        sel = (r.t >= t_from) & (r.t <= t_to)
        e = energy(params, r.x[sel])
        means.append(float(e.mean()) if e.size else float("nan"))
        nb = tol.energy_batches
        batches.append(np.array([b.mean() for b in np.array_split(e, nb) if b.size]) if e.size >= nb else e)
    if min(len(b) for b in batches) >= 2:
        if np.allclose(batches[0], batches[1], rtol=0, atol=1e-15):
            p_e = 1.0
        else:
            p_e = float(stats.ttest_ind(batches[0], batches[1], equal_var=False).pvalue)
            p_e = 1.0 if math.isnan(p_e) else p_e
    out["tests"]["mean_energy"] = {"test": f"Welch t-test on {tol.energy_batches} batch means",
                                   "means": means, "p": p_e, "passed": bool(p_e >= level)}
    out["passed"] = all(v["passed"] for v in out["tests"].values())
    return out
