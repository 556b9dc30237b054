"""The reference engine with several points on the wall at once (the project's CONTACT_RULE):
held sets, releases, simultaneous impacts on an active set, contact forces, energy.

Independent checks rebuild, at the engine's own states, the KKT system of a held set
(M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the impact (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻) with
NumPy from the model's basic functions (M of Eq. 4, the free field of Eq. 2, the gaps of
Eq. 36 and their gradients); the driver uses the generated subset functions instead
(``mbx_lcp{m}``, ``mbx_hold{m}``, ``mbx_newton{m}``), so these are checks of those too.

Tolerances, by kind (tests/conftest.py), the reference at the scenarios' settings (RK4 with
1000 steps per period, event_tol = 1e-12) unless said:

* round-off at one state: held gaps |h| <= 1e-15 (the driver's projection stops there) plus the
  gap's round-off (:func:`gap_tol`, 16 EPS of η + 1 + λ2 + λ3), their rates |ḣ| <= the driver's
  rest tolerance 1e-12 (1 + |ψ̇|_1) (its definition of a point at rest); normal forces against
  the KKT solve at the same state, :data:`FORCE_TOL` (one solve with at most 5 unknowns, ~100
  operations, amplified by the Delassus matrix's condition, at most KAPPA = 10 at these held
  states, checked; forces of O(1)); a force may fall below 0 by that much only; impact
  velocities against the NumPy Newton rule on the active set, ``VELOCITY_TOL`` of
  tests/contact_formulas.py (one linear solve), the kinetic-energy loss ½(1 - e²) wᵀ D⁻¹ w to
  its relative round-off; the oracle's impact at the same state to VELOCITY_TOL too;
* located to event_tol: the force at a release |λ| <= |dλ/dt| event_tol + FORCE_TOL, and the
  force of a point that stays held changes there by no more than the coupling of the residual
  through the Delassus matrix, |D_jk / D_jj| |λ_k| + FORCE_TOL;
* agreement of two integrations: contact and impact times against Pinocchio (the same rule,
  its own algorithms), both at their defaults, within the two engines' errors (the reference's
  RK4 from 1000, 2000, 4000 steps per period, Pinocchio's DOP853 from rtol/100) plus
  FLOOR_SAFETY × the run's arithmetic floor (the tip's impact accumulation amplifies
  round-off: its end is the most sensitive time), a bound that must be below the issue's 1e-6;
* energy balance over a held phase (the wall does no work on held points): |E(b) - E(a) -
  ∫ (P_forcing - P_damping)| <= the quadrature's Richardson estimate |S_h - S_2h| plus the
  states' error, estimated a posteriori from the same run at 1/100 of its tolerance (DOPRI5,
  the error ratio >= 25 of test_oracle.py's law): 25/24 (|ΔE(a)| + |ΔE(b)| + (b - a) max |ΔP|)
  (no impact in these phases: round-off does not grow there, far below that estimate);
* phase times quoted to four decimals (0.8284, 5.4446, 7.6764): identified to half a unit of
  the last digit.
"""
from __future__ import annotations

import math
from itertools import combinations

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
from oracle import solve

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.reference.flow import Flow, IntegratorOptions
from mbxval.reference import Status, load_scenario

#: every test here asserts round-off bounds or sub-1e-6 agreements (module docstring)
pytestmark = pytest.mark.tight

EPS = float(np.finfo(float).eps)
#: the Delassus matrices' condition at the held states of these scenarios is below this (checked)
KAPPA = 10.0
#: normal forces of O(1) against a KKT solve at the same state (module docstring)
FORCE_TOL = 100 * EPS * KAPPA
EVENT_TOL = 1e-12
#: the issue's bound on contact times: the derived agreement with Pinocchio must be below it
PHASE_TIME_TOL = 1e-6
ADAPTIVE_FACTOR = 25 / 24
#: RK4's ladder N -> 2N contracts by at least 2^-3.8 (test_rk4_converges_with_order_4)
RK4_RHO = 2.0**-3.8
#: phase times quoted to four decimals are identified to half a unit of the last digit
QUOTED = 5e-5


