"""The physics audit (comparisons.analysis.audit, .energy): each measure on constructed results
with known answers, then the audit of the reference engine on the paper's orbits at round-off.

Constructed results need no engine; the round-off tests run the compiled reference and, for
the simultaneous impact, its flow from a state on the wall (tests/engines/test_contact_rule.py's
geometry)."""
import math

import numpy as np
import pytest
from constructed_results import result  # tests/, on pytest's pythonpath
from contact_formulas import V_PSI, newton, v_scenario

from mbxval.comparisons.analysis.audit import audit_result, e_eff, restitution_errors
from mbxval.comparisons.analysis.energy import energy_balance
from mbxval.engines import make_engine
from mbxval.reference import load_scenario, model
from mbxval.reference.geometry import energy, gap_gradients, gaps
from mbxval.reference.results import ContactPhase, Impact
from mbxval.reference.scenario import scenario_from_params

EPS = np.finfo(float).eps
#: the paper's impacting orbits (its green ones are impact-free) and its hyperchaotic attractor
IMPACTING = ("paper-q07885-blue", "paper-q07885-red", "paper-q07885-table1-6d", "paper-q0750-hyperchaotic")
PAPER_ORBITS = IMPACTING + ("paper-q07885-green",)


def scenario(e=0.8, eta=2.5, q1=0.7885):
    base = load_scenario("impacting-periodic")
    return scenario_from_params(base.params.replace(e=e, eta=eta, q1=q1), base.x0, name="constructed")


def tip_state(sc, depth, dpsi=(0.0, 0.0, 0.0)):
    """Identical rods at one angle a whose tip is ``depth`` inside the wall: 3 cos a = η + depth."""
    a = math.acos((sc.params.eta + depth) / 3.0)
    return np.r_[a, a, a, dpsi]


def on_wall(sc, rates_dir=(1.0, 0.0, 0.0)):
    """A state with the tip on the wall (gap 0) and velocities ``rates_dir`` (some moving in)."""
    return tip_state(sc, 0.0, rates_dir)


# ------------------------------------------------------------------ penetration --

def test_penetration_is_the_deepest_gap_of_each_point_over_samples_records_and_phases():
    sc = scenario()
    depths = [0.0, 0.004, -0.01, 0.002]            # tip depth at the samples (-: above the wall)
    x = np.array([tip_state(sc, d) for d in depths])
    rec = Impact(t=2.5, constraint=3, psi=tip_state(sc, 0.007)[:3], dpsi_minus=np.array([-1.0, 0, 0]),
                 dpsi_plus=np.array([1.0, 0, 0]))
    phase = ContactPhase(t_start=2.9, t_end=3.1, constraint=3)
    a = audit_result(result([0.0, 1.0, 2.0, 3.0], x, [rec], contacts=[phase]), sc, wall="rigid")
    p = a.penetration
    assert p.per_point[:2] == (0.0, 0.0)            # O2, O3 far above the wall
    # the record's configuration is the deepest (0.007), the samples' 0.004
    assert p.max == pytest.approx(0.007, abs=1e-15) and p.at_records == pytest.approx(0.007, abs=1e-15)
    assert p.phases[0]["max"] == pytest.approx(0.002, abs=1e-15) and p.phases[0]["samples"] == 1
    assert p.samples == 4 and p.max_step == 1.0


def test_the_flight_bound_covers_what_coarse_samples_miss():
    """A Δt²/8 bounds an excursion between two samples: the smooth scenario's chain, sampled every
    1e-3 and, coarsely, every Δt (a wall put 1e-3 below its lowest point): at every Δt the
    fine run's lowest gap is no lower than the coarse samples' lowest minus the bound, and the
    bound falls as Δt² (A, the largest gap acceleration, is a property of the motion)."""
    base = load_scenario("smooth")
    fine = make_engine("reference", base).simulate(t_end=12.0, dt_out=1e-3)
    deepest = (1.0 - gaps(base.params.replace(eta=1.0), fine.x)).max()  # of any point, below O1
    sc = scenario_from_params(base.params.replace(eta=deepest + 1e-3), base.x0, name="grazed")
    true_min = gaps(sc.params, fine.x).min()
    per_dt2 = []
    for dt in (0.5, 0.2, 0.05):
        coarse = make_engine("reference", base).simulate(t_end=12.0, dt_out=dt)
        bound = audit_result(coarse, sc, wall="rigid").penetration.flight_bound
        assert true_min >= gaps(sc.params, coarse.x).min() - bound
        per_dt2.append(bound / dt**2)
    assert max(per_dt2) <= 2.0 * min(per_dt2)


