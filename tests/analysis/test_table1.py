"""Table 1 columns of the impact-free periodic orbits, by Floquet analysis (errata E9, E10).

Tolerances: the paper's printed values to their digits (half a unit of the last one, plus, for
the spectra, four of our error bars; the relative 0.5 % and the second half-unit of column 6d
are the paper's own, unknown, accuracy: an allowance, not a derivation); our own values to
their error (the orbit's residual from the stored digits of x0 and the integrator; the shooting
to its Newton tolerance; Floquet exponents of a pair to round-off; the sum rule to the
variational RK4's ln det defect, its ladder N -> 2N over a stretch of the attractor).
"""
import inspect

import numpy as np
import pytest

from mbxval.comparisons.analysis.derivation import SAFETY
from mbxval.comparisons.analysis.table1 import PAPER_TABLE1, floquet_exponents
from mbxval.engines.reference.flow import Flow
from mbxval.reference import load_scenario
from mbxval.reference.geometry import LN2

EPS = float(np.finfo(float).eps)
#: RK4's ladder N -> 2N contracts by at least 2^-3.8 (tests/reference: test_rk4_converges_with_order_4)
RK4_RHO = 2.0**-3.8


@pytest.mark.tight
@pytest.mark.parametrize("column,scenario", [("5d", "paper-q0750-green"), ("6c", "paper-q07885-green")])
def test_green_orbits_match_table1_in_bits(column, scenario):
    sc = load_scenario(scenario)
    lam, x, per_err, min_gap = floquet_exponents(sc.params, sc.x0)
    # the scenario's initial state lies on the periodic orbit: stored to 12 decimals (5e-13), so
    # one period from it misses by at most (1 + ‖M‖) times that plus the integrator's error
    # (CVODES at tol 1e-12 per unit time over the period T, carried by ‖M‖), M the monodromy
    f = Flow(sc.params, sc.x0, sc.t0, variational=True)
    f.advance(sc.t0 + sc.period)
    m_norm = np.abs(f.phi).sum(axis=1).max()
    tol = inspect.signature(floquet_exponents).parameters["tol"].default
    assert per_err <= (1 + m_norm) * (5e-13 + tol * sc.period), (per_err, m_norm)
    assert min_gap > 0.1           # it never reaches the wall: no impacts, smooth Floquet theory applies
    # the sum of the exponents equals the mean contraction -<tr M^-1 C> (checked independently
    # in the reference engine's tests); here: complex pairs come out pairwise equal, |μ| of
    # conjugate eigenvalues (LAPACK returns them as exact conjugates): to round-off
    assert lam[0] == pytest.approx(lam[1], abs=16 * EPS * max(1.0, abs(lam[0])))
    bits = np.r_[0.0, lam] / LN2    # the trivial exponent of Eq. 24 first, as in Table 1
    printed = np.array(PAPER_TABLE1[column][2])
    agree = [k for k in range(7) if abs(bits[k] - printed[k]) <= 0.006 + 0.005 * abs(printed[k])]
    if column == "5d":
        # E10: lambda2 = lambda3 are printed as -0.010 where the orbit has -0.098 bits (the
        # erratum's value, quoted to three decimals: half a unit of the last)
        assert agree == [0, 3, 4, 5, 6]
        assert bits[1] == pytest.approx(-0.098, abs=5e-4)
    else:
        assert agree == list(range(7))
    # E9: in nats the same columns do not match (the unit of Table 1 is bits)
    nats = np.r_[0.0, lam]
    assert sum(abs(nats[k] - printed[k]) <= 0.006 + 0.005 * abs(printed[k]) for k in range(7)) <= 2


