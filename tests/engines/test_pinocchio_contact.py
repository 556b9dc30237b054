"""The Pinocchio engine's contact rule (the project's CONTACT_RULE): held sets, releases,
simultaneous impacts, contact forces -- checked against the reference model's formulas.

Independent checks use the reference model (M of Eq. 4, the free field of Eq. 2, the gaps of
Eq. 36 and their gradients) to rebuild, at the engine's own states, the KKT system of the held
set (M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the impact (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻); the
engine computes them with Pinocchio (forwardDynamics, impulseDynamics).

Stated tolerances (engine at the scenarios' rtol = 1e-10, atol = 1e-12, event_tol = 1e-12):
* gaps of held points: |h| <= 1e-9 (the engine's gap_tol; drift is projected at 0.1 gap_tol),
  their rates |ḣ| <= 1e-8 (held at the acceleration level, they drift with the integration
  error, rtol 1e-10 per step, between projections; measured 1.6e-10);
* normal forces vs the reference KKT at the same state: 1e-12 (both are one linear solve on one
  state; measured 4e-15); a force may fall below 0 by that much only;
* the force at a release: |λ| <= |dλ/dt| event_tol + 1e-12 (the root is located to event_tol;
  dλ/dt from the last grid samples; measured |λ| <= 2e-14),
  and the other held point's force jumps there by no more than the projection of a drift of at
  most 0.1 gap_tol moves it: 1e-9 (measured 3e-11);
* impact velocities vs the reference impact law: 1e-12 (same state, one linear solve; measured
  7e-15), the kinetic-energy loss ½(1 - e²) wᵀ D⁻¹ w to 1e-12 relative (measured 5e-15);
* energy balance within a contact phase (the wall does no work there): Simpson's rule S_h on
  the output grid, bound = |S_h - S_2h| (the quadrature, conservatively) + 1e-8 (E of states
  accurate to test_pinocchio's SMOOTH_TOL); measured 1.5e-11 on a grid of 0.002 (bound 1e-8),
  2.4e-9 on unequal-rods-collapse's grid (bound 4e-8);
* contact start/end vs the reference engine: 1e-6 (the issue's bound).  unequal-rods: the
  reference at DOPRI5 rtol 1e-12, atol 1e-14 (its default RK4 at 1000 steps per period is
  4.2e-6 off the converged start), Pinocchio at its defaults: start 6.9e-10 (the end of an
  accumulation is sensitive: round-off in the step sequence moves it by ~1e-9; both engines
  tight: 1.2e-9); unequal-rods-collapse, both at their defaults: start 1.5e-8, end 1.2e-10.
"""
from __future__ import annotations

import numpy as np
import pytest
from contact_formulas import (  # tests/, on pytest's pythonpath
    V_PSI,
    VELOCITY_TOL,
    check_newton,
    energy,
    held_kkt,
    newton,
    phases,
    terms,
    v_scenario,
)

from mbxval.engines import make_engine
from mbxval.engines.pinocchio import PinocchioEngine
from mbxval.engines.pinocchio.contact import Units, held_set, subsets
from mbxval.reference import Status, load_scenario

pytestmark = pytest.mark.pinocchio