def test_compliant_contacts_state_how_well_their_depth_is_sampled():
    """A half-sine contact of depth δ over T_c sampled n times inside: the sampled depth is within
    1 − cos(π/(2(n − 1))) of δ, as stated."""
    sc = scenario()
    delta, tc = 1e-3, 2e-3
    for n_grid in (5, 9, 33):
        t = np.linspace(1.0, 1.0 + tc, n_grid)[1:-1]           # n_grid - 2 samples strictly inside
        t = t + 0.37 * (t[1] - t[0])                            # off the peak's symmetric grid
        t = t[t < 1.0 + tc]
        s = (t - 1.0) / tc
        x = np.array([tip_state(sc, delta * math.sin(math.pi * v)) for v in s])
        tt = np.r_[0.0, t, 2.0]
        xx = np.vstack([tip_state(sc, -0.1), x, tip_state(sc, -0.1)])
        rec = Impact(t=1.0, constraint=3, psi=tip_state(sc, 0.0)[:3], dpsi_minus=np.array([-1.0, 0, 0]),
                     dpsi_plus=np.array([1.0, 0, 0]))
        p = audit_result(result(tt, xx, [rec]), sc, wall="compliant").penetration
        n = len(t)
        assert p.min_samples_per_contact == n
        assert p.underestimate_bound == pytest.approx(1.0 - math.cos(math.pi / (2 * (n - 1))))
        assert delta * (1.0 - p.underestimate_bound) <= p.max <= delta


# ------------------------------------------------- complementarity and tension --

def test_tension_and_lambda_times_gap_in_a_contact_phase():
    sc = scenario()
    t = np.array([1.0, 1.5, 2.0])
    x = np.array([tip_state(sc, d) for d in (0.0, 0.01, 0.0)])
    phase = ContactPhase(t_start=1.0, t_end=2.0, constraint=3, force_t=(1.0, 1.5, 2.0), force=(0.5, 0.3, -0.2))
    a = audit_result(result(t, x, contacts=[phase]), sc, wall="rigid")
    assert a.tension_phases == pytest.approx(0.2)
    assert a.complementarity_phases == pytest.approx(0.3 * 0.01, rel=1e-12)
    # a force sample between samples: the gap interpolated linearly inside the phase
    phase2 = ContactPhase(t_start=1.0, t_end=2.0, constraint=3, force_t=(1.25,), force=(2.0,))
    a2 = audit_result(result(t, x, contacts=[phase2]), sc, wall="rigid")
    assert a2.complementarity_phases == pytest.approx(2.0 * 0.005, rel=1e-9)
    assert a2.tension_phases == 0.0


# ------------------------------------------------------------------ restitution --

def _newton_impact(sc, x, t=1.0, rows=(2,), e=None):
    vp, lam = newton(sc, x, list(rows), sc.params.e if e is None else e)
    return [Impact(t=t, constraint=r + 1, psi=x[:3].copy(), dpsi_minus=x[3:].copy(), dpsi_plus=vp.copy())
            for r in rows], lam


def _mass(sc, x):
    return np.array(model().mass_matrix(x, sc.params.vector()))


