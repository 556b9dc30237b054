"""The Pinocchio engine against independent solutions of the reference equations.

Stated tolerances (engine at the scenarios' rtol = 1e-10, atol = 1e-12, DOP853):
smooth run, |x_pin - x_ref| <= 1e-8 on every sample up to t = 30 (measured
3e-10); impacting run, the first 20 impact times within 1e-8 (measured <= 3e-10,
event location itself ~1e-13), same constraints, post-impact rates within 1e-6.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mbxval.engines import make_engine
from mbxval.engines.pinocchio import PinocchioChain, PinocchioEngine
from mbxval.engines.plumbing import COMMON_OPTIONS, EngineOptionError
from mbxval.reference import SimulationError, Status, load_scenario, model, paper_parameters, realize
from mbxval.reference.scenario import ScenarioError

SMOOTH_TOL = 1e-8
IMPACT_TIME_TOL = 1e-8


def impacting_scenario(t_end=40.0, **nd_changes):
    """The paper's rods, q1 = 0.75, wall at eta = 2.5; psi0 = (0, 0.6, 2) hits with the tip."""
    nd = paper_parameters(q1=0.75).replace(**nd_changes)
    return load_scenario({"name": "impacting", "nondimensional": nd.as_dict(),
                          "initial": {"psi": [0.0, 0.6, 2.0], "dpsi": [0.0, 0.0, 0.0]},
                          "run": {"t_end": t_end, "dt_out": 0.5}})


def scipy_reference(sc, t_eval, *, rtol=1e-12, atol=1e-13):
    """Independent solution: solve_ivp on the reference rhs, terminal gap events, Eq. 22-23."""
    m, p = model(), sc.params.vector()
    rhs = lambda t, x: np.array(m.rhs(x, t, p)).ravel()  # noqa: E731
    events = []
    if sc.params.has_wall:
        for i in range(3):
            ev = (lambda i: lambda t, x: float(m.gaps(x, p)[0][i]))(i)  # noqa: B023
            ev.terminal, ev.direction = True, -1
            events.append(ev)
    t, x, t_end = sc.t0, sc.x0.copy(), sc.run.t_end
    ts, xs, impacts = [], [], []
    while True:
        todo = t_eval[(t_eval >= t) & (t_eval <= t_end)]
        sol = solve_ivp(rhs, (t, t_end), x, method="DOP853", rtol=rtol, atol=atol,
                        t_eval=todo, events=events or None)
        ts.append(np.asarray(sol.t, float))
        xs.append(np.asarray(sol.y, float).reshape(6, -1).T)
        if sol.status != 1:
            break
        i = next(k for k in range(3) if len(sol.t_events[k]))
        t, x_minus = float(sol.t_events[i][0]), sol.y_events[i][0]
        x = np.array(m.impact[i](x_minus, p)[0]).ravel()
        impacts.append((t, i + 1, x_minus, x))
        t_eval = t_eval[t_eval > t]
    return np.concatenate(ts), np.concatenate(xs), impacts


@pytest.fixture(scope="module")
def smooth():
    sc = load_scenario("smooth")
    return sc, make_engine("pinocchio", sc).simulate()


@pytest.fixture(scope="module")
def impacting():
    sc = impacting_scenario()
    return sc, make_engine("pinocchio", sc).simulate()


def test_smooth_run_matches_scipy_on_reference_rhs(smooth):
    sc, res = smooth
    assert res.status is Status.SUCCESS and not res.impacts
    t, x, _ = scipy_reference(sc, res.t)
    np.testing.assert_array_equal(res.t, t)
    assert res.x.shape == (len(t), 6)
    err = np.abs(res.x - x).max()
    assert err <= SMOOTH_TOL, err
    assert res.t_final == sc.run.t_end
    np.testing.assert_allclose(res.x_final, x[-1], atol=SMOOTH_TOL)


def test_smooth_run_matches_reference_engine(smooth):
    pytest.importorskip("mbxval.engines.reference")
    sc, res = smooth
    ref = make_engine("reference", sc, integrator="dopri5", rtol=1e-12, atol=1e-13).simulate()
    assert np.abs(ref.x - res.x).max() <= SMOOTH_TOL


@pytest.mark.parametrize("integrator,tol,bound", [("rk45", 1e-9, 1e-7), ("radau", 1e-8, 1e-6)])
def test_other_integrators_converge(smooth, integrator, tol, bound):
    sc, res = smooth
    short = dict(t_end=8.0)
    other = make_engine("pinocchio", sc, integrator=integrator, rtol=tol, atol=tol / 100)
    r2 = other.simulate(**short)
    r1 = make_engine("pinocchio", sc).simulate(**short)
    assert r2.stats["integrator"] == integrator
    assert np.abs(r2.x - r1.x).max() <= bound


