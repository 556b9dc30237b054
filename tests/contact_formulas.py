"""The contact rule rebuilt from the reference model's basic functions, for the tests of every
event-driven engine's contact (the project's CONTACT_RULE).

At an engine's own states: the KKT system of a held set (M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the
generalised Newton impact on an active set (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻, Eq. 22-23),
solved with NumPy from M (Eq. 4), the free field (Eq. 2) and the gaps of Eq. 36 with their
gradients.  No engine computes with these; the tests compare the engines' results with them.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mbxval.reference import load_scenario, model

#: impact velocities against the Newton rule at the same state: one linear solve each
VELOCITY_TOL = 1e-12


def terms(sc, x, t):
    """M, r = M ψ̈_free, G (rows ∇h_i), Ġψ̇ (curvature), h, ḣ from the reference model."""
    m, p = model(), sc.params.vector()
    x = np.asarray(x, float)
    M = np.array(m.mass_matrix(x, p))
    acc = np.array(m.rhs(x, t, p)).ravel()[3:]
    h, hd, G = (np.array(a) for a in m.gaps(x, p))
    curv = np.array(m.gap_acceleration(x, t, p)).ravel() - G @ acc
    return M, M @ acc, G, curv, h.ravel(), hd.ravel()


def held_kkt(sc, x, t, rows):
    """ψ̈, λ (rows) and ḧ (all three) with ``rows`` held, by a KKT solve."""
    M, r, G, curv, _, _ = terms(sc, x, t)
    rows = list(rows)
    n = len(rows)
    K = np.zeros((3 + n, 3 + n))
    K[:3, :3], K[:3, 3:], K[3:, :3] = M, -G[rows].T, G[rows]
    sol = np.linalg.solve(K, np.r_[r, -curv[rows]])
    acc, lam = sol[:3], sol[3:]
    return acc, lam, G @ acc + curv


def newton(sc, x, rows, e):
    """ψ̇⁺, Λ of the generalised Newton impact on ``rows``."""
    M, _, G, _, _, _ = terms(sc, x, 0.0)
    Ga = G[list(rows)]
    D = Ga @ np.linalg.solve(M, Ga.T)
    lam = np.linalg.solve(D, -(1.0 + e) * (Ga @ x[3:]))
    return x[3:] + np.linalg.solve(M, Ga.T @ lam), lam


def energy(sc, x, t):
    E, pf, pd = model().energy(np.asarray(x, float), t, sc.params.vector())
    return float(E), float(pf) - float(pd)


def phases(res, constraint):
    return [c for c in res.contacts if c.constraint == constraint]


def check_newton(sc, x, imps, active, *, tol=VELOCITY_TOL, dpsi_minus_tol=0.0):
    """One impact record per point of A at t = 0, Λ_A >= 0 (from M Δψ̇ = G_Aᵀ Λ),
    G_A ψ̇⁺ = -e G_A ψ̇⁻ and the kinetic energy loss ½(1 - e²) wᵀ D⁻¹ w, w = G_A ψ̇⁻;
    velocities to ``tol`` (the loss to its relative round-off, or to twice ``tol`` of the larger
    kinetic energy: each velocity to ``tol``); the records' ψ̇⁻ is the state's to
    ``dpsi_minus_tol`` (0: exactly)."""
    e = sc.params.e
    assert sorted(i.constraint - 1 for i in imps) == sorted(active)
    for i in imps:
        np.testing.assert_array_equal(i.dpsi_plus, imps[0].dpsi_plus)
        np.testing.assert_allclose(i.dpsi_minus, x[3:], rtol=0, atol=dpsi_minus_tol)
    M, _, G, _, _, _ = terms(sc, x, 0.0)
    vm, vp = x[3:], imps[0].dpsi_plus
    Ga = G[list(active)]
    lam, *_ = np.linalg.lstsq(Ga.T, M @ (vp - vm), rcond=None)
    np.testing.assert_allclose(Ga.T @ lam, M @ (vp - vm), rtol=0, atol=tol * max(1.0, np.abs(M).max()))
    assert np.all(lam > 0)
    np.testing.assert_allclose(Ga @ vp, -e * (Ga @ vm), rtol=0, atol=tol * max(1.0, np.abs(Ga).max()))
    w = Ga @ vm
    loss = 0.5 * vm @ M @ vm - 0.5 * vp @ M @ vp
    assert loss == pytest.approx(0.5 * (1 - e * e) * w @ np.linalg.solve(
        Ga @ np.linalg.solve(M, Ga.T), w), rel=1e-12, abs=2 * tol * (0.5 * vm @ M @ vm))
    ref_vp, ref_lam = newton(sc, x, active, e)
    np.testing.assert_allclose(vp, ref_vp, rtol=0, atol=tol)
    np.testing.assert_allclose(lam, ref_lam, rtol=1e-9)
    return G @ vp


#: O2 and the tip on the wall (eta = 0.9), rods 2 and 3 an inverted V with O3 above the wall:
#: an upward percussion at O2 lifts the tip (the Delassus off-diagonal is positive)
V_PSI = np.array([-math.acos(0.9), math.pi - 1.25, 1.25])


def v_scenario():
    base = load_scenario("two-point-contact")
    nd = base.params.replace(eta=0.9)
    return load_scenario({"name": "inverted-v", "nondimensional": nd.as_dict(),
                          "initial": {"psi": [math.pi] * 3, "dpsi": [0.0, 0.0, 0.0]},
                          "run": {"t_end": 1e-3, "dt_out": 1e-3}})
