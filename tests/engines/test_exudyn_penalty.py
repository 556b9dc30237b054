"""The Exudyn penalty wall (exudyn-penalty: a compliant wall, restitution-matched): its contact
law on Exudyn's markers, its k^(-1/2) convergence to the rigid wall, its contact records and
restitution, and its contact phases on the built-in contact scenarios against the rigid
reference engine.

Scenarios: ``unequal-rods`` (e = 0.8, run to 20 s = 69.77: the tip rests on [50.06, 53.92]
and [62.00, 65.28]), ``unequal-rods-collapse`` (e = 0.9: ~120 collapse impacts, rest on
[6.075, 8.280], lift-off), ``two-point-contact`` (O3 and the tip rest together from t = 0,
O3 lifts off at 0.828, the tip at 5.445, rests again from 7.676); the rigid yardstick is the
reference engine.

Tolerances, by kind (tests/conftest.py): the penalty wall's contact laws (the contact-time
bound, the k^(-1/2) law with the constant measured here, the rest force within h max|dΛ/dt|,
the contact's duration T_c, the 1-DOF loading depth, the non-contact forces acting during
T_c); the force law on the markers to round-off (k · EPS · scale).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mbxval.comparisons.analysis.calibration import fit_order
from mbxval.comparisons.analysis.derivation import SAFETY
from mbxval.engines import make_engine
from mbxval.engines.exudyn.engines import ExudynMinimalEngine, ExudynPenaltyEngine
from mbxval.reference.model import model
from mbxval.reference.params import paper_parameters
from mbxval.reference.results import Status
from mbxval.reference.scenario import load_scenario

pytestmark = pytest.mark.exudyn

SCENARIOS = ("unequal-rods-collapse", "two-point-contact", "unequal-rods")
DT_OUT = 0.1
EPS = float(np.finfo(float).eps)


def scenario(name):
    return load_scenario(name)


def t_end(name):
    sc = scenario(name)
    return 20.0 * sc.scaling.alpha1 if name == "unequal-rods" else sc.run.t_end


def impacting(t_end=40.0, steps=1000, psi=(0.0, 0.6, 2.0), dpsi=(0.0, 0.0, 0.0), **nd):
    """The paper's rods (q1 = 0.75, c = 0.1, eta = 2.5, e = 1) from psi: first impact t = 1.26."""
    params = paper_parameters(**{"q1": 0.75, **nd})
    return load_scenario({"name": "impacting", "nondimensional": params.as_dict(),
                          "initial": {"psi": list(psi), "dpsi": list(dpsi)},
                          "run": {"t_end": t_end, "dt_out": 0.1, "steps_per_period": steps}})


@pytest.fixture(scope="module")
def yardstick():
    """The rigid runs of the contact scenarios (the reference engine)."""
    return {name: make_engine("reference", scenario(name)).simulate(t_end=t_end(name), dt_out=DT_OUT)
            for name in SCENARIOS}


# ----------------------------------------------------------- the force law, one contact --

def penalty_convergence(sc, stiffnesses, rigid):
    """First-impact time error and post-impact state error of exudyn-penalty against ``rigid``:
    the penalty run's time of maximum penetration on the rigid run's first impact constraint, and
    the states half way to the rigid run's second impact (at most one unit after), both O(k^(-1/2))."""
    res = rigid.simulate(dt_out=0.0)
    first = res.impacts[0]
    nxt = res.impacts[1].t if len(res.impacts) > 1 else first.t + 2.0
    t_c = first.t + min(0.5 * (nxt - first.t), 1.0)
    x_rigid = rigid.simulate(t_end=t_c, dt_out=0.0).x_final
    out = []
    for k in stiffnesses:
        r = ExudynPenaltyEngine(sc, stiffness=k).simulate(t_end=t_c, dt_out=0.0)
        mine = [i for i in r.impacts if i.constraint == first.constraint]
        assert mine and not r.stats.get("open_contacts", 0), f"k = {k:g}: the first contact has not ended"
        out.append({"stiffness": k, "constraint": first.constraint, "impact_time_error": abs(mine[0].t - first.t),
                    "state_error": float(np.max(np.abs(r.x_final - x_rigid)))})
    return out