def test_a_newton_impact_has_e_eff_e_and_the_rules_energy_loss():
    sc = scenario(e=0.8)
    x = on_wall(sc, (-0.7, 0.2, -0.4))
    imps, lam = _newton_impact(sc, x)
    a = audit_result(result([0.0, 2.0], [x, x], imps), sc, wall="rigid")
    (i,), (g,) = a.impacts, a.instants
    assert i.kind == "impact" and i.e_eff == pytest.approx(0.8, abs=1e-14)
    assert i.percussion == pytest.approx(lam[0], rel=1e-12)
    # one point: (1 - e²)/2 ḣ⁻² / (J M⁻¹ Jᵀ)
    n = gap_gradients(sc.params, x[:3])[2]
    hm = n @ x[3:]
    expected = 0.5 * (1 - 0.8**2) * hm**2 / (n @ np.linalg.solve(_mass(sc, x), n))
    assert g.loss_newton == pytest.approx(expected, rel=1e-12)
    assert g.loss == pytest.approx(float((energy(sc.params, x) - energy(sc.params, np.r_[x[:3], imps[0].dpsi_plus]))[0]),
                                   rel=1e-12)
    assert abs(g.loss_error) < 1e-14 and g.tangential_residual < 1e-14 and g.rule_residual < 1e-14


def test_a_wrong_restitution_and_a_tangential_kick_are_measured():
    sc = scenario(e=0.8)
    x = on_wall(sc, (-0.7, 0.2, -0.4))
    (imp,), _ = _newton_impact(sc, x, e=0.6)           # the engine applied e = 0.6
    n = gap_gradients(sc.params, x[:3])[2]
    kick = np.cross(n, [0.0, 0.0, 1.0])                 # ∇h·kick = 0: a tangential velocity change
    kick *= 0.01 / np.linalg.norm(kick)
    bad = Impact(t=imp.t, constraint=3, psi=imp.psi, dpsi_minus=imp.dpsi_minus, dpsi_plus=imp.dpsi_plus + kick)
    a = audit_result(result([0.0, 2.0], [x, x], [bad]), sc, wall="rigid")
    (i,), (g,) = a.impacts, a.instants
    assert i.e_eff == pytest.approx(0.6, abs=1e-14) and a.restitution_worst == pytest.approx(0.2, abs=1e-14)
    M = _mass(sc, x)
    off = M @ kick - n * (n @ (M @ kick)) / (n @ n)     # M kick off the normal: Eq. 23's residual
    assert g.tangential_residual == pytest.approx(np.linalg.norm(off), rel=1e-9)
    vm, vp = x[3:], bad.dpsi_plus
    newton_vp, _ = newton(sc, x, [2], 0.8)
    lost = 0.5 * vm @ M @ vm - 0.5 * vp @ M @ vp
    assert g.loss_error == pytest.approx(lost - (0.5 * vm @ M @ vm - 0.5 * newton_vp @ M @ newton_vp), rel=1e-9)
    assert restitution_errors(sc.params, [bad]) == pytest.approx([0.2], abs=1e-14)
    assert e_eff(sc.params, bad) == pytest.approx(0.6, abs=1e-14)


def test_a_capture_opens_a_held_phase_and_is_judged_with_e_zero():
    sc = scenario(e=0.8)
    x = on_wall(sc, (-0.7, 0.2, -0.4))
    imps, _ = _newton_impact(sc, x, e=0.0)
    phase = ContactPhase(t_start=1.0, t_end=1.5, constraint=3)
    a = audit_result(result([0.0, 2.0], [x, x], imps, contacts=[phase]), sc, wall="rigid")
    (i,), (g,) = a.impacts, a.instants
    assert i.kind == "capture" and i.e_rule == 0.0 and abs(i.e_eff) < 1e-14
    assert math.isnan(a.restitution_worst)               # no bounce to judge
    assert abs(g.loss_error) < 1e-14                      # the rule's plastic loss
    d = a.to_dict()["restitution"]
    assert d["captures"] == 1 and d["impacts"][0]["kind"] == "capture"


