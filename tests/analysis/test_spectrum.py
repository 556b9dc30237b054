"""The Jacobian-free perturbation spectrum against the variational one (Müller's rule)."""

import numpy as np
import pytest

from mbxval.comparisons.analysis.lyapunov import lyapunov_spectrum
from mbxval.engines import make_engine
from mbxval.reference import load_scenario


def test_perturbation_agrees_with_variational_on_a_periodic_orbit():
    """Red orbit (2 impacts per period): the same orbit, so the tangent maps agree closely."""
    sc = load_scenario("paper-q07885-red")
    eng = make_engine("reference", sc)
    t0, t_end = 100 * sc.period, 160 * sc.period   # on the orbit after 100 periods
    var = lyapunov_spectrum(eng, method="variational", t_transient=t0, t_end=t_end)
    per = lyapunov_spectrum(eng, method="perturbation", t_transient=t0, t_end=t_end,
                            scheme="central", eps=1e-6)
    assert var.impacts == 120
    # central differences: O(eps^2) plus event precision / eps, far inside the error bars
    np.testing.assert_allclose(per.exponents, var.exponents, atol=2e-3)
    assert per.extra["mismatched_periods"] == 0


def test_perturbation_agrees_with_variational_on_the_hyperchaotic_attractor():
    """A chaotic orbit: the two runs separate after ~100 periods (roundoff grows like
    exp(lambda1 t)), so they agree statistically: within the combined error bars."""
    sc = load_scenario("paper-q0750-hyperchaotic")
    eng = make_engine("reference", sc)
    t_end = 2000.0 + 200 * sc.period
    var = lyapunov_spectrum(eng, method="variational", t_transient=2000.0, t_end=t_end)
    per = lyapunov_spectrum(eng, method="perturbation", t_transient=2000.0, t_end=t_end)
    assert var.impacts > 700
    sigma = np.abs(per.exponents - var.exponents) / np.hypot(per.stderr, var.stderr)
    assert np.all(sigma < 3.5), sigma
    assert per.exponents[0] > 0 and per.exponents[1] > -0.01  # hyperchaos: two exponents >= 0


def test_sum_rule_and_phase_volume():
    """Sum of exponents = mean phase-space contraction (det S = e^2 = 1 for e = 1)."""
    sc = load_scenario("paper-q0750-hyperchaotic")
    var = lyapunov_spectrum(make_engine("reference", sc), t_transient=2000.0,
                            t_end=2000.0 + 100 * sc.period)
    assert var.exponent_sum == pytest.approx(var.contraction_rate, rel=1e-6)
    assert var.exponent_sum < 0


def test_perturbation_options_are_validated():
    eng = make_engine("reference", load_scenario("smooth"))
    with pytest.raises(ValueError, match="scheme"):
        lyapunov_spectrum(eng, method="perturbation", scheme="backward")
    with pytest.raises(ValueError, match="eps"):
        lyapunov_spectrum(eng, method="perturbation", eps=-1.0)
    with pytest.raises(ValueError, match="t_end"):
        lyapunov_spectrum(eng, method="perturbation", t_transient=10.0, t_end=5.0)