def test_penalty_converges_like_k_to_the_minus_half():
    """First contact: time of maximum penetration and the state one time unit later, against
    the rigid impact; the slope of log(error) vs log(k) is the law's -1/2 (the contact time
    π/2 sqrt(m*/k) (1 + 1/e)), to 0.05: the next term of the error, O(1/k), moves the slope of a
    fit over k = 1e4 .. 1e7 by at most 10^-2 / 10^-1.5 ≈ 0.03 (a relative term k^(-1/2) at k = 1e4)."""
    sc = impacting(3.0)
    res = penalty_convergence(sc, [1e4, 1e5, 1e6, 1e7], rigid=ExudynMinimalEngine(sc))
    ks = [r["stiffness"] for r in res]
    assert abs(fit_order(ks, [r["impact_time_error"] for r in res])["order"] + 0.5) < 0.05
    assert abs(fit_order(ks, [r["state_error"] for r in res])["order"] + 0.5) < 0.05
    assert res[-1]["impact_time_error"] < 1e-3 and res[-1]["state_error"] < 1e-3
    assert all(r["constraint"] == 3 for r in res)


@pytest.mark.tight
def test_penalty_force_is_the_contact_law_on_exudyn_markers():
    """The symbolic force law on the tree == sum over penetrating points of N_k * dy_k/dtheta
    with y_k, y_k' and dy_k/dtheta from Exudyn's markers; N = k d in, e^2 k d out: to the
    round-off of the difference of the two right-hand sides and of the markers' law (~100
    operations): 100 EPS of the largest of them."""
    sc = impacting(e=0.6)
    pen, mi = ExudynPenaltyEngine(sc, stiffness=1e5), ExudynMinimalEngine(sc)
    kp, e2, l1 = pen.stiffness_physical, 0.36, sc.scaling.l1
    rng = np.random.default_rng(8)
    hits = 0
    for _ in range(40):
        x = np.r_[rng.uniform(-0.6, 0.6, 3), rng.normal(0.0, 1.0, 3)]
        pen.stepper.set_state(x, 0.3)
        mi.stepper.set_state(x, 0.3)
        rhs_pen, rhs_mi = pen.stepper.mass_and_rhs()[1], mi.stepper.mass_and_rhs()[1]
        extra = rhs_pen - rhs_mi
        g, gd = mi.stepper.gap_values(), mi.stepper.gap_rates()
        want = np.zeros(3)
        for k in range(3):
            if g[k] < 0:
                hits += 1
                want += -kp * g[k] * l1 * (1.0 if gd[k] < 0 else e2) * mi.stepper.normal(k)
        scale = max(1.0, np.abs(rhs_pen).max(), np.abs(rhs_mi).max(), np.abs(want).max())
        assert np.max(np.abs(extra - want)) <= 100 * EPS * scale
    assert hits > 10


def test_penalty_contact_record_and_restitution():
    """e = 0.8: across a stiff contact the normal velocity comes out at -e times the inflow.

    The wall's loading (k) and unloading (e² k) restitute e exactly for the contact alone; the
    other forces act over its duration T_c (``max_contact_time``) and change the normal rate by
    at most |ḧ_free| T_c (the free gap acceleration at the touch, Eq. 36; SAFETY × that for its
    change over the contact), so |e_eff - e| <= SAFETY |ḧ_free| T_c / |ḣ⁻|.  The deepest
    penetration is the loading's, |ḣ⁻| sqrt(m*/k) = (2/π) |ḣ⁻| T_c / (1 + 1/e) (T_c = (π/2)
    sqrt(m*/k) (1 + 1/e)), within SAFETY for the same forces."""
    sc = impacting(2.0, e=0.8)
    eng = ExudynPenaltyEngine(sc, stiffness=1e7)
    r = eng.simulate(dt_out=0.0)
    assert r.impacts and r.impacts[0].constraint == 3
    a = r.impacts[0]
    # gap rates at first touch and at separation (Exudyn's marker velocities)
    mi = ExudynMinimalEngine(sc)
    _, gd_in = mi.gaps(np.r_[a.psi, a.dpsi_minus])
    _, gd_out = mi.gaps(np.r_[a.psi, a.dpsi_plus])
    tc = r.stats["max_contact_time"]
    x_in = np.r_[a.psi, a.dpsi_minus]
    hdd = abs(float(np.array(model().gap_acceleration(x_in, a.t, sc.params.vector())).ravel()[2]))
    assert gd_out[2] / gd_in[2] == pytest.approx(-0.8, abs=SAFETY * hdd * tc / abs(gd_in[2]))
    depth = 2 / math.pi * abs(gd_in[2]) * tc / (1 + 1 / 0.8)
    assert 0 < r.stats["max_penetration"] <= SAFETY * depth