@pytest.mark.tight
def test_blue_impacting_orbit_matches_table1_column_6b():
    """Four impacts per period: monodromy = tangent flow x Müller saltation matrices (Eq. 32-35)."""
    from mbxval.comparisons.analysis.table1 import periodic_orbit
    orbit = periodic_orbit(load_scenario("paper-q07885-blue"))
    # the shooting converged: its residual below the Newton iteration's own stopping tolerance
    assert orbit["residual"] < inspect.signature(periodic_orbit).parameters["tol"].default
    assert orbit["impacts_per_period"] == 4
    bits = np.r_[0.0, orbit["exponents"]] / LN2
    printed = np.array(PAPER_TABLE1["6b"][2])
    # printed to 4 decimals: half a unit of the last digit, plus our exponents' error (the same
    # orbit at rtol 1e-10 against the default 1e-12: 25/24 of the difference, test_oracle.py's law)
    loose = periodic_orbit(load_scenario("paper-q07885-blue"), rtol=1e-10)
    own = 25 / 24 * np.abs(np.r_[0.0, loose["exponents"]] / LN2 - bits).max()
    np.testing.assert_allclose(bits, printed, rtol=0, atol=5e-5 + own)
    # phase volume: det S = e^2 = 1, so det(monodromy) = exp(integral of div f) < 1
    assert 0 < np.linalg.det(orbit["monodromy"]) < 1


@pytest.mark.tight
@pytest.mark.parametrize("column,scenario,t_transient,periods", [
    ("5b/c", "paper-q0750-hyperchaotic", 2000.0, 1000),
    ("7a/b/c", "paper-q0786-quasiperiodic", 5000.0, 600),
])
def test_chaotic_and_quasiperiodic_columns(column, scenario, t_transient, periods):
    """Variational spectra (Müller's rule) against Table 1 in bits, within error bars."""
    from mbxval.engines import make_engine
    sc = load_scenario(scenario)
    from mbxval.comparisons.analysis.lyapunov import lyapunov_spectrum
    spec = lyapunov_spectrum(make_engine("reference", sc), t_transient=t_transient,
                             t_end=t_transient + periods * sc.period)
    bits = spec.spectrum7 / LN2
    printed = np.array(PAPER_TABLE1[column][2])
    printed_digits = 0.005 if column == "5b/c" else 0.00005     # half a unit of the last printed digit
    tol = 4 * spec.stderr_bits.max() + printed_digits           # and 4σ of ours
    np.testing.assert_allclose(bits, printed, atol=tol)
    # the sum rule: the variational RK4's ln det defect per unit time, its ladder over a stretch
    # of the attractor (SAFETY: another stretch)
    short = dict(t_transient=t_transient, t_end=t_transient + 10 * sc.period)
    r = [(lambda s: s.exponent_sum - s.contraction_rate)(
        lyapunov_spectrum(make_engine("reference", sc, steps_per_period=n), **short)) for n in (1000, 2000)]
    rule = SAFETY * abs(r[0] - r[1]) / (1 - RK4_RHO) + 64 * EPS * np.abs(spec.exponents).sum()
    assert spec.exponent_sum == pytest.approx(spec.contraction_rate, abs=rule)


def test_column_6d_belongs_to_the_four_impact_orbit():
    """Column 6d is the 'red' solution; of the two impacting period-1 orbits besides blue
    that coexist at q1 = 0.7885, the one with 4 impacts per period matches the column in
    lambda1..lambda6 (lambda7 differs by 0.055 bits, the reason unknown: see the report);
    the 2-impact orbit with the large basin does not match at all."""
    from mbxval.comparisons.analysis.table1 import periodic_orbit
    printed = np.array(PAPER_TABLE1["6d"][2])
    four = periodic_orbit(load_scenario("paper-q07885-table1-6d"), transient_periods=0)
    two = periodic_orbit(load_scenario("paper-q07885-red"), transient_periods=100)
    assert (four["impacts_per_period"], two["impacts_per_period"]) == (4, 2)
    bits4 = np.r_[0.0, four["exponents"]] / LN2
    bits2 = np.r_[0.0, two["exponents"]] / LN2
    close = np.abs(bits4 - printed) <= 0.005 + 0.0051   # printed to 2 decimals (an allowance: docstring)
    assert close[:6].all() and not close[6]
    assert abs(bits4[6] - printed[6]) == pytest.approx(0.055, abs=0.005)
    assert np.sum(np.abs(bits2 - printed) <= 0.0101) <= 2