def gap_tol(sc) -> float:
    """A held gap: projected to 1e-15 by the driver, evaluated again here (the gap's round-off,
    16 EPS of η + 1 + λ2 + λ3)."""
    p = sc.params
    return 1e-15 + 16 * EPS * (p.eta + 1.0 + p.lambda2 + p.lambda3)


def rest_tol(x) -> float:
    return 1e-12 * (1.0 + np.abs(x[3:]).sum())


# ------------------------------------------------------------ reference formulas --
def check_phase(sc, res, phase, rows_at):
    """Along a phase: the gap held at 0, λ >= 0 and equal to the KKT solve at the engine's
    states; samples at the start, the end and every grid time inside; the points not held are
    off the wall or not pressed into it."""
    k = phase.constraint - 1
    ft, f = np.asarray(phase.force_t), np.asarray(phase.force)
    assert ft[0] == phase.t_start and ft[-1] == phase.t_end
    assert np.all(np.diff(ft) >= 0) and np.all(f >= -FORCE_TOL * max(1.0, np.abs(f).max()))
    inside = (res.t > phase.t_start) & (res.t < phase.t_end)
    assert inside.sum() > 10 and set(res.t[inside]) <= set(ft)
    worst = 0.0
    for t, x in zip(res.t[inside], res.x[inside]):
        rows = rows_at(t)
        M, _, G, _, h, hd = terms(sc, x, t)
        assert abs(h[k]) <= gap_tol(sc) and abs(hd[k]) <= rest_tol(x)
        assert np.linalg.cond(G[rows] @ np.linalg.solve(M, G[rows].T)) <= KAPPA   # FORCE_TOL's premise
        _, lam, hdd = held_kkt(sc, x, t, rows)
        assert np.all(lam >= 0.0)
        for j in set(range(3)) - set(rows):
            assert h[j] > 0.0 or hdd[j] >= 0.0
        i = int(np.flatnonzero(ft == t)[0])
        worst = max(worst, abs(f[i] - lam[rows.index(k)]) / max(1.0, np.abs(lam).max()))
    assert worst <= FORCE_TOL, worst
    return worst


def release_bound(phase):
    """|λ| allowed at a release located to event_tol: |dλ/dt| event_tol + FORCE_TOL."""
    (t1, t2), (y1, y2) = phase.force_t[-3:-1], phase.force[-3:-1]
    return abs((y2 - y1) / (t2 - t1)) * EVENT_TOL + FORCE_TOL


# ------------------------------------------------------------------- fixtures --
@pytest.fixture(scope="module")
def two_point():
    sc = load_scenario("two-point-contact")
    return sc, make_engine("reference", sc).simulate()


# ------------------------------------------------------------- two points held --
def test_two_points_rest_together_and_o3_leaves_first(two_point):
    """O3 and the tip rest on the wall from t = 0 (the LCP solution: holding either alone
    would push the other into the wall); O3's force reaches 0 near 0.828 and it lifts off;
    the tip stays until ~5.445, rattles, and rests again from ~7.676 to the end."""
    sc, res = two_point
    assert res.status is Status.SUCCESS, res.message
    assert res.stats["max_held"] == 2 and len(res.impacts) == 23
    (o3,) = phases(res, 2)
    tip = phases(res, 3)
    assert [c.constraint for c in res.contacts] == [2, 3, 3]     # in the order they end
    assert o3.t_start == tip[0].t_start == 0.0
    assert o3.t_end == pytest.approx(0.8284, abs=QUOTED)
    assert tip[0].t_end == pytest.approx(5.4446, abs=QUOTED)
    assert tip[1].t_start == pytest.approx(7.6764, abs=QUOTED) and tip[1].t_end == res.t_final == 12.0
    x0 = sc.x0
    _, lam, _ = held_kkt(sc, x0, 0.0, [1, 2])
    assert np.all(lam > 0.1)
    for alone, other in (([1], 2), ([2], 1)):
        _, lam1, hdd = held_kkt(sc, x0, 0.0, alone)
        assert lam1[0] < 0.0 or hdd[other] < 0.0
    worst = max(check_phase(sc, res, o3, lambda t: [1, 2]),
                check_phase(sc, res, tip[0], lambda t: [1, 2] if t < o3.t_end else [2]),
                check_phase(sc, res, tip[1], lambda t: [2]))
    print(f"largest |force - KKT| / max(1, |λ|) on the phases: {worst:.2g}")