GAP_TOL = 1e-9
FORCE_TOL = 1e-12
EVENT_TOL = 1e-12
PROJECTION_TOL = 1e-9
PHASE_TIME_TOL = 1e-6
ENERGY_TOL = 1e-8
RATE_DRIFT_TOL = 1e-8
#: the reference engine converged (its default RK4 is 4.2e-6 off on unequal-rods' contact start)
REF_TIGHT = dict(integrator="dopri5", rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------ reference formulas --
def check_phase(sc, res, phase, rows_at):
    """Along a phase: the gap held at 0, λ >= 0 (and equal to the reference KKT at the engine's
    states), samples at the start, the end and every grid time inside."""
    k = phase.constraint - 1
    ft, f = np.asarray(phase.force_t), np.asarray(phase.force)
    assert ft[0] == phase.t_start and ft[-1] == phase.t_end
    assert np.all(np.diff(ft) >= 0) and np.all(f >= -FORCE_TOL)
    inside = (res.t > phase.t_start) & (res.t < phase.t_end)
    assert set(res.t[inside]) <= set(ft)
    for t, x in zip(res.t[inside], res.x[inside]):
        rows = rows_at(t)
        _, _, G, _, h, hd = terms(sc, x, t)
        assert abs(h[k]) <= GAP_TOL and abs(hd[k]) <= RATE_DRIFT_TOL
        _, lam, hdd = held_kkt(sc, x, t, rows)
        assert np.all(lam >= 0.0)
        for j in set(range(3)) - set(rows):
            assert h[j] > 0.0 or hdd[j] >= 0.0  # off the wall, or at rest and not pressed
        i = int(np.flatnonzero(ft == t)[0])
        assert f[i] == pytest.approx(lam[rows.index(k)], abs=FORCE_TOL)


def release_bound(phase):
    """|λ| allowed at a release located to event_tol: |dλ/dt| event_tol + FORCE_TOL."""
    (t1, t2), (y1, y2) = phase.force_t[-3:-1], phase.force[-3:-1]
    return abs((y2 - y1) / (t2 - t1)) * EVENT_TOL + FORCE_TOL


def energy_balance(sc, res, lo, hi):
    """|E(t_b) - E(t_a) - ∫ (P_forcing - P_damping) dt| and its bound over grid samples in
    (lo, hi): an even number of intervals, Simpson's rule with its Richardson estimate."""
    idx = np.flatnonzero((res.t > lo) & (res.t < hi))
    idx = idx[: 1 + 4 * ((len(idx) - 1) // 4)]
    vals = [energy(sc, res.x[i], res.t[i]) for i in idx]
    E, P = np.array([v[0] for v in vals]), np.array([v[1] for v in vals])
    dt = res.t[idx[1]] - res.t[idx[0]]

    def simpson(y, h):
        return h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum())
    fine, coarse = simpson(P, dt), simpson(P[::2], 2 * dt)
    return abs(E[-1] - E[0] - fine), abs(fine - coarse) + ENERGY_TOL


# ------------------------------------------------------------------- fixtures --
@pytest.fixture(scope="module")
def two_point():
    sc = load_scenario("two-point-contact")
    return sc, make_engine("pinocchio", sc).simulate()


@pytest.fixture(scope="module")
def collapse():
    sc = load_scenario("unequal-rods-collapse")
    return sc, make_engine("pinocchio", sc).simulate(), make_engine("reference", sc).simulate()


@pytest.fixture(scope="module")
def accumulation():
    sc = load_scenario("unequal-rods")
    return (sc, make_engine("pinocchio", sc).simulate(),
            make_engine("reference", sc, **REF_TIGHT).simulate())


def test_capabilities_declare_multi_contact():
    caps = PinocchioEngine.capabilities
    assert caps.persistent_contact and caps.multi_contact
    assert caps.to_dict()["multi_contact"] is True


# ------------------------------------------------------------- two points held --
def test_two_points_rest_together_and_o3_leaves_first(two_point):
    """O3 and the tip rest on the wall from t = 0; O3's force reaches 0 near 0.828 and it
    lifts off; the tip stays until ~5.445, later rattles and rests again from ~7.676."""
    sc, res = two_point
    assert res.status is Status.SUCCESS
    (o3,) = phases(res, 2)
    tip = phases(res, 3)
    assert len(tip) == 2
    assert o3.t_start == tip[0].t_start == 0.0
    assert o3.t_end == pytest.approx(0.8284, abs=1e-3)
    assert tip[0].t_end == pytest.approx(5.4446, abs=1e-3)
    assert tip[1].t_start == pytest.approx(7.6764, abs=1e-3) and tip[1].t_end == res.t_final
    # H = {O3, tip} is the LCP solution at t = 0 (reference formulas): both forces positive,
    # and holding either point alone would push the other into the wall
    x0 = sc.x0
    _, lam, _ = held_kkt(sc, x0, 0.0, [1, 2])
    assert np.all(lam > 0.1)
    for alone, other in (([1], 2), ([2], 1)):
        _, lam1, hdd = held_kkt(sc, x0, 0.0, alone)
        assert lam1[0] < 0.0 or hdd[other] < 0.0
    # along the phases: h = 0, λ >= 0, forces equal to the reference KKT at the same states
    check_phase(sc, res, o3, lambda t: [1, 2])
    check_phase(sc, res, tip[0], lambda t: [1, 2] if t < o3.t_end else [2])
    check_phase(sc, res, tip[1], lambda t: [2])


def test_release_is_where_the_force_reaches_zero(two_point):
    """At O3's lift-off its force falls continuously to 0 (end sample ~0, the last grid samples
    extrapolate to 0 within the Taylor remainder), the tip's force does not jump, and O3 rises
    (ḧ_2 >= 0 with the tip alone held): no impact anywhere near the release."""
    sc, res = two_point
    (o3,) = phases(res, 2)
    tip = phases(res, 3)[0]
    f, ft = np.asarray(o3.force), np.asarray(o3.force_t)
    assert abs(f[-1]) <= release_bound(o3)
    t0, t1, t2 = ft[-4:-1]
    y0, y1, y2 = f[-4:-1]
    slope = (y2 - y1) / (t2 - t1)
    curv = abs(((y2 - y1) / (t2 - t1) - (y1 - y0) / (t1 - t0)) / (0.5 * (t2 - t0)))
    delta = o3.t_end - t2
    assert abs(y2 + slope * delta) <= curv * (delta + (t2 - t1)) * delta + 1e-9
    # the tip's force is continuous through the release: its values before and after H changes
    # differ by no more than O3's residual force at the located root
    at = np.flatnonzero(np.asarray(tip.force_t) == o3.t_end)
    assert len(at) == 2
    before, after_ = np.asarray(tip.force)[at]
    assert abs(after_ - before) <= PROJECTION_TOL and before > 0.01
    after = (res.t > o3.t_end) & (res.t < o3.t_end + 0.2)
    h2 = np.array([terms(sc, x, t)[4][1] for t, x in zip(res.t[after], res.x[after])])
    assert np.all(h2 > 0.0) and np.all(np.diff(h2) > 0.0)
    assert not [i for i in res.impacts if abs(i.t - o3.t_end) < 0.5]


def test_energy_balance_while_points_are_held(two_point):
    """The wall does no work on held points: dE/dt = P_forcing - P_damping on each phase
    (a finer output grid; it changes the samples, not the trajectory)."""
    sc, coarse = two_point
    res = make_engine("pinocchio", sc).simulate(dt_out=0.002, t_end=6.0)
    (o3,) = phases(res, 2)
    tip = phases(res, 3)[0]
    for a, b in zip(res.contacts, coarse.contacts):
        assert (a.constraint, a.t_start, a.t_end) == (b.constraint, b.t_start, b.t_end)
    for lo, hi in ((0.0, o3.t_end), (o3.t_end, tip.t_end)):
        err, bound = energy_balance(sc, res, lo, hi)
        assert err <= bound, (lo, hi, err, bound)


def test_held_set_is_the_unique_lcp_solution(two_point):
    """At states of the run, exactly one subset of the touching points meets λ >= 0 and
    ḧ >= 0 outside (the Delassus matrix is positive definite), and it is the engine's H."""
    sc, res = two_point
    eng = make_engine("pinocchio", sc)
    units = Units.of(eng.chain)
    (o3,) = phases(res, 2)
    for t in (0.2, 0.6, 2.0, 4.0):
        x = res.x[np.searchsorted(res.t, t)]
        y = eng.to_internal(x)
        rows = [1, 2] if t < o3.t_end else [2]
        touching = [k for k in range(3) if abs(terms(sc, x, t)[4][k]) <= GAP_TOL]
        if t < o3.t_end:
            assert touching == [1, 2]
        hs = held_set(eng.chain, t / eng.alpha, y[:3], y[3:], touching, units)
        assert list(hs.rows) == rows and hs.margin > 0
        ok = []
        for sub in subsets(touching):
            _, lam, hdd = held_kkt(sc, x, t, sub)
            if np.all(lam >= 0) and all(hdd[j] >= 0 for j in touching if j not in sub):
                ok.append(list(sub))
        assert ok == [rows]


# ------------------------------------------------------- lift-off and sticking --
def test_lift_off_after_collapse_matches_reference(collapse):
    """e = 0.9: the tip's impacts accumulate, it rests (held) with λ > 0, λ falls to 0 and it
    lifts off; start and end agree with the reference engine (both at their defaults)."""
    sc, res, ref = collapse
    assert res.status is Status.SUCCESS and ref.status is Status.SUCCESS
    assert [c.constraint for c in res.contacts] == [c.constraint for c in ref.contacts] == [3]
    (ph,), (rp,) = res.contacts, ref.contacts
    assert abs(ph.t_start - rp.t_start) <= PHASE_TIME_TOL   # measured 1.5e-8
    assert abs(ph.t_end - rp.t_end) <= PHASE_TIME_TOL       # measured 1.2e-10
    check_phase(sc, res, ph, lambda t: [2])
    f = np.asarray(ph.force)
    assert f[1:-1].min() > 0 and abs(f[-1]) <= release_bound(ph)
    after = (res.t > ph.t_end) & (res.t < ph.t_end + 0.05)
    h3 = np.array([terms(sc, x, t)[4][2] for t, x in zip(res.t[after], res.x[after])])
    assert np.all(h3 > 0)
    err, bound = energy_balance(sc, res, ph.t_start, ph.t_end)
    assert err <= bound


def test_stick_pressed_point_stays_and_entry_is_one_impact(accumulation):
    """e = 0.8: the tip's impacts accumulate near t = 50; the impact slower than v_stick is the
    one record of the entry (post normal rate 0, no second zero-rate impact), and the pressed
    tip stays on the wall to the end with λ > 0; start agrees with the converged reference."""
    sc, res, ref = accumulation
    assert res.status is Status.SUCCESS and ref.status is Status.SUCCESS
    (ph,), (rp,) = res.contacts, ref.contacts
    assert ph.constraint == rp.constraint == 3 and ph.t_end == res.t_final
    assert abs(ph.t_start - rp.t_start) <= PHASE_TIME_TOL   # measured 6.9e-10
    assert abs(ph.t_end - rp.t_end) <= PHASE_TIME_TOL
    assert len(res.impacts) == len(ref.impacts)
    entry = [i for i in res.impacts if i.t == ph.t_start]
    assert len(entry) == 1 and entry[0] is res.impacts[-1]
    _, _, G, _, _, _ = terms(sc, np.r_[entry[0].psi, entry[0].dpsi_minus], ph.t_start)
    assert -1e-6 < G[2] @ entry[0].dpsi_minus < 0.0
    assert abs(G[2] @ entry[0].dpsi_plus) <= VELOCITY_TOL
    assert not np.any(np.diff(res.impact_times) == 0.0)
    check_phase(sc, res, ph, lambda t: [2])
    assert min(ph.force) > 0.1 * max(ph.force)


# ---------------------------------------------------------- simultaneous impacts --
def impact_at(sc, psi, rates, moving):
    """A state at ``psi`` (two gaps at 0) with normal rates ``rates`` on constraints ``moving``
    (0-based; ψ̇ on the first two joints those normals involve, 0 on the other), and the
    engine's impacts there."""
    x = np.r_[psi, 0.0, 0.0, 0.0]
    _, _, G, _, h, _ = terms(sc, x, 0.0)
    assert np.all(np.abs(h[moving]) <= 1e-14)
    free = [j for j in range(3) if np.any(np.abs(G[moving, j]) > 1e-9)][:2]
    dpsi = np.zeros(3)
    dpsi[free] = np.linalg.solve(G[np.ix_(moving, free)], rates)
    x = np.r_[psi, dpsi]
    res = make_engine("pinocchio", sc).simulate(x0=x, t_end=1e-3, dt_out=1e-3)
    assert res.status is Status.SUCCESS
    return x, [i for i in res.impacts if i.t == 0.0], res


@pytest.mark.parametrize("rates", [(-0.6, -0.4), (-0.12, -0.62), (-0.6, -0.01)])
def test_simultaneous_impact_of_o3_and_tip_is_one_impact(rates):
    """Rod 3 flat on the wall (two-point geometry), O3 and the tip approaching at once: one
    impact with A = {O3, tip}, not two sequential ones (e = 0.5)."""
    sc = load_scenario("two-point-contact")
    x, imps, res = impact_at(sc, sc.x0[:3], rates, [1, 2])
    hd_plus = check_newton(sc, x, imps, [1, 2], dpsi_minus_tol=1e-14)
    assert np.all(hd_plus[1:] > 0) and len(res.impacts) == 2
    # sequential impacts (O3 first, then the tip it drives down) would end elsewhere
    v1, _ = newton(sc, x, [1], sc.params.e)
    v2, _ = newton(sc, np.r_[x[:3], v1], [2], sc.params.e)
    assert np.abs(v2 - imps[0].dpsi_plus).max() > 1e-3


@pytest.mark.parametrize("rates", [(-1.0, -0.05), (-0.5, -0.5)])
def test_rule_drops_a_point_whose_percussion_would_be_negative(rates):
    """O2 approaching as fast as (or faster than) the tip: Λ_tip < 0 for A = {O2, tip}, so the
    rule keeps A = {O2} alone, after which the tip separates; one impact record, on O2."""
    sc = v_scenario()
    x, imps, _ = impact_at(sc, V_PSI, rates, [0, 2])
    _, lam_pair = newton(sc, x, [0, 2], sc.params.e)
    assert lam_pair[0] > 0 > lam_pair[1]
    hd_plus = check_newton(sc, x, imps, [0], dpsi_minus_tol=1e-14)
    assert hd_plus[2] > 0


def test_same_geometry_both_points_active_when_both_percussions_are_positive():
    sc = v_scenario()
    x, imps, _ = impact_at(sc, V_PSI, (-0.3, -1.0), [0, 2])
    hd_plus = check_newton(sc, x, imps, [0, 2], dpsi_minus_tol=1e-14)
    assert hd_plus[0] > 0 and hd_plus[2] > 0


def test_impact_on_a_point_while_another_is_held(two_point):
    """t = 11.54 in two-point-contact: O3 hits while the tip is held; the tip takes part in the
    impact (Λ_tip >= 0, its normal rate stays 0), stays held, and its force jumps there."""
    sc, res = two_point
    late = [i for i in res.impacts if i.t > 10.0]
    assert [i.constraint for i in late] == [2]
    imp = late[0]
    x = np.r_[imp.psi, imp.dpsi_minus]
    vp, lam = newton(sc, x, [1, 2], sc.params.e)
    assert np.all(lam > 0)
    np.testing.assert_allclose(imp.dpsi_plus, vp, rtol=0, atol=1e-10)
    tip = phases(res, 3)[1]
    assert tip.t_start < imp.t < tip.t_end
    at = np.flatnonzero(np.asarray(tip.force_t) == imp.t)
    assert len(at) == 2  # the force before and after the impact
