"""Helpers of the reference engine's tests (tests/reference/test_reference_engine.py and
test_reference_contacts.py): scenarios from parameters, gaps from the reference
model, the bounds of located events, the differences of two runs and RK4's error from its
ladder (the tolerances' derivations are in test_reference_engine.py's docstring)."""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference import model
from mbxval.reference.scenario import scenario_from_params

#: unit round-off (the round-off bounds k · EPS · scale)
EPS = float(np.finfo(float).eps)


def nd_scenario(params, x0, **run):
    return scenario_from_params(params, x0, run={"t_end": 10.0, "dt_out": 0.1, **run}, name="test")


def gaps(params, x):
    h, hd, _ = model().gaps(x, params.vector())
    return np.asarray(h).ravel(), np.asarray(hd).ravel()


def gap_roundoff(params) -> float:
    """Round-off of a gap h_i = η - Σ λ_k cos ψ_k (Eq. 36) evaluated twice (the driver's C and
    CasADi here): a few operations on terms up to η + 1 + λ2 + λ3, 16 EPS of that."""
    eta = params.eta if math.isfinite(params.eta) else 0.0
    return 16 * EPS * (eta + 1.0 + params.lambda2 + params.lambda3)


def located_bound(params, impacts, event_tol) -> float:
    """How far below the wall an event's located state may be: located to event_tol in time,
    so |h| <= |ḣ⁻| event_tol (the fastest impact's), plus the gap's round-off."""
    speed = 0.0
    if impacts:
        x = np.array([np.r_[i.psi, i.dpsi_minus] for i in impacts]).T
        hd = np.asarray(model().gaps.map(x.shape[1])(x, params.vector())[1])   # (3, n)
        rows = np.array([i.constraint - 1 for i in impacts])
        speed = float(np.abs(hd[rows, np.arange(len(impacts))]).max())
    return speed * event_tol + gap_roundoff(params)


def differences(a, b) -> dict:
    """Largest differences of two results with the same impacts and contact phases: samples,
    impact times, contact start/end times."""
    assert list(a.impact_constraints) == list(b.impact_constraints)
    assert [c.constraint for c in a.contacts] == [c.constraint for c in b.contacts]
    ends = lambda r: np.array([[c.t_start, c.t_end] for c in r.contacts]).reshape(-1, 2)  # noqa: E731
    return {"x": float(np.abs(a.x - b.x).max()),
            "impacts": float(np.abs(a.impact_times - b.impact_times).max(initial=0.0)),
            "contacts": float(np.abs(ends(a) - ends(b)).max(initial=0.0))}


#: DOPRI5 / DOP853 at rtol τ against τ/100: error(τ) <= 25/24 |run(τ) - run(τ/100)| (global
#: error ~ τ^q, q >= 0.7: test_dopri5_tolerance_proportionality, test_oracle.py)
ADAPTIVE_FACTOR = 25 / 24


#: the contraction of an RK4 ladder N -> 2N at order 3.8 (the least test_rk4_converges_with_order_4
#: accepts in the asymptotic range)
RK4_RHO = 2.0**-3.8


def rk4_error(runs) -> dict:
    """RK4's error at N from runs at N, 2N, 4N (module docstring): E1 / (1 - ρ) per quantity of
    :func:`differences`, ρ = max(E2 / E1, RK4_RHO): the ladder's measured contraction (its local
    order: 2^-4 in the asymptotic range, larger where it is not, as at the end of an impact
    accumulation), at least that of order 3.8, so that an order still falling toward 4 from
    above is covered; the geometric tail then bounds the rest of the ladder."""
    d1, d2 = differences(runs[0], runs[1]), differences(runs[1], runs[2])
    out = {}
    for k in d1:
        if d1[k] == 0.0:
            out[k] = 0.0
            continue
        rho = max(d2[k] / d1[k], RK4_RHO)
        assert rho < 0.5, f"{k}: RK4 ladder not converging ({d1[k]:.3g}, {d2[k]:.3g})"
        out[k] = d1[k] / (1.0 - rho)
    return out