# ------------------------------------------------------------------ exudyn-penalty --

def contact_time_bound(result, e):
    """The k-dependent bound on the penalty wall's contact times (derived, not fitted):
    t -> T_c (n(t) + e/(1-e)).

    Each penalty contact holds its point in the wall for its duration T_c = T (1 + 1/e)
    (T = (π/2) sqrt(m*/k), loading then unloading) where the rigid wall takes no time, so
    every later event is shifted by at most the sum of the durations of the contacts before
    it, n(t) T_c; and a collapse ends (the point no longer leaves the wall) when its rebound
    is below the static penetration instead of at the accumulation point, cutting off at
    most the rigid collapse's remaining flights, e/(1-e) times the last one, itself shorter
    than T_c.  T_c is the largest the engine met (``max_contact_time``); the bound scales
    like k^(-1/2) log k (n grows with log k)."""
    tc = result.stats["max_contact_time"]
    return lambda t: tc * (sum(1 for i in result.impacts if i.t < t) + e / (1.0 - e))


#: unequal-rods is chaotic: its 79 impacts before the first rest amplify any difference (the
#: rigid engines agree to 1e-9 because they share the lattice and the method); the penalty
#: wall's contact behaviour is compared from the reference's state at t = 45, before the
#: collapse (from t = 0 its phase times differ by -2.2e-2, +6.5e-3 (starts) and 5.8e-4,
#: 1.8e-3 (ends) at k = 1e8, the final state by 1.5e-2)
PENALTY_START = {"unequal-rods": 45.0}


@pytest.fixture(scope="module")
def penalty(yardstick):
    """(penalty run at k = 1e8, rigid run from the same start) per scenario."""
    out = {}
    for name in SCENARIOS:
        sc = scenario(name)
        t0 = PENALTY_START.get(name, sc.t0)
        ref = yardstick[name]
        x0 = ref.x[int(np.argmin(np.abs(ref.t - t0)))] if t0 != sc.t0 else sc.x0
        if t0 != sc.t0:
            ref = make_engine("reference", sc).simulate(x0=x0, t0=t0, t_end=t_end(name), dt_out=DT_OUT)
        pen = ExudynPenaltyEngine(sc, stiffness=1e8).simulate(x0=x0, t0=t0, t_end=t_end(name), dt_out=DT_OUT)
        out[name] = (pen, ref)
    return out


