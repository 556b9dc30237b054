"""Comparison logic (matcher, errors, horizon, statistics, spectra) on constructed Result objects.

That tests the comparison, not an engine; `mbxval compare` end to end is in tests/runs.
"""
import math

import numpy as np
import pytest
from constructed_results import P, impact, result  # tests/, on pytest's pythonpath

from mbxval.comparisons import analysis as cmp
from mbxval.comparisons.analysis.lyapunov import Spectrum
from mbxval.reference import load_scenario
from mbxval.reference.geometry import energy, wrap_angle
from mbxval.reference.results import ContactPhase, Status

# ------------------------------------------------------------------ matcher --

def test_impact_speed_is_normal_velocity():
    imps = [impact(1.0, 1, 0.3), impact(2.0, 3, 2.5)]
    assert cmp.impact_speeds(imps, P) == pytest.approx([0.3, 2.5])


def test_matching_identical_sequences_with_small_time_errors():
    ref = [impact(t, c) for t, c in [(1.0, 3), (2.5, 2), (4.0, 3), (5.0, 1)]]
    other = [impact(i.t + 1e-8 * (k + 1), i.constraint) for k, i in enumerate(ref)]
    m = cmp.match_impacts(ref, other, window=0.05, params=P, time_tol=1e-6)
    assert m.matched == 4 and not m.missed and not m.spurious
    assert m.pairs == [(0, 0), (1, 1), (2, 2), (3, 3)]
    assert m.dt == pytest.approx([1e-8, 2e-8, 3e-8, 4e-8])
    assert m.max_time_error == pytest.approx(4e-8)
    assert m.first_divergence is None


def test_missed_spurious_wrong_constraint_and_first_divergence():
    ref = [impact(1.0, 3), impact(2.0, 3), impact(3.0, 2)]
    other = [impact(1.0 + 1e-7, 3), impact(3.0, 1), impact(4.0, 3)]
    m = cmp.match_impacts(ref, other, window=0.05, params=P, time_tol=1e-6)
    assert m.pairs == [(0, 0)]
    assert m.missed == [1, 2]                       # t = 2 missing, t = 3 on another constraint
    assert m.spurious == [1, 2]
    assert m.first_divergence == {"t": 2.0, "kind": "missed", "constraint": 3, "index": 1}


def test_time_error_above_tolerance_is_a_divergence():
    ref = [impact(1.0, 3), impact(2.0, 3)]
    other = [impact(1.0, 3), impact(2.0 + 1e-3, 3)]
    m = cmp.match_impacts(ref, other, window=0.05, params=P, time_tol=1e-6)
    assert m.matched == 2 and m.first_divergence["kind"] == "time_error"
    assert m.first_divergence["t"] == 2.0 and m.first_divergence["dt"] == pytest.approx(1e-3)


def test_matching_maximises_the_number_of_pairs():
    # pairing the closest events first (1.01 with 1.008) would leave 1.00 and 1.018 unmatched
    ref = [impact(1.00, 3), impact(1.01, 3)]
    other = [impact(1.008, 3), impact(1.018, 3)]
    m = cmp.match_impacts(ref, other, window=0.01, params=P)
    assert m.pairs == [(0, 0), (1, 1)]
    assert not m.missed and not m.spurious


def test_slow_impacts_are_ignored_and_horizon_limits_counting():
    ref = [impact(1.0, 3), impact(1.5, 3, speed=1e-6), impact(9.0, 3)]
    other = [impact(1.0, 3), impact(1.7, 2, speed=1e-7)]
    m = cmp.match_impacts(ref, other, window=0.05, params=P, speed_floor=1e-4, t_stop=5.0)
    assert m.matched == 1 and not m.missed and not m.spurious       # 9.0 lies beyond t_stop
    assert m.ignored == {"reference": [1], "engine": [1]}
    m = cmp.match_impacts(ref, other, window=0.05, params=P, speed_floor=1e-4)
    assert m.missed == [2]


# ----------------------------------------------------- errors and horizon --

