"""Derived tolerances: the laws' constants from calibration points, the formula, the windows, the
floor and the horizon the laws hold to -- on hand-made calibrations with known answers."""
from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mbxval.comparisons.analysis.calibration import (
    FLOOR_FACTOR,
    Calibration,
    CalibrationError,
    case_key,
    fit_order,
    law_fit,
)
from mbxval.comparisons.analysis.derivation import (
    CONTACT_WINDOWS,
    FLOOR_SAFETY,
    MATCH_WINDOW_MIN,
    SAFETY,
    SPEED_FLOOR_FACTOR,
    Side,
    Underivable,
    derive,
)
from mbxval.comparisons.analysis.tolerances import Tolerances
from mbxval.engines.laws import ErrorLaw, step_law, stiffness_law, tolerance_law

PERIOD = 2 * math.pi


def points(law: ErrorLaw, constants: dict, *, t_valid=10.0, ok=True) -> list[dict]:
    """Calibration points of ``law`` whose errors follow C_q s^p exactly."""
    return [{"value": v, "ok": ok, "t_valid": t_valid,
             "errors": {q: c * v ** law.order for q, c in constants.items()}}
            for v in law.ladder_values()]


def calibration(entries, *, floor=0.0, facts=None, case="c") -> Calibration:
    cal = Calibration(path="(test)")
    engines = {}
    for engine, law, consts, kw in entries:
        engines.setdefault(engine, {})[law.line] = {"order": law.order, "setting": law.setting,
                                                    "points": points(law, consts, **kw)}
    cal.cases[case] = {"facts": facts or {"effective_mass": 0.5, "gap_acceleration": 2.0},
                       "floor": {q: floor for q in ("state", "impact_time", "contact_time", "contact_force")},
                       "engines": engines}
    return cal


RK4 = step_law("rk4", PERIOD, 1000, 4.0, "test")
DOP = tolerance_law("dop853", 1e-10, 1e-12)


def test_the_constant_bounds_every_point_and_the_order_is_fitted():
    pts = points(RK4, {"state": 30.0})
    pts[0]["errors"]["state"] *= 1.5   # a pre-asymptotic coarse point: the constant follows it
    fit = law_fit(pts, "state", 4.0, 0.0)
    assert fit.constant == pytest.approx(1.5 * 30.0, rel=1e-12)
    assert all(fit.predict(v) >= e * (1 - 1e-12) for v, e in fit.points)
    exact = law_fit(points(RK4, {"state": 30.0}), "state", 4.0, 0.0)
    assert exact.fitted["order"] == pytest.approx(4.0, abs=1e-9) and exact.confirmed


def test_points_swamped_by_the_floor_or_failing_are_left_out():
    pts = points(RK4, {"state": 30.0})
    floor = pts[2]["errors"]["state"] / (0.5 * FLOOR_FACTOR)   # the finest point is below 10 × floor
    fit = law_fit(pts, "state", 4.0, floor)
    assert fit.excluded == 1 and len(fit.points) == 2
    pts[0]["ok"] = False
    fit = law_fit(pts, "state", 4.0, floor)
    assert fit.failed == (pts[0]["value"],) and len(fit.points) == 1
    assert law_fit([{**p, "ok": False} for p in pts], "state", 4.0, 0.0).constant is None


def test_tolerance_is_safety_times_both_laws_plus_the_floor():
    cal = calibration([("a", RK4, {"state": 30.0, "impact_time": 4.0}, {}),
                       ("ref", RK4, {"state": 2.0, "impact_time": 1.0}, {})], floor=1e-12)
    d = derive("c", Side("a", {}, RK4), Side("ref", {}, RK4), cal)
    h = PERIOD / 1000
    assert d.tolerances.state_tol == pytest.approx(SAFETY * 32.0 * h ** 4 + FLOOR_SAFETY * 1e-12, rel=1e-12)
    assert d.tolerances.impact_time_tol == pytest.approx(SAFETY * 5.0 * h ** 4 + FLOOR_SAFETY * 1e-12, rel=1e-12)
    assert d.derivations["state_tol"].kind == "law" and "30·h^4" in d.derivations["state_tol"].text
    # no contact phase at calibration: the contact tolerances are unused, and say so
    assert d.derivations["contact_time_tol"].kind in ("law", "unused")