def test_lift_off_where_the_force_reaches_zero(two_point):
    """At O3's lift-off its force has fallen continuously to 0, the tip's force is continuous
    through the change of the held set (two samples there), and O3 rises with no impact
    nearby; the same at the tip's own lift-off."""
    sc, res = two_point
    (o3,) = phases(res, 2)
    tip = phases(res, 3)[0]
    assert abs(o3.force[-1]) <= release_bound(o3)
    assert min(o3.force[:-1]) > 0.01
    at = np.flatnonzero(np.asarray(tip.force_t) == o3.t_end)
    assert len(at) == 2
    before, after = np.asarray(tip.force)[at]
    # the residual λ_O3 moves the tip's force through the Delassus coupling only
    x_rel = res.x[np.searchsorted(res.t, o3.t_end) - 1]
    M, _, G, _, _, _ = terms(sc, x_rel, o3.t_end)
    D = G @ np.linalg.solve(M, G.T)
    assert abs(after - before) <= abs(D[2, 1] / D[2, 2]) * abs(o3.force[-1]) + FORCE_TOL
    assert before > 0.1
    for phase, k in ((o3, 1), (tip, 2)):
        after = (res.t > phase.t_end) & (res.t < phase.t_end + 0.2)
        hk = np.array([terms(sc, x, t)[4][k] for t, x in zip(res.t[after], res.x[after])])
        assert np.all(hk > 0.0) and np.all(np.diff(hk) > 0.0)
        assert not [i for i in res.impacts if abs(i.t - phase.t_end) < 0.5]
    assert abs(tip.force[-1]) <= release_bound(tip)


def times_apart(a, b) -> dict:
    """Largest differences of two runs' contact start/end times and impact times (same
    sequences)."""
    assert [c.constraint for c in a.contacts] == [c.constraint for c in b.contacts]
    assert list(a.impact_constraints) == list(b.impact_constraints)
    return {"contacts": max(max(abs(p.t_start - q.t_start), abs(p.t_end - q.t_end))
                            for p, q in zip(a.contacts, b.contacts)),
            "impacts": float(np.abs(a.impact_times - b.impact_times).max())}


@pytest.mark.pinocchio
def test_two_point_contact_matches_pinocchio(two_point):
    """Contact phases and impacts agree with Pinocchio's (the same rule, its own algorithms),
    both engines at their defaults, within the two engines' errors plus the floor (module
    docstring; measured: the reference's RK4 error, 3e-9 on the contact times, 3e-8 on the
    impact times, and a floor of 3.5e-10 at the end of the tip's accumulation); that bound is
    below the issue's 1e-6."""
    sc, ref = two_point
    pin = make_engine("pinocchio", sc).simulate()
    assert pin.status is Status.SUCCESS
    diff = times_apart(ref, pin)
    r2, r4 = (make_engine("reference", sc, steps_per_period=n).simulate() for n in (2000, 4000))
    e1, e2 = times_apart(ref, r2), times_apart(r2, r4)
    pin_own = times_apart(pin, make_engine("pinocchio", sc, rtol=sc.run.rtol / 100,
                                           atol=sc.run.atol / 100).simulate())
    floor = arithmetic_spread(sc, t_end=sc.run.t_end, dt_out=sc.run.dt_out)
    tol = {}
    for k in diff:  # RK4: error(N) <= E1 / (1 - ρ), ρ the ladder's contraction, at least 2^-3.8
        rho = max(e2[k] / e1[k], RK4_RHO)
        assert rho < 0.5, (k, e1, e2)
        tol[k] = e1[k] / (1 - rho) + ADAPTIVE_FACTOR * pin_own[k] + FLOOR_SAFETY * floor[k]
    print(f"reference vs pinocchio: {diff}; derived {tol}")
    for k in diff:
        assert diff[k] <= tol[k] <= PHASE_TIME_TOL, (k, diff, tol)


