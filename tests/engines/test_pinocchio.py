"""The Pinocchio engine against independent solutions of the reference equations.

Tolerances, by kind (tests/conftest.py), the engine at the scenarios' rtol = 1e-10, atol =
1e-12 (DOP853):

* agreement of two integrations (smooth samples, impact times and post-impact rates, a
  restart): the sum of the solvers' errors, each estimated a posteriori -- Pinocchio's
  25/24 |run(τ) - run(τ/100)| (DOP853's global error ~ τ^q, q >= 0.7: test_oracle.py), the
  independent solution's as its distance to the converged reference engine plus that one's
  own (:data:`mbxval.engines.reference.CONVERGED` against CONVERGED_CHECK: error <= E/4) --
  plus FLOOR_SAFETY × the run's arithmetic floor (the reference's spread over its arithmetic
  variants, measured here; these tolerances are far below 1e-6).  Measured: Pinocchio's own
  error, 2.8e-10 on the smooth samples and 3.1e-10 on the impact times, is all of it;
* impact states against the reference model: located to event_tol, the rates and the energy
  to the agreement of the two models (the crosscheck's tolerance, 1e-12 relative, between
  Pinocchio's and the reference's M and gap Jacobians) plus round-off;
* penetration and held gaps: the engine's contract, ``gap_tol`` (no gap below -gap_tol; held
  gaps projected back once they drift by 0.1 gap_tol);
* other integrators: their errors against the yardstick scale with their tolerances
  (proportionality, a ratio of at least 100^0.7 per factor 100).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mbxval.comparisons.analysis.crosscheck import tolerance as crosscheck_tolerance
from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.pinocchio import PinocchioChain, PinocchioEngine
from mbxval.engines.plumbing import COMMON_OPTIONS, GAP_TOL, EngineOptionError
from mbxval.engines.reference import CONVERGED, CONVERGED_CHECK
from mbxval.reference import SimulationError, Status, load_scenario, model, paper_parameters, realize
from mbxval.reference.scenario import ScenarioError

pytestmark = pytest.mark.pinocchio

EPS = float(np.finfo(float).eps)
#: DOP853 at rtol τ against τ/100: error(τ) <= 25/24 |run(τ) - run(τ/100)|
ADAPTIVE_FACTOR = 25 / 24
#: Pinocchio's and the reference's models agree to this, relative (the crosscheck's tolerance)
MODELS_AGREE = max(crosscheck_tolerance("pinocchio", q) for q in ("mass_matrix", "gap_gradients", "gaps"))


def finer(sc, **simulate):
    """Pinocchio's run at a hundredth of the scenario's tolerances: its error estimate's
    partner (module docstring)."""
    return make_engine("pinocchio", sc, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100).simulate(**simulate)


#: the converged reference (CONVERGED, rtol 1e-13) against CONVERGED_CHECK (rtol 1e-12): its error
#: is at most E/4 (the law q >= 0.7 over a factor 10: a ratio of at least 10^0.7 = 5)
CONVERGED_FACTOR = 1 / 4


def rates(result, n=None) -> np.ndarray:
    """Post-impact rates of the first n impacts, (n, 3)."""
    return np.array([i.dpsi_plus for i in result.impacts[:n]]).reshape(-1, 3)


def converged(sc, **simulate):
    """The converged reference (the yardstick) and its error bound (CONVERGED_FACTOR × its
    distance to CONVERGED_CHECK), per quantity: samples, impact times, post-impact rates."""
    c = make_engine("reference", sc, **CONVERGED).simulate(**simulate)
    k = make_engine("reference", sc, **CONVERGED_CHECK).simulate(**simulate)
    err = {"x": CONVERGED_FACTOR * float(np.abs(c.x - k.x).max()),
           "impacts": CONVERGED_FACTOR * float(np.abs(c.impact_times - k.impact_times).max(initial=0.0)),
           "rates": CONVERGED_FACTOR * float(np.abs(rates(c) - rates(k)).max(initial=0.0))}
    return c, err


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


@pytest.mark.tight
def test_smooth_run_matches_scipy_on_reference_rhs(smooth):
    """Against solve_ivp (DOP853, rtol 1e-12) on the reference rhs: within the two solvers'
    errors plus the floor (module docstring)."""
    sc, res = smooth
    assert res.status is Status.SUCCESS and not res.impacts
    t, x, _ = scipy_reference(sc, res.t)
    np.testing.assert_array_equal(res.t, t)
    assert res.x.shape == (len(t), 6)
    conv, conv_err = converged(sc)
    floor = arithmetic_spread(sc, CONVERGED)["x"]
    tol = (ADAPTIVE_FACTOR * np.abs(finer(sc).x - res.x).max()                   # Pinocchio's
           + np.abs(x - conv.x).max() + conv_err["x"]                           # solve_ivp's
           + FLOOR_SAFETY * floor)
    err = np.abs(res.x - x).max()
    print(f"pinocchio vs solve_ivp: {err:.3g}, derived {tol:.3g}")
    assert err <= tol, (err, tol)
    assert res.t_final == sc.run.t_end
    np.testing.assert_allclose(res.x_final, x[-1], rtol=0, atol=tol)


@pytest.mark.tight
def test_smooth_run_matches_reference_engine(smooth):
    """Against the reference engine's DOPRI5 at rtol 1e-12: the two errors plus the floor."""
    pytest.importorskip("mbxval.engines.reference")
    sc, res = smooth
    ref = make_engine("reference", sc, integrator="dopri5", rtol=1e-12, atol=1e-13).simulate()
    conv, conv_err = converged(sc)
    tol = (ADAPTIVE_FACTOR * np.abs(finer(sc).x - res.x).max()
           + np.abs(ref.x - conv.x).max() + conv_err["x"]
           + FLOOR_SAFETY * arithmetic_spread(sc, CONVERGED)["x"])
    assert np.abs(ref.x - res.x).max() <= tol