def test_the_law_is_applied_at_the_options_actually_used():
    cal = calibration([("a", DOP, {"state": 500.0}, {}), ("ref", RK4, {"state": 2.0}, {})])
    looser = tolerance_law("dop853", 1e-8, 1e-10)
    d = derive("c", Side("a", {}, looser), Side("ref", {}, RK4), cal)
    assert d.tolerances.state_tol == pytest.approx(SAFETY * (500.0 * 1e-8 + 2.0 * (PERIOD / 1000) ** 4), rel=1e-12)


def test_compliant_windows_follow_the_contact_duration():
    k = stiffness_law("penalty", 1e6)
    duration = lambda m: math.pi * math.sqrt(m / 1e6)  # noqa: E731
    cal = calibration([("soft", k, {"state": 10.0, "impact_time": 5.0}, {}),
                       ("ref", RK4, {"state": 2.0, "impact_time": 1.0}, {})],
                      facts={"effective_mass": 0.5, "gap_acceleration": 3.0})
    d = derive("c", Side("soft", {}, k, duration), Side("ref", {}, RK4), cal)
    t_c = duration(0.5)
    assert d.tolerances.impact_exclusion == pytest.approx(CONTACT_WINDOWS * t_c)
    assert d.tolerances.impact_speed_floor == pytest.approx(SPEED_FLOOR_FACTOR * 3.0 * t_c)
    assert d.tolerances.match_window == pytest.approx(max(MATCH_WINDOW_MIN, 2 * d.tolerances.impact_time_tol,
                                                          2 * d.tolerances.contact_time_tol))
    rigid = derive("c", Side("ref", {}, RK4), Side("ref", {}, RK4), cal)
    assert rigid.tolerances.impact_exclusion == 0.0


def test_the_horizon_is_where_the_laws_were_measured():
    cal = calibration([("a", RK4, {"state": 30.0}, {"t_valid": 40.0}),
                       ("ref", RK4, {"state": 2.0}, {"t_valid": 55.0})])
    assert derive("c", Side("a", {}, RK4), Side("ref", {}, RK4), cal).t_valid == 40.0


def test_by_hand_and_missing_laws():
    cal = calibration([("a", RK4, {"state": 30.0}, {}), ("ref", RK4, {"state": 2.0}, {})])
    d = derive("c", Side("a", {}, RK4), Side("ref", {}, RK4), cal,
               by_hand={"contact_time_tol": (1e-6, "the issue's requirement")})
    assert d.tolerances.contact_time_tol == 1e-6
    assert d.derivations["contact_time_tol"].kind == "by hand" and "requirement" in d.derivations["contact_time_tol"].text
    with pytest.raises(CalibrationError, match="no law 'dop853' of engine 'a'"):
        derive("c", Side("a", {}, DOP), Side("ref", {}, RK4), cal)
    with pytest.raises(CalibrationError, match="no case 'other'"):
        derive("other", Side("a", {}, RK4), Side("ref", {}, RK4), cal)