def grid_result(fn, t_end=60.0, dt=0.1, **kw):
    t = np.arange(0.0, t_end + 1e-9, dt)
    return result(t, np.array([fn(s) for s in t]), **kw)


W = (math.sqrt(2), math.sqrt(3), math.sqrt(5))    # incommensurate with the forcing (ω1 = 1)


def base_state(s):
    """A quasi-periodic stand-in for an attractor (its stroboscopic section is a smooth cloud)."""
    return np.array([0.3 * math.sin(W[0] * s), 0.2 * math.sin(W[1] * s), 0.1 * math.cos(W[2] * s),
                     0.3 * W[0] * math.cos(W[0] * s), 0.2 * W[1] * math.cos(W[1] * s),
                     -0.1 * W[2] * math.sin(W[2] * s)])


def test_state_error_wraps_angles_and_excludes_impact_windows():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    xa = np.zeros((4, 6))
    xa[:, 0] = math.pi - 1e-3
    xb = xa.copy()
    xb[:, 0] = -math.pi + 1e-3          # the same configuration, one turn apart
    xb[2, 4] = 0.5                      # a velocity jump between two impact times
    e = cmp.state_error(result(t, xa), result(t, xb), exclude=[(1.9, 2.1)])
    assert e.psi == pytest.approx(2e-3)
    assert e.excluded.tolist() == [False, False, True, False]
    assert e.max_until(10.0)[0] == pytest.approx(2e-3)


def test_predictability_horizon_formula():
    h = cmp.predictability_horizon(0.1, 1e-10, 1e-6, 5.0, 1000.0, safety=0.5)
    assert h == pytest.approx(5.0 + 0.5 * math.log(1e4) / 0.1)
    assert cmp.predictability_horizon(None, 1e-10, 1e-6, 5.0, 100.0) == 100.0
    assert cmp.predictability_horizon(-0.02, 1e-10, 1e-6, 5.0, 100.0) == 100.0
    assert cmp.predictability_horizon(0.1, 1e-5, 1e-6, 5.0, 100.0) == 5.0   # already diverged
    assert cmp.predictability_horizon(0.1, 1e-10, 1e-6, 5.0, 20.0) == 20.0  # capped


def test_horizon_follows_the_finite_time_growth_curve():
    # growth twice as fast as λ1 = 0.1 until t = 20, then at λ1
    tg = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
    g = np.array([0.0, 2.0, 4.0, 5.0, 6.0])
    need = 0.5 * math.log(1e-6 / 1e-10)            # 4.605
    h = cmp.predictability_horizon(0.1, 1e-10, 1e-6, 5.0, 100.0, growth=(tg, g))
    # G(5) = 1; G(t) - 1 = need at G = 5.605: between t = 30 and 40
    assert h == pytest.approx(30.0 + (need + 1.0 - 5.0) / 0.1)
    assert h < cmp.predictability_horizon(0.1, 1e-10, 1e-6, 5.0, 100.0)   # the average is optimistic
    # beyond the curve it continues at λ1
    assert cmp.predictability_horizon(0.1, 1e-10, 1e-3, 5.0, 200.0, growth=(tg, g)) == pytest.approx(
        40.0 + (0.5 * math.log(1e7) - 5.0) / 0.1)


def chaotic_pair(lam=0.1, d0=1e-10, t_end=600.0, scale=1.0):
    """Reference and a copy drifting in phase by min(d0 e^{λt}, 50): chaos-like decorrelation."""
    ref = grid_result(base_state, t_end=t_end, engine="reference")

    def other(s):
        x = base_state(s + min(d0 * math.exp(lam * s), 50.0))
        return x * (scale if s > 300 else 1.0)
    return ref, grid_result(other, t_end=t_end, engine="other")