def test_two_resting_points_without_persistent_contact_stop_clearly():
    """With persistent_contact off, the two points resting at t = 0 stop the run at once, with
    a message naming the rule (both solvers)."""
    sc = load_scenario("two-point-contact")
    span = Flow(sc.params, sc.x0, 0.0,
                options=IntegratorOptions(persistent_contact=False)).advance(1.0)
    assert span.status is Status.IMPACT_ACCUMULATION
    assert "t = 0:" in span.message and "persistent contact is disabled" in span.message
    orc = solve(sc.params, sc.x0, 0.0, 1.0, persistent_contact=False)
    assert orc.status is Status.IMPACT_ACCUMULATION and orc.t_final == 0.0
    assert "persistent contact is disabled" in orc.message


def test_held_set_is_the_unique_lcp_solution(two_point):
    """At states of the run exactly one subset of the touching points meets λ >= 0 and ḧ >= 0
    outside it (the Delassus matrix is positive definite), and it is the engine's held set."""
    sc, res = two_point
    (o3,) = phases(res, 2)
    for t in (0.2, 0.6, 2.0, 4.0, 9.0):
        x = res.x[np.searchsorted(res.t, t)]
        rows = [1, 2] if t < o3.t_end else [2]
        touching = [k for k in range(3) if abs(terms(sc, x, t)[4][k]) <= gap_tol(sc)]
        assert touching == rows
        ok = []
        for n in range(len(touching) + 1):
            for sub in combinations(touching, n):
                _, lam, hdd = held_kkt(sc, x, t, sub)
                if np.all(lam >= 0) and all(hdd[j] >= 0 for j in touching if j not in sub):
                    ok.append(list(sub))
        assert ok == [rows]


def test_impact_on_a_point_while_another_is_held(two_point):
    """t = 11.54: O3 hits while the tip is held; the tip takes part in the impact (Λ_tip >= 0,
    its normal rate stays 0), stays held, and its force has a sample before and after."""
    sc, res = two_point
    late = [i for i in res.impacts if i.t > 10.0]
    assert [i.constraint for i in late] == [2]
    imp = late[0]
    x = np.r_[imp.psi, imp.dpsi_minus]
    vp, lam = newton(sc, x, [1, 2], sc.params.e)
    assert np.all(lam > 0)
    np.testing.assert_allclose(imp.dpsi_plus, vp, rtol=0, atol=VELOCITY_TOL)
    tip = phases(res, 3)[1]
    assert tip.t_start < imp.t < tip.t_end
    at = np.flatnonzero(np.asarray(tip.force_t) == imp.t)
    assert len(at) == 2
    # the force after the impact is the KKT force at the post-impact state (its round-off)
    _, lam_after, _ = held_kkt(sc, np.r_[imp.psi, imp.dpsi_plus], imp.t, [2])
    assert np.asarray(tip.force)[at[1]] == pytest.approx(lam_after[0], abs=FORCE_TOL * max(1.0, abs(lam_after[0])))