@pytest.mark.parametrize("integrator,tol", [("rk45", 1e-9), ("radau", 1e-8)])
def test_other_integrators_converge(integrator, tol):
    """SciPy's RK45 and Radau through the engine converge to the yardstick like their
    tolerances: a hundredth of the tolerance divides the error by at least 100^0.7 = 25 (the
    proportionality every error-controlled law here assumes), from errors far above the
    yardstick's own (~1e-12)."""
    sc = load_scenario("smooth")
    short = dict(t_end=8.0)
    conv, conv_err = converged(sc, **short)
    errs = []
    for rtol in (tol, tol / 100):
        r = make_engine("pinocchio", sc, integrator=integrator, rtol=rtol, atol=rtol / 100).simulate(**short)
        assert r.stats["integrator"] == integrator
        errs.append(np.abs(r.x - conv.x).max())
    assert errs[1] > 10 * conv_err["x"], (errs, conv_err)
    assert errs[0] / errs[1] >= 100**0.7, errs


@pytest.mark.tight
def test_impacts_match_independent_solution(impacting):
    """The first 20 impacts: times and post-impact rates against solve_ivp with terminal
    events, within the two solvers' errors plus the floor (module docstring)."""
    sc, res = impacting
    assert res.status is Status.SUCCESS
    _, _, ref = scipy_reference(sc, res.t)
    n = 20
    assert len(res.impacts) >= n and len(ref) >= n
    fine = finer(sc)
    conv, conv_err = converged(sc)
    floor = arithmetic_spread(sc, CONVERGED)
    times = np.array([t for t, *_ in ref[:n]])
    theirs = np.array([x_plus[3:] for *_, x_plus in ref[:n]])
    mine = rates(res, n)
    tol_t = (ADAPTIVE_FACTOR * np.abs(fine.impact_times[:n] - res.impact_times[:n]).max()   # Pinocchio's
             + np.abs(times - conv.impact_times[:n]).max() + conv_err["impacts"]            # solve_ivp's
             + FLOOR_SAFETY * floor["impacts"])
    tol_v = (ADAPTIVE_FACTOR * np.abs(rates(fine, n) - mine).max()
             + np.abs(theirs - rates(conv, n)).max() + conv_err["rates"]
             + FLOOR_SAFETY * floor["x"])
    assert [i.constraint for i in res.impacts[:n]] == [c for _, c, _, _ in ref[:n]]
    print(f"impact times {np.abs(res.impact_times[:n] - times).max():.3g} (derived {tol_t:.3g}), "
          f"rates {np.abs(mine - theirs).max():.3g} (derived {tol_v:.3g})")
    assert np.abs(res.impact_times[:n] - times).max() <= tol_t
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=tol_v)
    # events are located to event_tol (the engine's time residual |h / ḣ| at its events)
    assert res.stats["max_event_residual"] <= sc.run.event_tol


@pytest.mark.tight
def test_impacts_match_reference_engine(impacting):
    """Against the reference engine's DOPRI5 at rtol 1e-12: the two errors plus the floor."""
    pytest.importorskip("mbxval.engines.reference")
    sc, res = impacting
    ref = make_engine("reference", sc, integrator="dopri5", rtol=1e-12, atol=1e-13).simulate()
    n = 20
    assert len(ref.impacts) >= n
    np.testing.assert_array_equal(ref.impact_constraints[:n], res.impact_constraints[:n])
    conv, conv_err = converged(sc)
    tol = (ADAPTIVE_FACTOR * np.abs(finer(sc).impact_times[:n] - res.impact_times[:n]).max()
           + np.abs(ref.impact_times[:n] - conv.impact_times[:n]).max() + conv_err["impacts"]
           + FLOOR_SAFETY * arithmetic_spread(sc, CONVERGED)["impacts"])
    assert np.abs(ref.impact_times[:n] - res.impact_times[:n]).max() <= tol