def test_chaotic_pair_is_compared_up_to_the_horizon_then_statistically():
    sc = load_scenario("smooth", ["run.t_end=600"])
    tol = cmp.Tolerances(state_tol=1e-6)
    ref, other = chaotic_pair()
    pair = cmp.compare_pair(ref, other, sc, tol, lambda1=0.1, lambda1_source="given")
    t_s = 2 * sc.period
    d = np.abs(other.x - ref.x).max(axis=1)
    delta0 = d[(ref.t > 0) & (ref.t <= t_s)].max()
    assert pair.delta0 == pytest.approx(delta0)
    assert pair.horizon == pytest.approx(t_s + 0.5 * math.log(1e-6 / delta0) / 0.1)
    assert pair.max_state_error < 1e-6 < float(np.max(pair.error.err))   # diverged beyond the horizon
    assert pair.max_state_error == pytest.approx(d[ref.t <= pair.horizon].max())
    st = pair.statistics
    assert st["evaluated"] and st["passed"], pair.reasons
    assert st["section_points"][0] == math.floor(600 / sc.period) - math.ceil(pair.horizon / sc.period) + 1
    assert pair.passed
    # not chaotic (no λ1): the whole run is compared and the divergence fails the pair
    pair = cmp.compare_pair(ref, other, sc, tol, lambda1=None)
    assert not pair.passed and pair.horizon == 600.0 and "state error" in pair.reasons[0]


def test_statistics_detect_a_different_attractor():
    sc = load_scenario("smooth", ["run.t_end=1500"])
    ref, other = chaotic_pair(t_end=1500.0, scale=1.3)     # 30 % larger oscillation after t = 300
    pair = cmp.compare_pair(ref, other, sc, cmp.Tolerances(state_tol=1e-6), lambda1=0.1)
    st = pair.statistics
    assert st["evaluated"] and not st["passed"]
    assert not st["tests"]["ks_psi1"]["passed"] and not st["tests"]["mean_energy"]["passed"]
    assert not pair.passed and "statistics" in pair.reasons[-1]


def test_too_short_a_run_beyond_the_horizon_is_not_evaluated():
    sc = load_scenario("smooth", ["run.t_end=60"])
    ref, other = chaotic_pair(t_end=60.0, lam=1.0)
    pair = cmp.compare_pair(ref, other, sc, cmp.Tolerances(state_tol=1e-6), lambda1=1.0)
    assert pair.chaotic and pair.statistics["evaluated"] is False
    assert "Poincaré points" in pair.statistics["reason"]


@pytest.mark.tight
def test_poincare_section_interpolates_and_skips_impacts():
    r = grid_result(base_state, t_end=40.0, dt=0.1, impacts=[impact(4 * math.pi + 0.01, 3)])
    pts = cmp.poincare_section(r, 0.0, 2 * math.pi, 0.0, 40.0)
    ks = [k for k in range(7) if k != 2]                       # period 2 brackets the impact
    assert len(pts) == 6
    expect = np.array([base_state(2 * math.pi * k) for k in ks])
    # the interpolants' remainders on samples dt apart: cubic Hermite (angles with their exact
    # rates) dt^4/384 max|ψ⁽⁴⁾|, linear (rates) dt^2/8 max|ψ⁽³⁾|, for ψ_i = A_i sin(W_i t + φ)
    dt, A = 0.1, np.array([0.3, 0.2, 0.1])
    W3 = np.array(W)
    assert np.abs(pts[:, :3] - wrap_angle(expect[:, :3])).max() <= dt**4 / 384 * (A * W3**4).max()
    assert np.abs(pts[:, 3:] - expect[:, 3:]).max() <= dt**2 / 8 * (A * W3**3).max()


def test_energy_of_the_rest_state_and_of_a_spinning_rod():
    x = np.array([[0, 0, 0, 0, 0, 0], [0, 0, 0, 2.0, 0, 0.0]], float)
    assert energy(P, x) == pytest.approx([-(1 + P.mu2 + P.mu3), 2.0 - (1 + P.mu2 + P.mu3)])


