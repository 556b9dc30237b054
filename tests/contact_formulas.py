"""The contact rule rebuilt from the reference model's basic functions, for the tests of every
event-driven engine's contact (the project's CONTACT_RULE).

At an engine's own states: the KKT system of a held set (M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the
generalised Newton impact on an active set (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻, Eq. 22-23),
solved with NumPy from M (Eq. 4), the free field (Eq. 2) and the gaps of Eq. 36 with their
gradients.  No engine computes with these; the tests compare the engines' results with them.
"""
from __future__ import annotations

import numpy as np

from mbxval.reference import model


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