def test_a_law_no_calibration_run_reproduced_derives_no_tolerance():
    """No calibration run of the engine finished (timed out, crashed): nothing measures its
    error, so no tolerance is derived -- never the floor's instead."""
    cal = calibration([("a", RK4, {"state": 30.0}, {"ok": False}), ("ref", RK4, {"state": 2.0}, {})],
                      floor=1e-12)
    for p in cal.line("c", "a", RK4.line)["points"]:
        p.update(status="ERROR", why=["TIME_LIMIT: timed out after 300 s"], errors={})
    with pytest.raises(Underivable, match=r"a \(rk4\) on case 'c': no calibration run finished \(TIME_LIMIT"):
        derive("c", Side("a", {}, RK4), Side("ref", {}, RK4), cal)
    # runs that finished without reproducing the case measured the engine: derived (and failing)
    for p in cal.line("c", "a", RK4.line)["points"]:
        p.update(status="SUCCESS", why=["1 missed impact"])
    d = derive("c", Side("a", {}, RK4), Side("ref", {}, RK4), cal)
    assert d.tolerances.state_tol > 0
    # ... and the derivation says so, with the finest setting's reason, not "below the floor"
    assert set(d.unreproduced) == {"a"}
    assert "no calibrated setting of a reproduces the case" in d.unreproduced["a"]
    assert f"at the finest, {min(RK4.ladder_values()):.3g}: 1 missed impact" in d.unreproduced["a"]
    assert "a (rk4): no calibrated setting reproduces the case" in d.derivations["state_tol"].text
    # an engine whose errors all sit below the floor is not that: its tolerance is the floor's
    quiet = calibration([("a", RK4, {"state": 1e-30}, {}), ("ref", RK4, {"state": 1e-30}, {})], floor=1e-12)
    d = derive("c", Side("a", {}, RK4), Side("ref", {}, RK4), quiet)
    assert d.tolerances.state_tol == pytest.approx(FLOOR_SAFETY * 1e-12, rel=1e-12)
    assert not d.unreproduced and "below the floor at every calibrated setting" in d.derivations["state_tol"].text


def test_method_parameters_come_from_the_base():
    cal = calibration([("a", RK4, {"state": 30.0}, {}), ("ref", RK4, {"state": 2.0}, {})])
    d = derive("c", Side("a", {}, RK4), Side("ref", {}, RK4), cal, base=Tolerances(alpha=0.05))
    assert d.tolerances.alpha == 0.05 and d.derivations["alpha"].kind == "method"


def test_floor_curves_are_read_up_to_a_time():
    cal = Calibration()
    cal.cases["c"] = {"floor": {"state": {"t": [1.0, 5.0, 9.0], "max": [1e-14, 1e-12, 1e-8]}}}
    assert cal.floor("c", "state", 0.5) == 0.0
    assert cal.floor("c", "state", 6.0) == 1e-12
    assert cal.floor("c", "state") == 1e-8


@given(st.floats(min_value=1e-5, max_value=1.0), st.integers(min_value=4, max_value=10**6))
def test_step_laws_run_at_the_step_they_report(h, steps):
    law = step_law("rk4", PERIOD, steps, 4.0, "test")
    opts = law.options_at(h)
    assert isinstance(opts["steps_per_period"], int) and opts["steps_per_period"] >= 4
    assert law.value_of(opts) == pytest.approx(PERIOD / opts["steps_per_period"], rel=1e-12)
    if h <= PERIOD / 8:  # a rounded step count stays within half a step of the one asked for
        assert abs(PERIOD / law.value_of(opts) - PERIOD / h) <= 0.5 + 1e-9


@given(st.floats(min_value=1e-14, max_value=1e-2), st.floats(min_value=1e-3, max_value=1e3))
def test_tolerance_laws_scale_atol_with_rtol(rtol, ratio):
    law = tolerance_law("dop853", rtol, rtol * ratio)
    opts = law.options_at(rtol / 7.0)
    assert opts["rtol"] == pytest.approx(rtol / 7.0) and opts["atol"] == pytest.approx(rtol * ratio / 7.0)
    lo, mid, hi = law.ladder_values()
    assert lo > mid > hi and mid == rtol   # coarser, the setting, finer


def test_stiffness_ladders_go_stiffer_and_fit_orders_are_exact_on_power_laws():
    lo, mid, hi = stiffness_law("penalty", 1e6).ladder_values()
    assert lo < mid < hi   # convergence is towards large k
    fit = fit_order([1e4, 1e5, 1e6, 1e7], [3.0 * k ** -0.5 for k in (1e4, 1e5, 1e6, 1e7)])
    assert fit["order"] == pytest.approx(-0.5, abs=1e-12) and fit["points"] == 4


def test_case_keys_ignore_the_order_and_spacing_of_sets():
    assert case_key("smooth", ["run.t_end = 8", "a=1"]) == case_key("smooth", ["a=1", "run.t_end=8"]) \
        == "smooth|a=1|run.t_end=8"
    assert case_key("dir/mine.toml") == "mine"