def test_contact_phases_must_agree():
    t = np.linspace(0, 10, 101)
    x = np.zeros((101, 6))
    a = result(t, x, contacts=[ContactPhase(2.0, 5.0, 3)])
    b = result(t, x, contacts=[ContactPhase(2.0, 5.5, 3)])
    sc = load_scenario("smooth", ["run.t_end=10"])
    pair = cmp.compare_pair(a, b, sc, cmp.Tolerances(contact_time_tol=1e-3), lambda1=None)
    assert pair.contact_mismatch == pytest.approx(0.5)
    assert not pair.passed and "persistent-contact" in pair.reasons[0]


def test_contact_phases_are_matched_with_start_end_and_force_errors():
    t = np.linspace(0, 10, 101)
    x = np.zeros((101, 6))
    ft = np.linspace(2.0, 5.0, 31)
    a = result(t, x, contacts=[ContactPhase(2.0, 5.0, 3, tuple(ft), tuple(1.0 + 0 * ft)),
                               ContactPhase(7.0, 8.0, 1)])
    b = result(t, x, contacts=[ContactPhase(2.0 + 2e-4, 5.0 - 1e-4, 3, tuple(ft), tuple(1.001 + 0 * ft))])
    m = cmp.match_contacts(a.contacts, b.contacts, window=0.05)
    assert m.pairs == [(0, 0)] and m.missed == [1] and m.spurious == []
    assert m.dt_start[0] == pytest.approx(2e-4) and m.dt_end[0] == pytest.approx(-1e-4)
    assert m.max_time_error == pytest.approx(2e-4) and m.max_force_error == pytest.approx(1e-3)
    sc = load_scenario("smooth", ["run.t_end=10"])
    pair = cmp.compare_pair(a, b, sc, cmp.Tolerances(contact_time_tol=1e-3, contact_force_tol=2e-3),
                            lambda1=None)
    assert not pair.passed and any("1 missed" in r for r in pair.reasons)
    one = result(t, x, contacts=a.contacts[:1])
    assert cmp.compare_pair(one, b, sc, cmp.Tolerances(contact_time_tol=1e-3, contact_force_tol=2e-3),
                            lambda1=None).passed
    tight = cmp.compare_pair(one, b, sc, cmp.Tolerances(contact_time_tol=1e-3, contact_force_tol=5e-4),
                             lambda1=None)
    assert not tight.passed and "contact force error" in tight.reasons[0]


def test_engine_stopping_early_fails():
    t = np.linspace(0, 10, 101)
    a = result(t, np.zeros((101, 6)))
    b = result(t[:50], np.zeros((50, 6)), status=Status.IMPACT_ACCUMULATION)
    pair = cmp.compare_pair(a, b, load_scenario("smooth", ["run.t_end=10"]), cmp.Tolerances(), lambda1=None)
    assert not pair.passed and "ended early" in pair.reasons[0]
    assert pair.t_end == pytest.approx(t[49])


# ------------------------------------------------------------------ spectra --

def test_spectra_difference_in_combined_error_bars():
    a = Spectrum.from_dict({"exponents": [0.06, 0.0, -0.5], "stderr": [0.003, 0.004, 0.0]}, "a")
    b = Spectrum.from_dict({"exponents": [0.07, 0.0, -0.5], "stderr": [0.004, 0.003, 0.0]}, "b")
    d = cmp.compare_spectra(a, b, floor=1e-4)
    assert d["sigma"][0] == pytest.approx(0.01 / 0.005)
    assert d["sigma"][1] == 0.0 and d["worst_index"] == 1 and d["max_sigma"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="no 'exponents'"):
        Spectrum.from_dict({"lambda": [1.0]})


# --------------------------------------------------------------- tolerances --

def test_tolerances_validation_names_the_key():
    with pytest.raises(ValueError, match=r"tolerances.state_tl: unknown tolerance"):
        cmp.Tolerances().updated({"state_tl": 1e-3})
    with pytest.raises(ValueError, match=r"tolerances.alpha: must lie in"):
        cmp.Tolerances().updated({"alpha": 2.0})
    with pytest.raises(ValueError, match=r"tolerances.state_tol: expected a number"):
        cmp.Tolerances().updated({"state_tol": "small"})
