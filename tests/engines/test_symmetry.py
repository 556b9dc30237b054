"""The system is equivariant under (psi, dpsi, t) -> (-psi, -dpsi, t + T/2).

M and the gaps are even in psi, B psi'^2, C psi', D are odd, F(t + T/2) = -F(t) and the
impact normal flips with psi; so the mirrored start, half a period later, must give the
mirrored trajectory and the same impacts.  Engines that integrate differently must honour it.

Tolerance: the mirrored run is the same computation up to round-off (negation is exact; the
forcing's cos(ω(t + T/2)) = -cos(ω t) and the events' locations to event_tol are not), so for the
reference (RK4 on the lattice, which T/2 shifts by whole steps) the two runs differ by what the
orbit makes of round-off: FLOOR_SAFETY × its arithmetic floor (the reference's spread over its
arithmetic variants on this run, measured here).  An error-controlled engine (Pinocchio's
DOP853) may also take another step where round-off flips a step's acceptance: then each run is
within its own error of the exact (equivariant) solution, twice its error estimate
(25/24 |run(τ) - run(τ/100)|) plus the floor.
"""
import numpy as np
import pytest

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.reference import load_scenario

#: DOP853 at rtol τ against τ/100: error(τ) <= 25/24 |run(τ) - run(τ/100)| (tests/reference/test_oracle.py)
ADAPTIVE_FACTOR = 25 / 24


@pytest.mark.tight
@pytest.mark.parametrize("engine", ["reference", pytest.param("pinocchio", marks=pytest.mark.pinocchio)])
def test_mirror_symmetry(engine):
    sc = load_scenario("paper-q0750-hyperchaotic", ["run.t_end=25", "run.dt_out=0.5"])
    half = sc.period / 2
    eng = make_engine(engine, sc)
    a = eng.simulate()
    b = eng.simulate(x0=-sc.x0 + np.r_[0, 0, 0, 0, 0, 0.0], t0=sc.t0 + half, t_end=sc.run.t_end + half)
    assert len(a.impacts) >= 5
    floor = arithmetic_spread(sc, t_end=sc.run.t_end, dt_out=sc.run.dt_out)
    tol = {"x": FLOOR_SAFETY * floor["x"], "impacts": FLOOR_SAFETY * floor["impacts"]}
    if engine != "reference":  # error-controlled: a flipped step decision is within each run's error
        c = make_engine(engine, sc, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100).simulate()
        tol["x"] += 2 * ADAPTIVE_FACTOR * np.abs(c.x - a.x).max()
        tol["impacts"] += 2 * ADAPTIVE_FACTOR * np.abs(c.impact_times - a.impact_times).max()
    print(f"{engine}: mirrored {np.abs(b.x + a.x).max():.3g}, impacts "
          f"{np.abs(b.impact_times - half - a.impact_times).max():.3g}; derived {tol}")
    np.testing.assert_allclose(b.x, -a.x, rtol=0, atol=tol["x"])
    np.testing.assert_allclose(b.impact_times - half, a.impact_times, rtol=0, atol=tol["impacts"])
    np.testing.assert_array_equal(b.impact_constraints, a.impact_constraints)