@pytest.mark.tight
def test_impacts_obey_newton_rule_and_keep_energy(impacting):
    """At every impact of the engine, with the reference model: located on the wall (to
    event_tol in time: |h| <= |ḣ| event_tol, plus the models' disagreement on h); Eq. 22 and
    the kinetic energy (e = 1) to the models' agreement (MODELS_AGREE relative: Pinocchio's
    impulse law holds in its own M and Jacobian, which are the reference's to that) plus the
    round-off of the quantities here (100 EPS)."""
    sc, res = impacting
    m, p = model(), sc.params.vector()
    agree = MODELS_AGREE + 100 * EPS
    eta_scale = sc.params.eta + 1.0 + sc.params.lambda2 + sc.params.lambda3
    for imp in res.impacts:
        x_minus = np.r_[imp.psi, imp.dpsi_minus]
        x_plus = np.r_[imp.psi, imp.dpsi_plus]
        h, hd_minus, grad = (np.array(a) for a in m.gaps(x_minus, p))
        h, hd_minus = h.ravel(), hd_minus.ravel()
        _, hd_plus, _ = (np.array(a).ravel() for a in m.gaps(x_plus, p))
        i = imp.constraint - 1
        assert abs(h[i]) <= abs(hd_minus[i]) * sc.run.event_tol + agree * eta_scale
        assert hd_minus[i] < 0
        rate_scale = np.abs(grad[i]).sum() * max(np.abs(imp.dpsi_minus).max(), np.abs(imp.dpsi_plus).max())
        assert hd_plus[i] == pytest.approx(-sc.params.e * hd_minus[i], abs=agree * rate_scale)
        M = np.array(m.mass_matrix(x_minus, p))
        assert imp.dpsi_plus @ M @ imp.dpsi_plus == pytest.approx(
            imp.dpsi_minus @ M @ imp.dpsi_minus, rel=2 * agree)  # e = 1: T in either M, to MODELS_AGREE


@pytest.mark.tight
def test_no_sample_penetrates(impacting):
    """The engine's contract: no gap below -gap_tol (plumbing.GAP_TOL)."""
    sc, res = impacting
    m, p = model(), sc.params.vector()
    h = np.array([np.array(m.gaps(x, p)[0]).ravel() for x in res.x])
    assert h.min() >= -GAP_TOL


@pytest.mark.tight
def test_advance_restarts_from_a_state(impacting):
    """A restart from the run's state at t = 10 solves the same problem from there as the run
    did: the two differ by at most the sum of their errors over [10, 12] (twice the restart's
    estimate, 25/24 |run(τ) - run(τ/100)|), plus the floor."""
    sc, res = impacting
    eng = make_engine("pinocchio", sc)
    x10 = res.x[np.searchsorted(res.t, 10.0)]
    a = eng.advance(x10, 10.0, 12.0)
    b = res.x[np.searchsorted(res.t, 12.0)]
    own = np.abs(make_engine("pinocchio", sc, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100).advance(x10, 10.0, 12.0)
                 - a).max()
    tol = 2 * ADAPTIVE_FACTOR * own + FLOOR_SAFETY * arithmetic_spread(sc, CONVERGED, t_end=12.0)["x"]
    assert np.abs(a - b).max() <= tol, (np.abs(a - b).max(), tol)


@pytest.mark.tight
def test_zeno_sequence_enters_persistent_contact():
    """e = 0.8: the tip's impacts accumulate near t = 50 and it rests on the wall."""
    sc = load_scenario("unequal-rods")
    res = make_engine("pinocchio", sc).simulate()
    assert res.status is Status.SUCCESS
    assert res.contacts and res.contacts[0].constraint == 3
    t_c = res.contacts[0].t_start
    before = [i for i in res.impacts if i.t <= t_c]
    assert len(before) >= 20
    # velocities of the accumulating impacts shrink geometrically by ~e = 0.8 (Newton's rule),
    # the ratio moved by the free gap acceleration's change between bounces (the forcing): a
    # window around e that excludes both no shrinking (1) and a plastic rule
    m, p = model(), sc.params.vector()
    hd = [float(m.gaps(np.r_[i.psi, i.dpsi_minus], p)[1][2]) for i in before[-10:]]
    ratios = np.array(hd[1:]) / np.array(hd[:-1])
    assert np.all((ratios > 0.6) & (ratios < 0.95)), ratios
    h = np.array([np.array(m.gaps(x, p)[0]).ravel() for x in res.x])
    assert h.min() >= -GAP_TOL                       # the engine's contract (gap_tol)
    on_wall = res.t >= t_c
    assert np.abs(h[on_wall, 2]).max() <= GAP_TOL    # held: projected once it drifts by 0.1 gap_tol


