"""Stated findings: a known limitation and an expected divergence are checked, never shown as PASS."""
import numpy as np
import pytest

from mbxval.comparisons.analysis import Tolerances, compare_pair
from mbxval.comparisons.analysis.expectations import Expectation, apply_expectation
from mbxval.comparisons.analysis.trajectories import error_growth, state_error
from mbxval.reference import load_scenario
from mbxval.reference.results import Result

SC = load_scenario("smooth", ["run.t_end=40"])


def run(x, t, engine):
    return Result(engine=engine, t=t, x=x, impacts=(), t_final=float(t[-1]), x_final=x[-1])


def diverging(rate, d0=1e-8):
    """Two runs whose difference grows like d0 exp(rate t) (then saturates at 1)."""
    t = np.linspace(0.0, 40.0, 2001)
    base = np.c_[np.sin(t), np.cos(t), np.sin(2 * t), np.cos(t), -np.sin(t), 2 * np.cos(2 * t)]
    other = base.copy()
    other[:, 4] += np.minimum(d0 * np.exp(rate * t), 1.0)
    return run(base, t, "reference"), run(other, t, "engine")


def pair(rate, exp=None):
    a, b = diverging(rate)
    p = compare_pair(a, b, SC, Tolerances(state_tol=1e-5), lambda1=None)
    apply_expectation(p, exp)
    return p


@pytest.mark.tight
def test_error_growth_measures_the_exponential_rate():
    """Constructed: the difference of two O(1) columns carries EPS absolute, so log(error)
    carries at most EPS / 1e-6 from where the window starts (1e-6); the fitted slope over the
    window (t_to - t_from) to that over its length; the window starts at the first sample
    above 1e-6, within one grid step (0.02)."""
    a, b = diverging(0.7)
    g = error_growth(state_error(a, b), 1e-6, 0.1)
    slope_roundoff = np.finfo(float).eps / 1e-6 / (g["t_to"] - g["t_from"])
    assert g["rate"] == pytest.approx(0.7, abs=slope_roundoff) and g["rate_stderr"] <= slope_roundoff
    assert g["t_from"] == pytest.approx(np.log(1e-6 / 1e-8) / 0.7, abs=a.t[1] - a.t[0])
    assert error_growth(state_error(a, a), 1e-6, 0.1) is None


def test_a_stated_window_measures_the_growth_where_the_rate_was_derived():
    """An error that jumps by 1e3 early and then grows at 0.7: the default window (from 1e-6)
    starts at the jump, the stated window measures the growth after it."""
    a, b = diverging(0.7, d0=1e-9)
    b.x[:, 4] = a.x[:, 4] + np.where(a.t < 2.0, 1e-9 * np.exp(0.7 * a.t), 1e-6 * np.exp(0.7 * a.t))
    err = state_error(a, b)
    g = error_growth(err, 1e-6, 0.1, window=(5.0, 15.0))
    assert g["rate"] == pytest.approx(0.7, rel=1e-6)
    assert g["t_from"] >= 5.0 and g["t_to"] <= 15.0
    assert error_growth(err, 1e-6, 0.1, window=(50.0, 60.0)) is None
    exp = Expectation("engine", "divergence", "stated", growth_rate=(0.5, 1.0), window=(5.0, 15.0))
    assert exp.to_dict()["window"] == [5.0, 15.0]


def test_an_expected_divergence_at_the_stated_rate_is_a_finding_not_a_pass():
    exp = Expectation("engine", "divergence", "a compliant wall's phase lag", growth_rate=(0.5, 1.0))
    p = pair(0.7, exp)
    assert p.passed and p.verdict == "EXPECTED DIVERGENCE"
    assert p.finding["measured"]["rate"] == pytest.approx(0.7, rel=1e-6)
    assert p.to_dict()["verdict"] == "EXPECTED DIVERGENCE"


def test_a_divergence_at_another_rate_or_none_fails():
    exp = Expectation("engine", "divergence", "stated", growth_rate=(0.1, 0.3))
    p = pair(0.7, exp)
    assert not p.passed and p.verdict == "FAIL" and "outside the stated" in p.reasons[-1]
    p = pair(0.05, Expectation("engine", "divergence", "stated", growth_rate=(0.5, 1.0)))
    assert not p.passed and "stays within state_tol" in p.reasons[-1]


def test_a_known_limitation_fails_as_stated_and_a_passing_one_is_out_of_date():
    lim = Expectation("engine", "limitation", "no setting meets state_tol")
    p = pair(0.7, lim)
    assert p.passed and p.verdict == "KNOWN LIMITATION" and p.finding["failures"]
    p = pair(0.05, lim)
    assert not p.passed and p.verdict == "FAIL" and "remove that entry" in p.reasons[-1]
    assert pair(0.05).verdict == "PASS" and pair(0.7).verdict == "FAIL"


@pytest.mark.parametrize("kw,match", [
    ({"kind": "maybe", "reason": "r"}, "kind"),
    ({"kind": "limitation", "reason": ""}, "reason"),
    ({"kind": "divergence", "reason": "r"}, "growth_rate"),
    ({"kind": "divergence", "reason": "r", "growth_rate": (2.0, 1.0)}, "growth_rate"),
    ({"kind": "divergence", "reason": "r", "growth_rate": (1.0, 2.0), "window": (5.0, 1.0)}, "window"),
    ({"kind": "limitation", "reason": "r", "window": (1.0, 5.0)}, "window"),
])
def test_expectations_are_validated(kw, match):
    with pytest.raises(ValueError, match=match):
        Expectation("engine", **kw)
