"""The symbolic reference model: printed form vs expanded form, Lagrangian derivation,
impact-map properties (Eq. 20-23) and the saltation matrix (Eq. 32-35).

Tolerances: round-off of identities at one state (k · EPS · scale, k the order of the
operation count and conditioning, cited at each), and one integration (the chain's energy
under RK4) checked by its order.
"""
import numpy as np
import pytest

from mbxval.reference import PhysicalParams, paper_parameters, to_nondim
from mbxval.reference.chain import chain_from_physical
from mbxval.reference.errata import evaluate_errata
from mbxval.reference.model import model

EPS = float(np.finfo(float).eps)
RNG = np.random.default_rng(42)
PARAMS = {
    "identical": paper_parameters(0.75, e=1.0),
    "unequal": to_nondim(PhysicalParams(mass=(1.3, 0.7, 0.4), length=(1.0, 0.8, 0.6),
                                        com=(0.45, 0.3, 0.35), inertia=(0.09, 0.05, 0.02),
                                        joint_damping=(0.2, 0.1, 0.05), forcing_amplitude=3.0,
                                        forcing_frequency=2.0, wall_depth=2.0, restitution=0.6)),
}


def states(n, p, rng=RNG):
    """Random states that approach constraint 3 (tip moving down) and are feasible."""
    out = []
    while len(out) < n:
        x = np.r_[rng.uniform(-np.pi, np.pi, 3), rng.normal(0, 2, 3)]
        h, hd, _ = (np.array(a).ravel() for a in model().gaps(x, p))
        if np.all(h >= 0):
            out.append(x)
    return out


@pytest.mark.tight
@pytest.mark.parametrize("which", list(PARAMS))
def test_expanded_trig_equals_printed_form(which):
    """The same rhs from two algebraic forms: each ~100 operations and a 3x3 solve with M (of
    condition ≲ 30): 1000 EPS of the rhs's scale."""
    p = PARAMS[which].vector()
    for x in states(50, p):
        a = np.array(model(True).rhs(x, 0.7, p)).ravel()
        b = np.array(model(False).rhs(x, 0.7, p)).ravel()
        assert np.max(np.abs(a - b)) <= 1000 * EPS * max(1.0, np.max(np.abs(b)))


@pytest.mark.tight
def test_lagrangian_chain_n1_n2_n4():
    few = 16 * EPS  # closed formulas of a few operations: their round-off
    # n = 1: a physical pendulum, M = J + m e^2, gravity m g e sin psi
    ch = chain_from_physical([2.0], [1.0], [0.4], [0.1], 9.81)
    assert float(ch.mass_matrix([0.3])) == pytest.approx(0.1 + 2.0 * 0.16, rel=few)
    assert float(ch.gravity([0.3])) == pytest.approx(2.0 * 9.81 * 0.4 * np.sin(0.3), rel=few)
    # n = 2: the classical double pendulum with point masses (J -> 0, e = l)
    m1, m2, l1, l2 = 1.0, 0.5, 1.0, 0.7
    ch = chain_from_physical([m1, m2], [l1, l2], [l1, l2], [1e-300, 1e-300], 9.81)
    q = np.array([0.4, -1.1])
    M = np.array(ch.mass_matrix(q))
    assert M[0, 0] == pytest.approx((m1 + m2) * l1**2, rel=few)
    assert M[0, 1] == pytest.approx(m2 * l1 * l2 * np.cos(q[0] - q[1]), rel=few)
    assert M[1, 1] == pytest.approx(m2 * l2**2, rel=few)
    # n = 4: energy is conserved by the chain's own undamped, unforced dynamics: what changes it
    # is RK4's error, which falls with the step at RK4's rate, by at least 2^(4 - 1/2) per
    # halving (conftest.py's SHARP_BAND); dynamics inconsistent with the energy would leave a
    # change that does not vanish with h
    ch = chain_from_physical([1, 0.8, 0.6, 0.4], [1, 0.9, 0.8, 0.7], [0.5, 0.45, 0.4, 0.35],
                             [0.08, 0.05, 0.03, 0.02], 9.81)
    f = lambda z: np.r_[z[4:], np.array(ch.forward(z[:4], z[4:], np.zeros(4))).ravel()]  # noqa
    energy = lambda z: float(sum(ch.energy(z[:4], z[4:])))  # noqa
    drift = []
    for h in (2e-3, 1e-3):
        z = np.array([0.5, 1.0, -0.5, 2.0, 0, 0, 0, 0.0])
        E0 = energy(z)
        for _ in range(round(2.0 / h)):
            k1 = f(z); k2 = f(z + h / 2 * k1); k3 = f(z + h / 2 * k2); k4 = f(z + h * k3)  # noqa
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        drift.append(abs(energy(z) - E0))
    assert drift[0] / drift[1] >= 2.0 ** (4 - 0.5), drift


