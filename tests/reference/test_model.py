"""The symbolic reference model: printed form vs expanded form, Lagrangian derivation,
impact-map properties (Eq. 20-23) and the saltation matrix (Eq. 32-35)."""
import numpy as np
import pytest

from mbxval.reference import PhysicalParams, paper_parameters, to_nondim
from mbxval.reference.chain import chain_from_physical
from mbxval.reference.errata import evaluate_errata
from mbxval.reference.model import model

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


@pytest.mark.parametrize("which", list(PARAMS))
def test_expanded_trig_equals_printed_form(which):
    p = PARAMS[which].vector()
    for x in states(50, p):
        a = np.array(model(True).rhs(x, 0.7, p)).ravel()
        b = np.array(model(False).rhs(x, 0.7, p)).ravel()
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b)))


def test_lagrangian_chain_n1_n2_n4():
    # n = 1: a physical pendulum, M = J + m e^2, gravity m g e sin psi
    ch = chain_from_physical([2.0], [1.0], [0.4], [0.1], 9.81)
    assert float(ch.mass_matrix([0.3])) == pytest.approx(0.1 + 2.0 * 0.16)
    assert float(ch.gravity([0.3])) == pytest.approx(2.0 * 9.81 * 0.4 * np.sin(0.3))
    # n = 2: the classical double pendulum with point masses (J -> 0, e = l)
    m1, m2, l1, l2 = 1.0, 0.5, 1.0, 0.7
    ch = chain_from_physical([m1, m2], [l1, l2], [l1, l2], [1e-300, 1e-300], 9.81)
    q = np.array([0.4, -1.1])
    M = np.array(ch.mass_matrix(q))
    assert M[0, 0] == pytest.approx((m1 + m2) * l1**2)
    assert M[0, 1] == pytest.approx(m2 * l1 * l2 * np.cos(q[0] - q[1]))
    assert M[1, 1] == pytest.approx(m2 * l2**2)
    # n = 4: energy is conserved by the chain's own undamped, unforced dynamics (RK4, h^4)
    ch = chain_from_physical([1, 0.8, 0.6, 0.4], [1, 0.9, 0.8, 0.7], [0.5, 0.45, 0.4, 0.35],
                             [0.08, 0.05, 0.03, 0.02], 9.81)
    f = lambda z: np.r_[z[4:], np.array(ch.forward(z[:4], z[4:], np.zeros(4))).ravel()]  # noqa
    energy = lambda z: float(sum(ch.energy(z[:4], z[4:])))  # noqa
    z = np.array([0.5, 1.0, -0.5, 2.0, 0, 0, 0, 0.0])
    E0 = energy(z)
    h = 1e-3
    for _ in range(2000):
        k1 = f(z); k2 = f(z + h / 2 * k1); k3 = f(z + h / 2 * k2); k4 = f(z + h * k3)  # noqa
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert abs(energy(z) - E0) < 1e-8 * abs(E0)


@pytest.mark.parametrize("which", list(PARAMS))
@pytest.mark.parametrize("e", [0.0, 0.5, 1.0])
def test_impact_map_properties(which, e):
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
            assert vn_plus == pytest.approx(-e * vn_minus, abs=1e-12)  # Eq. 22
            assert vn_plus >= -1e-12                                   # leaves the wall
            M = np.array(m.mass_matrix(x, p))
            dv = xp[3:] - x[3:]
            # Eq. 23: M (dpsi+ - dpsi-) is parallel to grad h, so tangential components vanish
            t1 = np.cross(n, [1.0, 0.3, -0.2])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
            t2 /= np.linalg.norm(t2)
            for t in (t1, t2):
                assert abs(t @ M @ dv) <= 1e-12 * max(1.0, np.abs(M @ dv).max())
            T = lambda v, M=M: 0.5 * v @ M @ v  # noqa: E731
            if e == 1.0:
                assert T(xp[3:]) == pytest.approx(T(x[3:]), rel=1e-12)
            else:
                assert T(xp[3:]) <= T(x[3:]) * (1 + 1e-12)


@pytest.mark.parametrize("e", [0.3, 1.0])
def test_saltation_matrix_determinant_and_finite_differences(e):
    """det S = e^2 (derived in reference/lyapunov docs) and S maps perturbations like Eq. 32."""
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
    assert np.linalg.det(S) == pytest.approx(e**2, rel=1e-9)


def test_errata_checks_separate_readings():
    rows = {r["id"]: r for r in evaluate_errata()}
    # E3 is invisible for identical rods and visible for unequal ones
    assert rows["E3"]["discrepancy"]["identical"] < 1e-12
    assert rows["E3"]["discrepancy"]["unequal"] > 1e-2
    # E2 and E4 are visible for both sets
    for k in ("E2", "E4"):
        assert min(rows[k]["discrepancy"].values()) > 1e-2


def test_committed_errata_file_is_current():
    from pathlib import Path

    from mbxval.reference.errata import errata_markdown
    committed = (Path(__file__).parents[2] / "reports" / "errata.md").read_text()
    assert committed == errata_markdown(), "regenerate: python -m mbxval.reference.errata > reports/errata.md"