def test_a_compliant_bounce_slower_than_the_contact_can_resolve_is_slow():
    sc = scenario(e=0.8)
    x = on_wall(sc, (-0.7, 0.2, -0.4))
    imps, _ = _newton_impact(sc, x, e=0.5)
    n = gap_gradients(sc.params, x[:3])[2]
    a_gap = float(np.array(model().gap_acceleration(x, 1.0, sc.params.vector())).ravel()[2])
    speed = -(n @ x[3:])
    assert speed > 0
    floor_tc = speed / (2.0 * abs(a_gap))                 # the contact time at which 2 a T_c = speed
    fast = audit_result(result([0.0, 2.0], [x, x], imps), sc, wall="compliant", contact_time=0.5 * floor_tc)
    slow = audit_result(result([0.0, 2.0], [x, x], imps), sc, wall="compliant", contact_time=2.0 * floor_tc)
    assert fast.impacts[0].kind == "impact" and fast.restitution_worst == pytest.approx(0.3, abs=1e-14)
    assert slow.impacts[0].kind == "slow" and math.isnan(slow.restitution_worst)


def test_simultaneous_impact_of_the_reference_satisfies_the_generalised_rule():
    """Rod 3 flat on the wall, O3 and the tip approaching at once: one instant with A = {2, 3}."""
    from mbxval.engines.reference.flow import Flow
    sc = load_scenario("two-point-contact")
    x = np.r_[sc.x0[:3], 0.0, 0.0, 0.0]
    G = gap_gradients(sc.params, x[:3])
    x[4:6] = np.linalg.solve(G[1:, 1:], [-0.6, -0.4])   # O3 and the tip in at 0.6 and 0.4
    flow = Flow(sc.params, x, 0.0)
    span = flow.advance(1e-3)
    res = result([0.0, 1e-3], [x, flow.x], span.impacts)
    a = audit_result(res, sc, wall="rigid")
    (g,) = [g for g in a.instants if g.t == 0.0]
    assert g.constraints == (2, 3)
    # one linear solve (contact_formulas.VELOCITY_TOL) and Λ > 0 on both
    assert g.rule_residual < 1e-12 and g.tangential_residual < 1e-12 and g.min_percussion > 0
    assert abs(g.loss_error) < 1e-12 and a.to_dict()["restitution"]["simultaneous"]


def test_a_negative_percussion_and_a_touching_point_that_does_not_separate_are_caught():
    """The inverted V (O2 and the tip on the wall): the pair impact has Λ_tip < 0, which the rule
    refuses -- an engine that applies it shows tension; the rule's A = {O2} leaves the tip
    separating, and an engine that lets it sink shows a separation violation."""
    sc = v_scenario()
    x = np.r_[V_PSI, 0.0, 0.0, 0.0]
    G = gap_gradients(sc.params, x[:3])
    x[3:5] = np.linalg.solve(G[[0, 2]][:, :2], [-1.0, -0.05])
    vp_pair, lam_pair = newton(sc, x, [0, 2], sc.params.e)
    assert lam_pair[1] < 0
    pair = [Impact(t=0.5, constraint=c, psi=x[:3], dpsi_minus=x[3:], dpsi_plus=vp_pair) for c in (1, 3)]
    a = audit_result(result([0.0, 1.0], [x, x], pair), sc, wall="rigid")
    assert a.tension_impacts == pytest.approx(-lam_pair[1], rel=1e-9)
    vp_one, _ = newton(sc, x, [0], sc.params.e)
    assert G[2] @ vp_one > 0                              # the rule: the tip separates
    good = audit_result(result([0.0, 1.0], [x, x], [Impact(0.5, 1, x[:3], x[3:], vp_one)]), sc, wall="rigid")
    (g,) = good.instants
    assert g.touching == (3,) and g.separation_violation == 0.0 and g.rule_residual < 1e-14
    sink = vp_one - 2.0 * (G[2] @ vp_one) * np.linalg.solve(_mass(sc, x), G[2]) / (
        G[2] @ np.linalg.solve(_mass(sc, x), G[2]))       # the tip's rate flipped into the wall
    bad = audit_result(result([0.0, 1.0], [x, x], [Impact(0.5, 1, x[:3], x[3:], sink)]), sc, wall="rigid")
    assert bad.instants[0].separation_violation == pytest.approx(G[2] @ vp_one, rel=1e-9)