def test_accumulation_stops_without_persistent_contact():
    sc = load_scenario("unequal-rods")
    res = make_engine("pinocchio", sc, persistent_contact=False).simulate()
    assert res.status is Status.IMPACT_ACCUMULATION
    assert "constraint 3" in res.message and "t = 50.0" in res.message
    assert 50.0 < res.t_final < 50.1


@pytest.mark.tight
def test_chain_matches_its_parameters():
    """Masses summed and the hanging chain's joints: sums of a few terms, to their round-off
    (16 EPS of the sum)."""
    ph = realize(paper_parameters())
    ch = PinocchioChain(ph)
    assert ch.model.nq == ch.model.nv == 3
    assert sum(i.mass for i in ch.model.inertias[1:]) == pytest.approx(sum(ph.mass), rel=16 * EPS)
    pos, _ = ch.kinematics(np.zeros(3))
    np.testing.assert_allclose(pos[:, 1], -np.cumsum(ph.length), rtol=0, atol=16 * EPS * sum(ph.length))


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


@pytest.mark.tight
def test_two_points_held_on_a_low_wall():
    """eta = 1.3, no forcing: O4 then O3 come to rest, rod 3 slides flat along the wall
    with both gaps held (a two-row KKT); energy never increases.

    Gaps: the engine's contract (gap_tol).  Rod 3 flat: h3 - h2 = -λ3 cos ψ3, so |ψ3 + π/2| <=
    (|h2| + |h3|) / λ3 at the final state (plus the gaps' round-off).  Energy: dE/dt = -damping
    power <= 0 along the exact motion; the samples' E may rise by at most twice the states'
    error (25/24 |run(τ) - run(τ/100)|) times max |∂E/∂x| over the samples."""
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
    assert h.min() >= -GAP_TOL
    both = res.t >= max(c.t_start for c in res.contacts)
    assert np.abs(h[both][:, 1:]).max() <= GAP_TOL
    hf = np.array(m.gaps(res.x_final, p)[0]).ravel()
    flat = (abs(hf[1]) + abs(hf[2])) / nd.lambda3 + 16 * EPS * (nd.eta + 1 + nd.lambda2 + nd.lambda3)
    assert res.x_final[2] == pytest.approx(-math.pi / 2, abs=flat)
    y = eng.to_internal(res.x_final)
    _, lam = eng.chain.constrained_acceleration(res.t_final / eng.alpha, y[:3], y[3:], [1, 2])
    assert np.all(lam > 0)
    E = np.array([float(m.energy(x, t, p)[0]) for t, x in zip(res.t, res.x)])
    fine = make_engine("pinocchio", sc, v_stick=1e-4, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100).simulate()
    assert [c.constraint for c in fine.contacts] == [c.constraint for c in res.contacts]
    state_err = ADAPTIVE_FACTOR * np.abs(fine.x - res.x).max()
    grad_E = m.energy.jacobian()   # (x, t, p, outputs) -> ∂E/∂x first
    dE_dx = max(np.abs(np.array(grad_E(x, t, p, 0, 0, 0)[0]).ravel()).sum() for t, x in zip(res.t, res.x))
    assert np.all(np.diff(E) <= 2 * state_err * dE_dx), (np.diff(E).max(), state_err, dE_dx)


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
    assert res.t_final < t_contact and res.impacts[-1].t == res.t_final    # stopped at that impact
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


def test_capabilities_declare_multi_contact():
    caps = PinocchioEngine.capabilities
    assert caps.persistent_contact and caps.multi_contact
    assert caps.to_dict()["multi_contact"] is True


def test_held_set_function_gives_the_rules_set():
    """The engine's own complementarity solve over the touching points (``held_set``, in its
    internal coordinates and time) at states of two-point-contact: the set the contact rule's
    LCP has there (tests/engines/test_contact_rule.py: {O3, tip} before O3's release near
    0.828, the tip alone after), with a positive margin."""
    from mbxval.engines.pinocchio.contact import Units, held_set
    sc = load_scenario("two-point-contact")
    eng = make_engine("pinocchio", sc)
    res = eng.simulate()
    units = Units.of(eng.chain)
    (o3,) = [c for c in res.contacts if c.constraint == 2]
    p = sc.params.vector()
    for t in (0.2, 0.6, 2.0, 4.0):
        x = res.x[np.searchsorted(res.t, t)]
        y = eng.to_internal(x)
        h = np.array(model().gaps(x, p)[0]).ravel()
        touching = [k for k in range(3) if abs(h[k]) <= GAP_TOL]
        hs = held_set(eng.chain, t / eng.alpha, y[:3], y[3:], touching, units)
        assert list(hs.rows) == ([1, 2] if t < o3.t_end else [2]) and hs.margin > 0
