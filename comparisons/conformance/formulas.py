"""The contact rule rebuilt from the reference model's basic functions (the README's contact rule),
for judging any event-driven engine's contact at its own states.

At an engine's state: the KKT system of a held set (M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the
generalised Newton impact on an active set (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻, Eq. 20-23),
solved with NumPy from M (Eq. 4), the free field (Eq. 2) and the gaps of Eq. 36 with their
gradients (Eq. 34).  No engine computes with these; the conformance suite and the tests
compare the engines' results with them.
"""
from __future__ import annotations

import math

import numpy as np

from mbxval.reference import load_scenario, model

__all__ = ["EPS", "VELOCITY_TOL", "terms", "held_kkt", "newton", "energy", "phases", "newton_residuals",
           "V_PSI", "v_scenario", "impact_state"]

EPS = float(np.finfo(float).eps)
#: impact velocities against the Newton rule at the same state: one 3x3 solve and a 1x1 or 2x2
#: Delassus solve, O(100) operations on O(1) numbers, amplified by the conditioning of M and of
#: the Delassus matrix (at most ~10 at the states used): 100 × 100 × 10 EPS ≈ 2e-11 would bound it;
#: the engines' own maps are each a few such solves: 1e-11 with the margin of that estimate
VELOCITY_TOL = 1e-11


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
    """ψ̇⁺, Λ of the generalised Newton impact on ``rows`` (Eq. 20-23 on the active set)."""
    M, _, G, _, _, _ = terms(sc, x, 0.0)
    Ga = G[list(rows)]
    D = Ga @ np.linalg.solve(M, Ga.T)
    lam = np.linalg.solve(D, -(1.0 + e) * (Ga @ x[3:]))
    return x[3:] + np.linalg.solve(M, Ga.T @ lam), lam


def energy(sc, x, t):
    """(E, forcing power - damper power) at (x, t) (Eq. 6, 8)."""
    E, pf, pd = model().energy(np.asarray(x, float), t, sc.params.vector())
    return float(E), float(pf) - float(pd)


def phases(res, constraint):
    return [c for c in res.contacts if c.constraint == constraint]


def newton_residuals(sc, x, dpsi_plus, active) -> dict:
    """How far an impact ψ̇⁻ = x[3:] -> ``dpsi_plus`` on ``active`` is from the rule: the
    percussion Λ solving M Δψ̇ = G_Aᵀ Λ (least squares) and its residual, G_A ψ̇⁺ + e G_A ψ̇⁻,
    the kinetic-energy loss against ½(1 - e²) wᵀ D⁻¹ w (relative), and ψ̇⁺ against the
    NumPy rule's."""
    e = sc.params.e
    M, _, G, _, _, _ = terms(sc, x, 0.0)
    vm, vp = np.asarray(x[3:], float), np.asarray(dpsi_plus, float)
    Ga = G[list(active)]
    lam, *_ = np.linalg.lstsq(Ga.T, M @ (vp - vm), rcond=None)
    w = Ga @ vm
    loss = 0.5 * vm @ M @ vm - 0.5 * vp @ M @ vp
    rule_loss = 0.5 * (1 - e * e) * w @ np.linalg.solve(Ga @ np.linalg.solve(M, Ga.T), w)
    ref_vp, ref_lam = newton(sc, x, active, e)
    return {"percussion": lam, "percussion_residual": float(np.abs(Ga.T @ lam - M @ (vp - vm)).max()),
            "restitution_residual": float(np.abs(Ga @ vp + e * (Ga @ vm)).max()),
            "energy_loss_error": float(abs(loss - rule_loss) / max(abs(rule_loss), 1e-300)),
            "velocity_error": float(np.abs(vp - ref_vp).max()), "rule_percussion": ref_lam}


#: O2 and the tip on the wall (eta = 0.9), rods 2 and 3 an inverted V with O3 above the wall:
#: an upward percussion at O2 lifts the tip (the Delassus off-diagonal is positive)
V_PSI = np.array([-math.acos(0.9), math.pi - 1.25, 1.25])


def v_scenario():
    base = load_scenario("two-point-contact")
    nd = base.params.replace(eta=0.9)
    return load_scenario({"name": "inverted-v", "nondimensional": nd.as_dict(),
                          "initial": {"psi": [math.pi] * 3, "dpsi": [0.0, 0.0, 0.0]},
                          "run": {"t_end": 1e-3, "dt_out": 1e-3}})


def impact_state(sc, psi, rates, moving) -> np.ndarray:
    """A state at ``psi`` (the gaps of ``moving`` at 0) with normal rates ``rates`` on
    constraints ``moving`` (0-based): ψ̇ on the first joints those normals involve, 0 on the rest."""
    x = np.r_[psi, 0.0, 0.0, 0.0]
    _, _, G, _, _, _ = terms(sc, x, 0.0)
    free = [j for j in range(3) if np.any(np.abs(G[moving, j]) > 1e-9)][:len(moving)]
    dpsi = np.zeros(3)
    dpsi[free] = np.linalg.solve(G[np.ix_(moving, free)], rates)
    return np.r_[psi, dpsi]