# ------------------------------------------------------------------ energy --

def test_energy_balance_of_a_constructed_path_is_the_analytic_work():
    """ψ = 0 and ψ̇ = (w, 0, 0) held constant: E is constant, so r(t) = −∫ P = −q1 sin(ω1 t)/ω1 w
    + (c1 + c2) w² t.  An impact at t = 5 halves w: its jump (½ w² (1 − ¼), M11 = 1) is the
    impact loss and the balance goes on with the new w."""
    sc = scenario()
    p = sc.params
    t = np.linspace(0.0, 10.0, 1001)
    w = np.where(t < 5.0, 1.0, 0.5)
    x = np.zeros((t.size, 6))
    x[:, 3] = w
    keep = np.abs(t - 5.0) > 1e-12
    imp = Impact(t=5.0, constraint=3, psi=np.zeros(3), dpsi_minus=np.array([1.0, 0, 0]),
                 dpsi_plus=np.array([0.5, 0, 0]))
    bal = energy_balance(p, result(t[keep], x[keep], [imp]), 0.0, 10.0)

    def minus_work(ta, tb, wv):
        return -(p.q1 * wv * (math.sin(p.omega1 * tb) - math.sin(p.omega1 * ta)) / p.omega1) \
            + (p.c1 + p.c2) * wv**2 * (tb - ta)

    expected = np.array([minus_work(0.0, v, 1.0) if v <= 5.0 else minus_work(0.0, 5.0, 1.0) + minus_work(5.0, v, 0.5)
                         for v in bal.t])
    # quintic spline quadrature of q1 ω1-periodic samples 0.01 apart: error ~ q1 ω1⁶ h⁶ / 720 per
    # unit time, ~1e-15 here; 1e-10 is 1e5 times that
    np.testing.assert_allclose(bal.residual, expected, rtol=0, atol=1e-10)
    assert bal.impact_loss == pytest.approx(0.5 * (1.0 - 0.25), rel=1e-14)
    assert bal.forcing_work == pytest.approx(
        p.q1 * (math.sin(p.omega1 * 5.0) + 0.5 * (math.sin(p.omega1 * 10.0) - math.sin(p.omega1 * 5.0))) / p.omega1,
        abs=1e-10)
    assert bal.damper_dissipation == pytest.approx((p.c1 + p.c2) * (5.0 + 0.25 * 5.0), abs=1e-10)
    assert bal.max == pytest.approx(np.abs(expected).max(), abs=1e-10)


def test_energy_balance_on_a_compliant_wall_leaves_out_the_samples_inside_it():
    sc = scenario()
    p = sc.params
    t = np.linspace(0.0, 2.0, 201)
    x = np.array([tip_state(sc, -0.05) for _ in t])
    inside = (t > 0.9) & (t < 1.1)
    x[inside] = tip_state(sc, 0.01, (5.0, 0.0, 0.0))      # an energy no flight law explains
    rigid = energy_balance(p, result(t, x), 0.0, 2.0)
    soft = energy_balance(p, result(t, x), 0.0, 2.0, compliant=True)
    assert rigid.max > 1.0                                  # the rigid reading sees the jump
    assert soft.max < 1e-12 and not np.isin(t[inside], soft.t).any()


# ----------------------------------------------------- the reference at round-off --

@pytest.fixture(scope="module")
def paper_audits():
    out = {}
    for name in PAPER_ORBITS:
        sc = load_scenario(name, ["run.t_end=60"])
        res = make_engine("reference", sc).simulate(dt_out=sc.step)
        out[name] = (sc, res, audit_result(res, sc))
    return out