def test_energy_balance_through_held_phases():
    """The wall does no work on held points: E(b) - E(a) = ∫ (P_forcing - P_damping) dt on the
    phase with O3 and the tip held and on the one with the tip alone (module docstring)."""
    sc = load_scenario("two-point-contact")
    grid = np.arange(0.0, 6.0 + 1e-9, 0.002)

    def run(rtol):
        eng = make_engine("reference", sc, integrator="dopri5", rtol=rtol, atol=rtol / 100)
        return eng.simulate(t_end=6.0, dt_out=0.002)
    res, fine = run(1e-11), run(1e-13)
    assert np.array_equal(res.t, grid[: len(res.t)]) and np.array_equal(res.t, fine.t)
    (o3,) = phases(res, 2)
    tip = phases(res, 3)[0]
    for lo, hi in ((0.0, o3.t_end), (o3.t_end, tip.t_end)):
        idx = np.flatnonzero((res.t > lo) & (res.t < hi))
        idx = idx[: 1 + 4 * ((len(idx) - 1) // 4)]
        vals = np.array([energy(sc, res.x[i], res.t[i]) for i in idx])
        ref = np.array([energy(sc, fine.x[i], fine.t[i]) for i in idx])
        E, P = vals[:, 0], vals[:, 1]
        h = res.t[idx[1]] - res.t[idx[0]]

        def simpson(y, h):
            return h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum())
        work, coarse = simpson(P, h), simpson(P[::2], 2 * h)
        d = np.abs(vals - ref)
        bound = abs(work - coarse) + ADAPTIVE_FACTOR * (d[0, 0] + d[-1, 0]
                                                        + (res.t[idx[-1]] - res.t[idx[0]]) * d[:, 1].max())
        err = abs(E[-1] - E[0] - work)
        print(f"energy balance on ({lo:.4g}, {hi:.4g}): {err:.2g} (bound {bound:.2g}, "
              f"change of E {E[-1] - E[0]:.3g})")
        assert err <= bound
        assert abs(E[-1] - E[0]) > 1e3 * bound     # a real balance: E changes


# -------------------------------------------------------------- stick (pressed) --
def test_stick_pressed_point_stays_and_entry_is_one_impact():
    """unequal-rods (e = 0.8): the tip's impacts accumulate near t = 50; the impact slower
    than v_stick is the one record of the entry (post normal rate 0), and the tip, pressed by
    the forcing, stays on the wall to the end with λ > 0 (its KKT force)."""
    sc = load_scenario("unequal-rods")
    res = make_engine("reference", sc).simulate()
    assert res.status is Status.SUCCESS
    (ph,) = res.contacts
    assert ph.constraint == 3 and ph.t_end == res.t_final
    entry = [i for i in res.impacts if i.t == ph.t_start]
    assert len(entry) == 1 and entry[0] is res.impacts[-1]
    _, _, G, _, _, _ = terms(sc, np.r_[entry[0].psi, entry[0].dpsi_minus], ph.t_start)
    assert -1e-6 < G[2] @ entry[0].dpsi_minus < 0.0     # slower than v_stick (1e-6): the rule's entry
    assert abs(G[2] @ entry[0].dpsi_plus) <= VELOCITY_TOL
    check_phase(sc, res, ph, lambda t: [2])
    assert min(ph.force) > 0.1 * max(ph.force)


# ---------------------------------------------------------- simultaneous impacts --
def impact_at(sc, psi, rates, moving):
    """A state at ``psi`` (two gaps at 0) with normal rates ``rates`` on constraints ``moving``
    (0-based; ψ̇ on the first two joints those normals involve, 0 on the other), and the
    reference's and the oracle's impacts there."""
    x = np.r_[psi, 0.0, 0.0, 0.0]
    _, _, G, _, h, _ = terms(sc, x, 0.0)
    assert np.all(np.abs(h[moving]) <= gap_tol(sc))              # on the wall: the gaps' round-off
    free = [j for j in range(3) if np.any(np.abs(G[moving, j]) > 1e-9)][:2]   # structural zeros out
    dpsi = np.zeros(3)
    dpsi[free] = np.linalg.solve(G[np.ix_(moving, free)], rates)
    x = np.r_[psi, dpsi]
    flow = Flow(sc.params, x, 0.0)
    span = flow.advance(1e-3)
    assert span.status is Status.SUCCESS
    orc = solve(sc.params, x, 0.0, 1e-3)
    assert [(i.t, i.constraint) for i in orc.impacts] == [(i.t, i.constraint) for i in span.impacts]
    np.testing.assert_allclose(orc.impacts[0].dpsi_plus, span.impacts[0].dpsi_plus, rtol=0,
                               atol=VELOCITY_TOL)
    return x, [i for i in span.impacts if i.t == 0.0], flow


@pytest.mark.parametrize("rates", [(-0.6, -0.4), (-0.12, -0.62), (-0.6, -0.01)])
def test_simultaneous_impact_of_o3_and_tip_is_one_impact(rates):
    """Rod 3 flat on the wall (two-point geometry), O3 and the tip approaching at once: one
    impact with A = {O3, tip}, not two sequential ones (e = 0.5)."""
    sc = load_scenario("two-point-contact")
    x, imps, flow = impact_at(sc, sc.x0[:3], rates, [1, 2])
    hd_plus = check_newton(sc, x, imps, [1, 2])
    assert np.all(hd_plus[1:] > 0) and flow.stats["simultaneous_impacts"] == 1
    assert flow.impacts_total == 2
    # sequential impacts (O3 first, then the tip it drives down) would end elsewhere
    v1, _ = newton(sc, x, [1], sc.params.e)
    v2, _ = newton(sc, np.r_[x[:3], v1], [2], sc.params.e)
    assert np.abs(v2 - imps[0].dpsi_plus).max() > 1e-3


@pytest.mark.parametrize("rates", [(-1.0, -0.05), (-0.5, -0.5)])
def test_rule_drops_a_point_whose_percussion_would_be_negative(rates):
    """O2 approaching as fast as (or faster than) the tip: Λ_tip < 0 for A = {O2, tip}, so the
    rule keeps A = {O2} alone, after which the tip separates; one impact record, on O2."""
    sc = v_scenario()
    x, imps, flow = impact_at(sc, V_PSI, rates, [0, 2])
    _, lam_pair = newton(sc, x, [0, 2], sc.params.e)
    assert lam_pair[0] > 0 > lam_pair[1]
    hd_plus = check_newton(sc, x, imps, [0])
    assert hd_plus[2] > 0 and flow.stats["simultaneous_impacts"] == 0


def test_same_geometry_both_points_active_when_both_percussions_are_positive():
    sc = v_scenario()
    x, imps, _ = impact_at(sc, V_PSI, (-0.3, -1.0), [0, 2])
    hd_plus = check_newton(sc, x, imps, [0, 2])
    assert hd_plus[0] > 0 and hd_plus[2] > 0


# ------------------------------------------------------------ plastic two-point drop --
#: two-point geometry with e = 0, rod 3 a little above the wall: O3 lands first (plastic: held),
#: the tip then lands while O3 is held (both held), O3 lifts off, the tip stays
DROP_X0 = [0.0, math.acos(0.8) + 0.02, math.pi / 2 + 0.01, 0.0, 0.0, 0.0]


def drop_params():
    return load_scenario("two-point-contact").params.replace(e=0.0)


def test_plastic_landing_of_a_second_point_while_one_is_held():
    """The tip's plastic impact while O3 is held is one impact on A = {O3, tip} (O3's rate
    stays 0, Λ >= 0), after which both are held (compared with the oracle in test_oracle.py)."""
    p = drop_params()
    sc = load_scenario("two-point-contact")
    f = Flow(p, DROP_X0, 0.0, options=IntegratorOptions(integrator="dopri5", rtol=1e-12, atol=1e-14))
    span = f.advance(3.0, t_out=np.linspace(0.0, 3.0, 301))
    assert span.status is Status.SUCCESS and f.stats["max_held"] == 2
    assert [i.constraint for i in span.impacts] == [2, 3]
    contacts = span.contacts + f.open_contacts()
    assert [(c.constraint, c.t_start) for c in contacts] == [(2, span.impacts[0].t),
                                                            (3, span.impacts[1].t)]
    assert contacts[0].t_end < 3.0 and contacts[1].t_end == 3.0      # O3 leaves first
    tip = span.impacts[1]
    x = np.r_[tip.psi, tip.dpsi_minus]
    vp, lam = newton(sc, x, [1, 2], 0.0)
    assert np.all(lam > 0)
    np.testing.assert_allclose(tip.dpsi_plus, vp, rtol=0, atol=VELOCITY_TOL)
    h = np.array([terms(sc, x, t)[4] for t, x in zip(span.t, span.x)])
    both = (span.t > tip.t) & (span.t < contacts[0].t_end)
    assert both.sum() > 10 and np.abs(h[both][:, 1:]).max() <= gap_tol(sc)


# ------------------------------------------------------------- pauses and spans --
@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_pauses_do_not_change_a_multi_point_run(integrator):
    """The driver pauses every pause_evals evaluations and resumes exactly, also with two points
    held: the same states, tangent map, impacts, contact phases and force samples."""
    sc = load_scenario("two-point-contact")
    grid = np.linspace(0.0, 12.0, 241)

    def run(pause):
        f = Flow(sc.params, sc.x0, 0.0, variational=True, pause_evals=pause,
                 options=IntegratorOptions(integrator=integrator, rtol=1e-10, atol=1e-12))
        span = f.advance(12.0, t_out=grid)
        return f, span, span.contacts + f.open_contacts()
    fa, a, ca = run(10**9)
    fb, b, cb = run(37)
    assert fb.stats["rhs_evaluations"] > 100 * 37 and a.status.ok and len(ca) == 3
    assert np.array_equal(a.x, b.x) and np.array_equal(fa.phi, fb.phi)
    assert [(i.t, i.constraint, *i.dpsi_plus) for i in a.impacts] == \
        [(i.t, i.constraint, *i.dpsi_plus) for i in b.impacts]
    assert [(c.t_start, c.t_end, c.constraint, c.force_t, c.force) for c in ca] == \
        [(c.t_start, c.t_end, c.constraint, c.force_t, c.force) for c in cb]


def test_a_phase_across_spans_keeps_its_force_samples():
    """A flow advanced in two spans: the tip's first phase (t = 0 to 5.44) ends in the second
    span and carries the samples of both, each the KKT force at its state."""
    sc = load_scenario("two-point-contact")
    grid = np.linspace(0.0, 8.0, 161)
    f = Flow(sc.params, sc.x0, 0.0)
    first = f.advance(3.0, t_out=grid[grid <= 3.0])
    assert [c.constraint for c in first.contacts] == [2] and f.held == (3,)
    assert f.open_contact().t_start == 0.0 and f.open_contact().t_end == 3.0
    second = f.advance(8.0, t_out=grid[grid > 3.0])
    tip = second.contacts[0]
    assert tip.constraint == 3 and tip.t_start == 0.0 and tip.t_end == pytest.approx(5.4446, abs=QUOTED)
    ts = np.r_[first.t, second.t]
    xs = np.r_[first.x, second.x]
    inside = (ts > 0.0) & (ts < tip.t_end)
    assert set(ts[inside]) <= set(tip.force_t) and np.any(ts[inside] < 3.0)
    (o3,) = first.contacts
    for t, x in zip(ts[inside], xs[inside]):
        _, lam, _ = held_kkt(sc, x, t, [1, 2] if t < o3.t_end else [2])
        i = int(np.flatnonzero(np.asarray(tip.force_t) == t)[0])
        assert tip.force[i] == pytest.approx(lam[-1], abs=FORCE_TOL * max(1.0, np.abs(lam).max()))