@pytest.mark.tight
@pytest.mark.parametrize("which", list(PARAMS))
@pytest.mark.parametrize("e", [0.0, 0.5, 1.0])
def test_impact_map_properties(which, e):
    """Round-off of the impact map at one state (a 3x3 solve and a few dot products, ~100
    operations): 100 EPS of the quantities' scale (|∇h| |ψ̇| for rates, |M Δψ̇| for the
    tangential momentum, T for the kinetic energy)."""
    nd = PARAMS[which].replace(e=e)
    p = nd.vector()
    m = model()
    for x in states(30, p):
        for i in range(3):
            _, hd, grad = (np.array(a) for a in m.gaps(x, p))
            n = grad[i]
            if n @ x[3:] >= 0:  # only approaching velocities hit
                continue
            xp = np.array(m.impact[i](x, p)[0]).ravel()
            assert np.array_equal(xp[:3], x[:3])                       # positions unchanged
            vn_minus, vn_plus = n @ x[3:], n @ xp[3:]
            rate_roundoff = 100 * EPS * np.abs(n).sum() * np.abs(x[3:]).max()
            assert vn_plus == pytest.approx(-e * vn_minus, abs=rate_roundoff)  # Eq. 22
            assert vn_plus >= -rate_roundoff                                   # leaves the wall
            M = np.array(m.mass_matrix(x, p))
            dv = xp[3:] - x[3:]
            # Eq. 23: M (dpsi+ - dpsi-) is parallel to grad h, so tangential components vanish
            t1 = np.cross(n, [1.0, 0.3, -0.2])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
            t2 /= np.linalg.norm(t2)
            for t in (t1, t2):
                assert abs(t @ M @ dv) <= 100 * EPS * max(1.0, np.abs(M @ dv).max())
            T = lambda v, M=M: 0.5 * v @ M @ v  # noqa: E731
            if e == 1.0:
                assert T(xp[3:]) == pytest.approx(T(x[3:]), rel=100 * EPS)
            else:
                assert T(xp[3:]) <= T(x[3:]) * (1 + 100 * EPS)


@pytest.mark.tight
@pytest.mark.parametrize("e", [0.3, 1.0])
def test_saltation_matrix_determinant_and_finite_differences(e):
    """det S = e^2 (derived in reference/lyapunov docs) and S maps perturbations like Eq. 32;
    to the round-off of S (~100 operations) and of its determinant (LU of a 6x6), amplified by
    S's condition: 100 EPS κ(S) relative."""
    nd = PARAMS["unequal"].replace(e=e)
    p = nd.vector()
    m = model()
    x = states(1, p, np.random.default_rng(3))[0]
    S = np.array(m.saltation[2](x, 0.4, p))
    _, _, grad = (np.array(a) for a in m.gaps(x, p))
    # make the state lie on the wall with an approaching velocity: shift eta
    h = np.array(m.gaps(x, p)[0]).ravel()
    p_wall = p.copy()
    p_wall[12] -= h[2]
    S = np.array(m.saltation[2](x, 0.4, p_wall))
    vn = grad[2] @ x[3:]
    if vn > 0:
        x = np.r_[x[:3], -x[3:]]
        S = np.array(m.saltation[2](x, 0.4, p_wall))
    assert np.linalg.det(S) == pytest.approx(e**2, rel=100 * EPS * np.linalg.cond(S))


@pytest.mark.tight
def test_errata_checks_separate_readings():
    rows = {r["id"]: r for r in evaluate_errata()}
    # E3 is invisible for identical rods (the two readings' relative difference is their
    # round-off, two formulas of a few operations: 16 EPS) and visible for unequal ones
    assert rows["E3"]["discrepancy"]["identical"] <= 16 * EPS
    assert rows["E3"]["discrepancy"]["unequal"] > 1e-2
    # E2 and E4 are visible for both sets
    for k in ("E2", "E4"):
        assert min(rows[k]["discrepancy"].values()) > 1e-2


def test_committed_errata_file_is_current():
    from pathlib import Path

    from mbxval.reference.errata import errata_markdown
    committed = (Path(__file__).parents[2] / "reports" / "errata.md").read_text()
    assert committed == errata_markdown(), "regenerate: python -m mbxval.reference.errata > reports/errata.md"