def test_impacts_match_independent_solution(impacting):
    sc, res = impacting
    assert res.status is Status.SUCCESS
    _, _, ref = scipy_reference(sc, res.t)
    assert len(res.impacts) >= 20 and len(ref) >= 20
    for mine, (t, c, _x_minus, x_plus) in zip(res.impacts[:20], ref[:20]):
        assert mine.constraint == c
        assert abs(mine.t - t) <= IMPACT_TIME_TOL, (mine.t, t)
        np.testing.assert_allclose(mine.dpsi_plus, x_plus[3:], atol=1e-6)
    # events are located far below the integrator error
    assert res.stats["max_event_residual"] <= 1e-12


def test_impacts_match_reference_engine(impacting):
    pytest.importorskip("mbxval.engines.reference")
    sc, res = impacting
    ref = make_engine("reference", sc, integrator="dopri5", rtol=1e-12, atol=1e-13).simulate()
    n = 20
    assert len(ref.impacts) >= n
    np.testing.assert_array_equal(ref.impact_constraints[:n], res.impact_constraints[:n])
    assert np.abs(ref.impact_times[:n] - res.impact_times[:n]).max() <= IMPACT_TIME_TOL


def test_impacts_obey_newton_rule_and_keep_energy(impacting):
    sc, res = impacting
    m, p = model(), sc.params.vector()
    for imp in res.impacts:
        x_minus = np.r_[imp.psi, imp.dpsi_minus]
        x_plus = np.r_[imp.psi, imp.dpsi_plus]
        h, hd_minus, _ = (np.array(a).ravel() for a in m.gaps(x_minus, p))
        _, hd_plus, _ = (np.array(a).ravel() for a in m.gaps(x_plus, p))
        i = imp.constraint - 1
        assert abs(h[i]) <= 1e-9
        assert hd_minus[i] < 0
        assert hd_plus[i] == pytest.approx(-sc.params.e * hd_minus[i], rel=1e-10)
        M = np.array(m.mass_matrix(x_minus, p))
        assert imp.dpsi_plus @ M @ imp.dpsi_plus == pytest.approx(
            imp.dpsi_minus @ M @ imp.dpsi_minus, rel=1e-12)  # e = 1


def test_no_sample_penetrates(impacting):
    sc, res = impacting
    m, p = model(), sc.params.vector()
    h = np.array([np.array(m.gaps(x, p)[0]).ravel() for x in res.x])
    assert h.min() >= -1e-9


def test_advance_restarts_from_a_state(impacting):
    sc, res = impacting
    eng = make_engine("pinocchio", sc)
    x10 = res.x[np.searchsorted(res.t, 10.0)]
    a = eng.advance(x10, 10.0, 12.0)
    b = res.x[np.searchsorted(res.t, 12.0)]
    assert np.abs(a - b).max() <= 1e-8


def test_zeno_sequence_enters_persistent_contact():
    """e = 0.8: the tip's impacts accumulate near t = 50 and it rests on the wall."""
    sc = load_scenario("unequal-rods")
    res = make_engine("pinocchio", sc).simulate()
    assert res.status is Status.SUCCESS
    assert res.contacts and res.contacts[0].constraint == 3
    t_c = res.contacts[0].t_start
    before = [i for i in res.impacts if i.t <= t_c]
    assert len(before) >= 20
    # velocities of the accumulating impacts shrink geometrically by ~e
    m, p = model(), sc.params.vector()
    hd = [float(m.gaps(np.r_[i.psi, i.dpsi_minus], p)[1][2]) for i in before[-10:]]
    ratios = np.array(hd[1:]) / np.array(hd[:-1])
    assert np.all((ratios > 0.6) & (ratios < 0.95)), ratios
    h = np.array([np.array(m.gaps(x, p)[0]).ravel() for x in res.x])
    assert h.min() >= -1e-9
    on_wall = res.t >= t_c
    assert np.abs(h[on_wall, 2]).max() <= 1e-9


def test_accumulation_stops_without_persistent_contact():
    sc = load_scenario("unequal-rods")
    res = make_engine("pinocchio", sc, persistent_contact=False).simulate()
    assert res.status is Status.IMPACT_ACCUMULATION
    assert "constraint 3" in res.message and "t = 50.0" in res.message
    assert 50.0 < res.t_final < 50.1


def test_chain_matches_its_parameters():
    ph = realize(paper_parameters())
    ch = PinocchioChain(ph)
    assert ch.model.nq == ch.model.nv == 3
    assert sum(i.mass for i in ch.model.inertias[1:]) == pytest.approx(sum(ph.mass))
    pos, _ = ch.kinematics(np.zeros(3))
    np.testing.assert_allclose(pos[:, 1], -np.cumsum(ph.length), atol=1e-15)