@pytest.mark.parametrize("name", IMPACTING)
def test_reference_restitution_is_e_to_round_off(paper_audits, name):
    """The reference's map gives ḣ⁺ = −e ḣ⁻ exactly in exact arithmetic (Eq. 20-23); in floating
    point ψ̇⁺ = ψ̇⁻ + Λ M⁻¹ n carries a relative error of a few ε per component (the adjugate
    solve of M, ~30 operations, times cond(M)), and the audit's ḣ = ∇h·ψ̇ adds 3ε: so
    |e_eff − e| <= 64 cond(M) ε Σ_k |∇h_k| (|ψ̇⁻_k| + |ψ̇⁺_k|) / |ḣ⁻| per impact (~1e-12 at most on
    the paper's impacts, |ḣ⁻| ~ 1), and the worst is within the issue's 1e-12."""
    sc, res, a = paper_audits[name]
    assert a.impacts and all(i.kind == "impact" for i in a.impacts)
    for imp, ia in zip(res.impacts, a.impacts):
        n = gap_gradients(sc.params, imp.psi)[imp.constraint - 1]
        cond = np.linalg.cond(_mass(sc, np.r_[imp.psi, imp.dpsi_minus]))
        bound = 64 * cond * EPS * np.abs(n) @ (np.abs(imp.dpsi_minus) + np.abs(imp.dpsi_plus)) / abs(ia.hdot_minus)
        assert abs(ia.e_eff - sc.params.e) <= bound
    assert a.restitution_worst <= 1e-12
    # e = 1: the rule loses nothing.  The audit's loss −½ Δψ̇ᵀ M (ψ̇⁺ + ψ̇⁻) carries the records'
    # rounding, a few ε |Δψ̇| |M (ψ̇⁺ + ψ̇⁻)|, and the rule's −(wΛ + ½ΛDΛ) a few ε w²/D: 16 ε each
    for imp, g in zip(res.impacts, a.instants):
        vm, vp = imp.dpsi_minus, imp.dpsi_plus
        M = _mass(sc, np.r_[imp.psi, vm])
        n = gap_gradients(sc.params, imp.psi)[imp.constraint - 1]
        scale = np.linalg.norm(vp - vm) * np.linalg.norm(M @ (vp + vm)) + (n @ vm) ** 2 / (n @ np.linalg.solve(M, n))
        assert abs(g.loss_error) <= 16 * EPS * scale


@pytest.mark.parametrize("name", IMPACTING)
def test_reference_keeps_out_of_the_wall_and_never_pulls(paper_audits, name):
    """Events are located to event_tol in time, so a record's gap is within |ḣ⁻| event_tol of 0,
    plus the gap's own rounding (a sum of three terms up to η: 4ε η); samples in flight are
    outside the wall; no contact phase on these orbits, and Λ > 0 at every impact."""
    sc, res, a = paper_audits[name]
    speed = max(abs(i.hdot_minus) for i in a.impacts)
    assert a.penetration.max <= speed * sc.run.event_tol + 4 * EPS * sc.params.eta
    assert not res.contacts and a.tension_phases == 0.0 and a.tension_impacts == 0.0
    assert min(g.min_percussion for g in a.instants) > 0


@pytest.mark.parametrize("name", ["paper-q07885-blue", "paper-q07885-green"])
def test_reference_energy_residual_is_its_rk4_error(paper_audits, name):
    """The balance residual of the reference is RK4's own error in flight: it falls as h⁴ (the
    residual at N and 2N steps per period in a ratio of 16, within a factor 2 for the next
    order's share), and Richardson's estimate from the pair, 16/15 |r(N) − r(2N)|, is its value
    within the same factor: the audit adds nothing of its own (its quadrature is O(h⁶); a wrong
    power of the forcing or the dampers would leave a residual that does not fall with h)."""
    sc, res, a = paper_audits[name]
    fine_sc = load_scenario(name, ["run.t_end=60", "run.steps_per_period=2000"])
    fine = audit_result(make_engine("reference", fine_sc).simulate(dt_out=fine_sc.step), fine_sc)
    r1, r2 = a.balance.max, fine.balance.max
    assert 8.0 <= r1 / r2 <= 32.0
    estimate = 16.0 / 15.0 * abs(a.balance.final - fine.balance.final)
    assert 0.5 <= abs(a.balance.final) / estimate <= 2.0
