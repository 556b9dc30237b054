"""The contact rule rebuilt from the reference model's basic functions, for the tests of every
event-driven engine's contact (the project's CONTACT_RULE).

At an engine's own states: the KKT system of a held set (M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the
generalised Newton impact on an active set (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻, Eq. 22-23),
solved with NumPy from M (Eq. 4), the free field (Eq. 2) and the gaps of Eq. 36 with their
gradients.  No engine computes with these; the tests compare the engines' results with them.
"""
from __future__ import annotations

import numpy as np
import pytest

# the rule's formulas are the conformance suite's (written once); the tests add their checks
from mbxval.comparisons.conformance.formulas import V_PSI, energy, held_kkt, newton, phases, terms, v_scenario

__all__ = ["VELOCITY_TOL", "terms", "held_kkt", "newton", "energy", "phases", "check_newton", "V_PSI",
           "v_scenario"]

#: impact velocities against the Newton rule at the same state: one linear solve each
VELOCITY_TOL = 1e-12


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
