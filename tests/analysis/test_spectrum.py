"""The Jacobian-free perturbation spectrum against the variational one (Müller's rule).

Tolerances (tests/conftest.py): on a periodic orbit the two tangent maps are the same orbit's,
so they differ by the central differences' own error, estimated by the spectrum at ε and 2ε
(twice their difference: it bounds the error at ε whether its truncation, O(ε²), or its
noise, O(1/ε), dominates); on a chaotic orbit they agree statistically (3.5σ of the combined
error bars over six exponents); the sum rule to the variational RK4's defect in ln det Φ, from
its ladder N -> 2N.
"""

import numpy as np
import pytest

from mbxval.comparisons.analysis.derivation import SAFETY
from mbxval.comparisons.analysis.lyapunov import lyapunov_spectrum
from mbxval.engines import make_engine
from mbxval.reference import load_scenario

EPS = float(np.finfo(float).eps)
#: RK4's ladder N -> 2N contracts by at least 2^-3.8 (tests/reference: test_rk4_converges_with_order_4)
RK4_RHO = 2.0**-3.8


@pytest.mark.tight
def test_perturbation_agrees_with_variational_on_a_periodic_orbit():
    """Red orbit (2 impacts per period): the same orbit, so the tangent maps agree closely."""
    sc = load_scenario("paper-q07885-red")
    eng = make_engine("reference", sc)
    t0, t_end = 100 * sc.period, 160 * sc.period   # on the orbit after 100 periods
    var = lyapunov_spectrum(eng, method="variational", t_transient=t0, t_end=t_end)
    per, per2 = (lyapunov_spectrum(eng, method="perturbation", t_transient=t0, t_end=t_end,
                                   scheme="central", eps=eps) for eps in (1e-6, 2e-6))
    assert var.impacts == 120
    # central differences: O(eps^2) plus event precision / eps (module docstring)
    tol = 2 * np.abs(per.exponents - per2.exponents).max()
    print(f"perturbation vs variational: {np.abs(per.exponents - var.exponents).max():.3g}, derived {tol:.3g}")
    np.testing.assert_allclose(per.exponents, var.exponents, rtol=0, atol=tol)
    assert tol < var.stderr.min()            # far inside the error bars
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
    # six exponents: each beyond 3.5σ with probability 5e-4, any of them with 3e-3
    assert np.all(sigma < 3.5), sigma
    assert per.exponents[0] > 0 and per.exponents[1] > -0.01  # hyperchaos: two exponents >= 0


@pytest.mark.tight
def test_sum_rule_and_phase_volume():
    """Sum of exponents = mean phase-space contraction (det S = e^2 = 1 for e = 1)."""
    sc = load_scenario("paper-q0750-hyperchaotic")
    window = dict(t_transient=2000.0, t_end=2000.0 + 100 * sc.period)
    var = lyapunov_spectrum(make_engine("reference", sc), **window)
    # the rule's residual is the variational RK4's defect per unit time, O(h^4): its ladder over a
    # stretch of the attractor (the defect's rate, SAFETY for the stretch's being another one)
    short = dict(t_transient=2000.0, t_end=2000.0 + 10 * sc.period)
    r = [(lambda s: s.exponent_sum - s.contraction_rate)(
        lyapunov_spectrum(make_engine("reference", sc, steps_per_period=n), **short)) for n in (1000, 2000)]
    tol = SAFETY * abs(r[0] - r[1]) / (1 - RK4_RHO) + 64 * EPS * np.abs(var.exponents).sum()
    print(f"sum rule: {var.exponent_sum - var.contraction_rate:.3g}, derived {tol:.3g}")
    assert var.exponent_sum == pytest.approx(var.contraction_rate, abs=tol)
    assert var.exponent_sum < 0


def test_perturbation_options_are_validated():
    eng = make_engine("reference", load_scenario("smooth"))
    with pytest.raises(ValueError, match="scheme"):
        lyapunov_spectrum(eng, method="perturbation", scheme="backward")
    with pytest.raises(ValueError, match="eps"):
        lyapunov_spectrum(eng, method="perturbation", eps=-1.0)
    with pytest.raises(ValueError, match="t_end"):
        lyapunov_spectrum(eng, method="perturbation", t_transient=10.0, t_end=5.0)