@pytest.mark.parametrize("name", SCENARIOS)
def test_penalty_contact_phases_within_the_contact_time_bound(name, penalty):
    """k = 1e8, output every 0.1: every rigid contact phase has a penalty phase of the same
    point starting and ending within the bound of :func:`contact_time_bound` -- measured
    (bound): collapse start -4.3e-3 (1.4e-2), end +1.3e-4 (1.4e-2); two-point O3's end
    +9.5e-5 (1.6e-3), the tip's end +3.8e-4 (1.6e-3), the third phase's start -7.2e-4
    (8.0e-3); unequal-rods from t = 45 starts -3.3e-3 (1.1e-2), -1.2e-2 (2.1e-2), ends
    -1.3e-3 (1.1e-2), +6.9e-4 (2.1e-2) -- the final state within max|ẋ| (Eq. 2 along the
    rigid run) times the bound at the end (measured 2.1e-3 collapse, 8.5e-3 unequal-rods),
    and the phases carry the wall's force (0 at touch and
    separation, positive inside).  A compliant wall is no rigid one with several points: in
    two-point-contact O3's impact at 11.54 throws the resting tip off the wall for 7e-3 (the
    rigid rule keeps it held, Λ_tip > 0), so the end of that last phase (it runs to the end
    of the rigid run) and the final state are not compared there."""
    r, ref = penalty[name]
    assert r.status is Status.SUCCESS
    bound = contact_time_bound(r, scenario(name).physical.restitution)
    for b in ref.contacts:
        a = min((c for c in r.contacts if c.constraint == b.constraint), key=lambda c: abs(c.t_start - b.t_start))
        assert abs(a.t_start - b.t_start) <= bound(b.t_start), (b, a)
        if b.t_end < t_end(name) * (1 - 16 * EPS):   # not a phase open to the end of the run
            assert abs(a.t_end - b.t_end) <= bound(b.t_end), (b, a)
        assert a.force[0] == 0.0 and a.force[-1] == 0.0 and max(a.force) > 0.0 and min(a.force) >= 0.0
    if name != "two-point-contact":  # a time shift δt moves the state by at most max|ẋ| δt
        md, p = model(), scenario(name).params.vector()
        xdot = max(np.max(np.abs(np.array(md.rhs(x, t, p)))) for t, x in zip(ref.t, ref.x))
        assert np.max(np.abs(r.x_final - ref.x_final)) <= xdot * bound(t_end(name))


def test_penalty_rest_force_is_the_constraint_multiplier(penalty):
    """Resting on the penalty wall (implicit steps, the stiff mode damped out), the tip's force
    e² k δ is the rigid multiplier Λ of h3 = 0 at the engine's own state (reference model,
    ``contact_rhs``) to within h max|dΛ/dt| (measured 2.9e-3, the bound 4.4e-3, at k = 1e8)."""
    name = "unequal-rods-collapse"
    r, _ = penalty[name]
    md, p = model(), scenario(name).params.vector()
    phase = max(r.contacts, key=lambda c: c.t_end - c.t_start)
    samples = {round(t, 9): x for t, x in zip(r.t, r.x)}
    inside = [(t, f) for t, f in zip(phase.force_t, phase.force)
              if phase.t_start < t < phase.t_end and round(t, 9) in samples]
    assert len(inside) > 10
    lam = np.array([np.array(md.contact_rhs[2](samples[round(t, 9)], t, p)[1]).item() for t, _ in inside])
    force = np.array([f for _, f in inside])
    # generalized-α balances the forces at a shifted instant (ρ∞ = 0: the accelerations
    # 2 a_{n+1} - a_n): the force of a step end is off by up to h |dΛ/dt|
    rate = np.max(np.abs(np.diff(lam) / np.diff([t for t, _ in inside])))
    assert np.max(np.abs(force - lam)) < scenario(name).step * rate, (np.max(np.abs(force - lam)), rate)


def test_penalty_rest_is_implicit_at_the_lattice_step(penalty):
    """Resting contact is integrated implicitly at the lattice step, not at the contact's time
    scale: the implicit rest mode covers the rigid phases (at least 90 % of their duration)
    with at most one solver call per lattice step (deterministic counts, unlike wall time;
    the wall times are in the stats: measured at k = 1e8 in seconds per unit time, free flight
    0.04-0.07, rest 0.03-0.2 -- under 3x free flight -- and 60-100 through the collapses'
    bounces, which last a few hundredths of a time unit)."""
    for name, (r, ref) in penalty.items():
        st = r.stats
        spans = sorted((c.t_start, c.t_end) for c in ref.contacts)
        rigid, reach = 0.0, -math.inf  # the time with at least one point held
        for a, b in spans:
            rigid += max(0.0, b - max(a, reach))
            reach = max(reach, b)
        assert st["time_rest"] >= 0.9 * rigid, (name, st["time_rest"], rigid)
        assert st["calls_rest"] <= 1.01 * st["time_rest"] / scenario(name).step + 1 + len(r.t), name