def test_bad_input():
    sc = load_scenario("smooth")
    with pytest.raises(EngineOptionError, match="pinocchio: option foo: unknown"):
        PinocchioEngine(sc, foo=1)
    with pytest.raises(EngineOptionError, match="pinocchio: option integrator: expected one of dop853"):
        PinocchioEngine(sc, integrator="euler")
    with pytest.raises(EngineOptionError, match="pinocchio: option rtol: must be positive"):
        PinocchioEngine(sc, rtol=-1.0)
    with pytest.raises(EngineOptionError, match="pinocchio: option max_events_per_step"):
        PinocchioEngine(sc, max_events_per_step=0)
    with pytest.raises(EngineOptionError, match="pinocchio: option max_rattle_impacts"):
        PinocchioEngine(sc, max_rattle_impacts=2.5)
    with pytest.raises(EngineOptionError, match="pinocchio: option persistent_contact: expected true"):
        PinocchioEngine(sc, persistent_contact="yes")
    assert issubclass(EngineOptionError, ValueError)
    eng = make_engine("pinocchio", impacting_scenario())
    with pytest.raises(SimulationError, match="penetrates the wall: h3"):
        eng.advance(np.zeros(6), 0.0, 1.0)
    with pytest.raises(SimulationError, match="6 finite numbers"):
        eng.simulate(x0=[0.0, math.nan, 0.0, 0.0, 0.0, 0.0])
    # a non-dimensional set with no rod-chain realisation cannot be built
    nd = paper_parameters().replace(nu23=0.1)
    unreal = load_scenario({"nondimensional": nd.as_dict(), "initial": {"psi": [0, 2, 2]}})
    with pytest.raises(ScenarioError, match="no realization"):
        PinocchioEngine(unreal)


def test_two_points_held_on_a_low_wall():
    """eta = 1.3, no forcing: O4 then O3 come to rest, rod 3 slides flat along the wall
    with both gaps held (a two-row KKT); energy never increases."""
    nd = paper_parameters(q1=0.0, e=0.5, eta=1.3)
    sc = load_scenario({"nondimensional": nd.as_dict(),
                        "initial": {"psi": [-1.07, 1.812, -1.237], "dpsi": [0.599, 0.04, -0.292]},
                        "run": {"t_end": 10.0, "dt_out": 0.01}})
    eng = make_engine("pinocchio", sc, v_stick=1e-4)
    res = eng.simulate()
    assert res.status is Status.SUCCESS
    open_at_end = {c.constraint for c in res.contacts if c.t_end == res.t_final}
    assert open_at_end == {2, 3}
    m, p = model(), nd.vector()
    h = np.array([np.array(m.gaps(x, p)[0]).ravel() for x in res.x])
    assert h.min() >= -1e-9
    both = res.t >= max(c.t_start for c in res.contacts)
    assert np.abs(h[both][:, 1:]).max() <= 1e-9
    assert res.x_final[2] == pytest.approx(-math.pi / 2, abs=1e-8)
    y = eng.to_internal(res.x_final)
    _, lam = eng.chain.constrained_acceleration(res.t_final / eng.alpha, y[:3], y[3:], [1, 2])
    assert np.all(lam > 0)
    E = np.array([float(m.energy(x, t, p)[0]) for t, x in zip(res.t, res.x)])
    assert np.all(np.diff(E) <= 1e-9)


def test_options_are_the_common_set():
    sc = load_scenario("smooth")
    opts = PinocchioEngine(sc, event_tol=1e-11).options
    assert set(opts) == set(COMMON_OPTIONS)
    assert opts["integrator"] == "dop853" and opts["event_tol"] == 1e-11
    assert opts["rtol"] == sc.run.rtol and opts["max_rattle_impacts"] == 20000
    assert opts["gap_tol"] == 1e-9 and opts["persistent_contact"] is True


def test_rattle_guard_stops_a_run_of_shrinking_impacts():
    """The e = 0.8 accumulation of unequal-rods (>= 20 impacts of O4, each slower and sooner,
    before persistent contact) with max_rattle_impacts = 5 stops at the 5th of that run."""
    sc = load_scenario("unequal-rods")
    free = make_engine("pinocchio", sc).simulate()
    t_contact = free.contacts[0].t_start
    res = make_engine("pinocchio", sc, max_rattle_impacts=5).simulate()
    assert res.status is Status.IMPACT_ACCUMULATION
    assert "constraint 3 (point O4)" in res.message and "5 consecutive impacts" in res.message
    assert "max_rattle_impacts" in res.message
    assert res.t_final < t_contact and res.impacts[-1].t == pytest.approx(res.t_final, abs=1e-12)
    assert [i.t for i in res.impacts] == [i.t for i in free.impacts[:len(res.impacts)]]
    # the five are the last five impacts, all of O4, with shrinking intervals and rates
    last = res.impacts[-5:]
    assert {i.constraint for i in last} == {3}
    assert np.all(np.diff(np.diff([i.t for i in last])) < 0)


def test_wall_clock_limit_ends_the_run_with_a_message():
    res = make_engine("pinocchio", impacting_scenario(5.0), wall_clock_limit=1e-9).simulate()
    assert res.status is Status.TIME_LIMIT and res.t_final < 5.0
    assert res.message.startswith("pinocchio: wall-clock limit of 1e-09 s reached at t = ")
    assert "impacts in the last second" in res.message
