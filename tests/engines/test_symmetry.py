"""The system is equivariant under (psi, dpsi, t) -> (-psi, -dpsi, t + T/2).

M and the gaps are even in psi, B psi'^2, C psi', D are odd, F(t + T/2) = -F(t) and the
impact normal flips with psi; so the mirrored start, half a period later, must give the
mirrored trajectory and the same impacts.  Engines that integrate differently must honour it.
"""
import numpy as np
import pytest

from mbxval.engines import make_engine
from mbxval.reference import load_scenario


@pytest.mark.parametrize("engine,tol", [("reference", 1e-9), ("pinocchio", 1e-7)])
def test_mirror_symmetry(engine, tol):
    sc = load_scenario("paper-q0750-hyperchaotic", ["run.t_end=25", "run.dt_out=0.5"])
    half = sc.period / 2
    eng = make_engine(engine, sc)
    a = eng.simulate()
    b = eng.simulate(x0=-sc.x0 + np.r_[0, 0, 0, 0, 0, 0.0], t0=sc.t0 + half, t_end=sc.run.t_end + half)
    assert len(a.impacts) >= 5
    np.testing.assert_allclose(b.x, -a.x, atol=tol)
    np.testing.assert_allclose(b.impact_times - half, a.impact_times, atol=tol)
    np.testing.assert_array_equal(b.impact_constraints, a.impact_constraints)