@pytest.fixture(scope="module")
def penalty_ladder(yardstick):
    """The collapse on the penalty wall at k = 1e6, 1e7, 1e8: {k: (run, its longest phase)}."""
    out = {}
    for k in (1e6, 1e7, 1e8):
        r = ExudynPenaltyEngine(scenario("unequal-rods-collapse"), stiffness=k).simulate(dt_out=0.0)
        out[k] = (r, max(r.contacts, key=lambda c: c.t_end - c.t_start))
    return out


def test_penalty_converges_to_the_rigid_contact_phase(yardstick, penalty_ladder, orders):
    """The collapse's rest, k = 1e6, 1e7, 1e8.  The start error (where the bouncing stops) is
    the contacts' durations summed, T_c (n + e/(1 - e)) (:func:`contact_time_bound`, n the
    contacts before the rest, which grows like log k: 48, 59, 70), so the start error per
    n + e/(1 - e) falls like T_c, k^(-1/2): the order band (measured -0.53 ± 0.03; the raw
    errors 3.5e-2, 1.2e-2, 4.2e-3 fall at -0.46).  The final state within max|ẋ| times the bound
    at the end, at every k (a time shift δt moves the state by at most max|ẋ| δt).  The end:
    the rest forgets how it began, and a rest on a spring ends within the spring's response
    time of where the rigid multiplier reaches 0: within SAFETY × T_c (measured 6.9e-5, 1.0e-4,
    6.6e-5, independent of k; T_c = 1.8e-3, 5.7e-4, 1.8e-4).  (The former claim, the rest
    steps' O(h²) error below 2e-4, does not hold: halving the step at k = 1e8 moves the end
    from 6.6e-5 to 4.3e-5 only.)"""
    ref = yardstick["unequal-rods-collapse"]
    sc = scenario("unequal-rods-collapse")
    e = sc.physical.restitution
    md, p = model(), sc.params.vector()
    xdot = max(np.max(np.abs(np.array(md.rhs(x, t, p)))) for t, x in zip(ref.t, ref.x))
    ks, per_contact = sorted(penalty_ladder), []
    for k in ks:
        r, phase = penalty_ladder[k]
        n = sum(1 for i in r.impacts if i.t < phase.t_start)
        start = abs(phase.t_start - ref.contacts[0].t_start)
        per_contact.append(start / (n + e / (1 - e)))
        bound = contact_time_bound(r, e)
        assert start <= bound(phase.t_start), (k, start)
        assert abs(phase.t_end - ref.contacts[0].t_end) <= SAFETY * r.stats["max_contact_time"], k
        assert np.max(np.abs(r.x_final - ref.x_final)) <= xdot * bound(t_end("unequal-rods-collapse")), k
    orders(ks, per_contact, -0.5, "penalty: rest start per contact")


def test_penalty_at_the_stiffest_k_finishes_the_collapse(yardstick, penalty_ladder):
    """k = 1e9 (the work-precision study's stiffest on the collapse; its step-size rule once
    took the square root of a negative gap there): the run finishes, rests once, and the rest
    starts within the law of the test above, SAFETY × C k^(-1/2), C the largest start error ×
    k^(1/2) of k = 1e6, 1e7, 1e8 (the derivation's rule: the law bounds every measured point;
    measured C = 42.5, at k = 1e8)."""
    ref = yardstick["unequal-rods-collapse"]
    C = max(abs(ph.t_start - ref.contacts[0].t_start) * math.sqrt(k) for k, (_, ph) in penalty_ladder.items())
    k = 1e9
    r = ExudynPenaltyEngine(scenario("unequal-rods-collapse"), stiffness=k).simulate(dt_out=0.0)
    assert r.status is Status.SUCCESS, r.message
    phase = max(r.contacts, key=lambda c: c.t_end - c.t_start)
    assert abs(phase.t_start - ref.contacts[0].t_start) <= SAFETY * C / math.sqrt(k)
