"""The Pinocchio engine's contact rule (the project's CONTACT_RULE): held sets, releases,
simultaneous impacts, contact forces -- checked against the reference model's formulas.

Independent checks use the reference model (M of Eq. 4, the free field of Eq. 2, the gaps of
Eq. 36 and their gradients) to rebuild, at the engine's own states, the KKT system of the held
set (M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the impact (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻); the
engine computes them with Pinocchio (forwardDynamics, impulseDynamics).

Tolerances, by kind (tests/conftest.py), the engine at the scenarios' rtol = 1e-10, atol =
1e-12, event_tol = 1e-12:

* the engine's contract: gaps of held points |h| <= gap_tol (drift is projected back at
  0.1 gap_tol), no gap below -gap_tol;
* the two models' agreement at one state: Pinocchio's M and gap Jacobians are the reference's
  to the crosscheck's tolerance (MODELS_AGREE, 1e-12 relative), so normal forces against the
  reference KKT at the same state agree to KAPPA × (MODELS_AGREE + 100 EPS) of their scale
  (the Delassus matrix's condition, at most KAPPA = 10 here, checked, amplifies a relative
  change of the model; 100 EPS the solves' round-off), :data:`FORCE_TOL`; a force may fall
  below 0 by that much only; impact velocities likewise (a solve with the Delassus matrix);
* held rates: held at the acceleration level, a held point's rate is the states' error seen
  through ḣ = ∇h·ψ̇ (true rate 0): |ḣ| <= (Σ|∇h| + Σλ|ψ̇|) × the states' error, estimated
  a posteriori, 25/24 |run(τ) - run(τ/100)| (DOP853's law, test_oracle.py);
* located to event_tol: the force at a release |λ| <= |dλ/dt| event_tol + FORCE_TOL (dλ/dt
  from the last grid samples); the other held point's force changes there by the projection
  the release triggers (a drift of at most 0.1 gap_tol in its gaps, and the rates' error,
  moved along the min-norm correction: |∂λ/∂x| |G⁺| δ) plus the Delassus coupling of the
  released point's residual force;
* energy balance within a contact phase (the wall does no work there): Simpson's rule S_h on
  the output grid, bound = |S_h - S_2h| (the quadrature, conservatively) plus the states'
  error (25/24 (|ΔE(a)| + |ΔE(b)| + (b - a) max |ΔP|), ΔE, ΔP against the run at τ/100);
* agreement of two integrations: contact start/end against the reference engine within the
  two engines' errors (the reference's RK4 from 1000, 2000, 4000 steps per period, or its
  DOPRI5 at rtol 1e-12 against the converged 1e-13; Pinocchio's from τ/100) plus
  FLOOR_SAFETY × the reference's arithmetic floor (impact accumulations amplify round-off:
  their ends are the most sensitive times), a bound that must be below the issue's 1e-6.
  unequal-rods: the reference at DOPRI5 rtol 1e-12 (its default RK4 at 1000 steps per period
  is 4.2e-6 off the converged start, above the issue's 1e-6);
* phase times quoted to four decimals (0.8284, 5.4446, 7.6764): half a unit of the last digit.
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

from mbxval.comparisons.analysis.crosscheck import tolerance as crosscheck_tolerance
from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.pinocchio import PinocchioEngine
from mbxval.engines.pinocchio.contact import Units, held_set, subsets
from mbxval.engines.plumbing import GAP_TOL
from mbxval.engines.reference import CONVERGED
from mbxval.reference import Status, load_scenario

#: every test asserts round-off bounds or sub-1e-6 agreements (module docstring)
pytestmark = [pytest.mark.pinocchio, pytest.mark.tight]

EPS = float(np.finfo(float).eps)
EVENT_TOL = 1e-12
#: Pinocchio's and the reference's models agree to this, relative (the crosscheck's tolerance)
MODELS_AGREE = max(crosscheck_tolerance("pinocchio", q) for q in ("mass_matrix", "gap_gradients", "gaps"))
#: the Delassus matrices' condition at these scenarios' held states is below this (checked)
KAPPA = 10.0
#: forces and impact velocities of O(1) against a solve at the same state (module docstring)
FORCE_TOL = KAPPA * (MODELS_AGREE + 100 * EPS)
#: the issue's bound on contact times: the derived agreement with the reference must be below it
PHASE_TIME_TOL = 1e-6
#: DOP853 / DOPRI5 at rtol τ against τ/100: error(τ) <= 25/24 |run(τ) - run(τ/100)|
ADAPTIVE_FACTOR = 25 / 24
#: DOPRI5 at rtol τ against τ/10: error(τ) <= E / (1 - 10^-0.7)
DECADE_FACTOR = 1 / (1 - 10**-0.7)
#: RK4's ladder N -> 2N contracts by at least 2^-3.8 (test_rk4_converges_with_order_4)
RK4_RHO = 2.0**-3.8
#: phase times quoted to four decimals are identified to half a unit of the last digit
QUOTED = 5e-5
#: the reference engine tight (its default RK4 is 4.2e-6 off on unequal-rods' contact start)
REF_TIGHT = dict(integrator="dopri5", rtol=1e-12, atol=1e-14)


def finer(sc, **simulate):
    """Pinocchio at a hundredth of the scenario's tolerances (the error estimate's partner)."""
    return make_engine("pinocchio", sc, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100).simulate(**simulate)


def state_error(res, fine) -> float:
    """The run's state error estimate over its samples, 25/24 |run(τ) - run(τ/100)|."""
    assert np.array_equal(res.t, fine.t)
    return ADAPTIVE_FACTOR * float(np.abs(res.x - fine.x).max())


def rate_drift_bound(sc, x, err) -> float:
    """|ḣ| a held point may show (module docstring): (Σ|∇h| + Σλ|ψ̇|) × the states' error."""
    _, _, G, _, _, _ = terms(sc, x, 0.0)
    lam = np.array([1.0, sc.params.lambda2, sc.params.lambda3])
    return (np.abs(G).sum(axis=1).max() + lam.sum() * np.abs(x[3:]).max()) * err


# ------------------------------------------------------------ reference formulas --
def check_phase(sc, res, phase, rows_at, err):
    """Along a phase: the gap held at 0, λ >= 0 (and equal to the reference KKT at the engine's
    states), samples at the start, the end and every grid time inside; ``err`` the run's state
    error estimate (:func:`state_error`)."""
    k = phase.constraint - 1
    ft, f = np.asarray(phase.force_t), np.asarray(phase.force)
    assert ft[0] == phase.t_start and ft[-1] == phase.t_end
    assert np.all(np.diff(ft) >= 0) and np.all(f >= -FORCE_TOL * max(1.0, np.abs(f).max()))
    inside = (res.t > phase.t_start) & (res.t < phase.t_end)
    assert set(res.t[inside]) <= set(ft)
    for t, x in zip(res.t[inside], res.x[inside]):
        rows = rows_at(t)
        M, _, G, _, h, hd = terms(sc, x, t)
        assert abs(h[k]) <= GAP_TOL and abs(hd[k]) <= rate_drift_bound(sc, x, err)
        assert np.linalg.cond(G[rows] @ np.linalg.solve(M, G[rows].T)) <= KAPPA   # FORCE_TOL's premise
        _, lam, hdd = held_kkt(sc, x, t, rows)
        assert np.all(lam >= 0.0)
        for j in set(range(3)) - set(rows):
            assert h[j] > 0.0 or hdd[j] >= 0.0  # off the wall, or at rest and not pressed
        i = int(np.flatnonzero(ft == t)[0])
        assert f[i] == pytest.approx(lam[rows.index(k)], abs=FORCE_TOL * max(1.0, np.abs(lam).max()))


def release_bound(phase):
    """|λ| allowed at a release located to event_tol: |dλ/dt| event_tol + FORCE_TOL."""
    (t1, t2), (y1, y2) = phase.force_t[-3:-1], phase.force[-3:-1]
    return abs((y2 - y1) / (t2 - t1)) * EVENT_TOL + FORCE_TOL


def energy_balance(sc, res, lo, hi, finer_res):
    """|E(t_b) - E(t_a) - ∫ (P_forcing - P_damping) dt| and its bound over grid samples in
    (lo, hi): an even number of intervals, Simpson's rule with its Richardson estimate, plus
    the states' error from the run at τ/100 (module docstring)."""
    idx = np.flatnonzero((res.t > lo) & (res.t < hi))
    idx = idx[: 1 + 4 * ((len(idx) - 1) // 4)]
    vals = np.array([energy(sc, res.x[i], res.t[i]) for i in idx])
    ref = np.array([energy(sc, finer_res.x[i], finer_res.t[i]) for i in idx])
    E, P = vals[:, 0], vals[:, 1]
    dt = res.t[idx[1]] - res.t[idx[0]]

    def simpson(y, h):
        return h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum())
    work, coarse = simpson(P, dt), simpson(P[::2], 2 * dt)
    d = np.abs(vals - ref)
    states = ADAPTIVE_FACTOR * (d[0, 0] + d[-1, 0] + (res.t[idx[-1]] - res.t[idx[0]]) * d[:, 1].max())
    return abs(E[-1] - E[0] - work), abs(work - coarse) + states


# ------------------------------------------------------------------- fixtures --
@pytest.fixture(scope="module")
def two_point():
    sc = load_scenario("two-point-contact")
    return sc, make_engine("pinocchio", sc).simulate()


@pytest.fixture(scope="module")
def two_point_err(two_point):
    """The two-point run's state error estimate (:func:`state_error`)."""
    sc, res = two_point
    return state_error(res, finer(sc))


@pytest.fixture(scope="module")
def collapse():
    sc = load_scenario("unequal-rods-collapse")
    return (sc, make_engine("pinocchio", sc).simulate(), make_engine("reference", sc).simulate(),
            finer(sc))


@pytest.fixture(scope="module")
def accumulation():
    sc = load_scenario("unequal-rods")
    return (sc, make_engine("pinocchio", sc).simulate(),
            make_engine("reference", sc, **REF_TIGHT).simulate(), finer(sc))


def phase_times(a, b) -> float:
    """Largest difference of two runs' contact start/end times (same phases)."""
    assert [c.constraint for c in a.contacts] == [c.constraint for c in b.contacts]
    return max(max(abs(p.t_start - q.t_start), abs(p.t_end - q.t_end)) for p, q in zip(a.contacts, b.contacts))


def test_capabilities_declare_multi_contact():
    caps = PinocchioEngine.capabilities
    assert caps.persistent_contact and caps.multi_contact
    assert caps.to_dict()["multi_contact"] is True


# ------------------------------------------------------------- two points held --
def test_two_points_rest_together_and_o3_leaves_first(two_point, two_point_err):
    """O3 and the tip rest on the wall from t = 0; O3's force reaches 0 near 0.828 and it
    lifts off; the tip stays until ~5.445, later rattles and rests again from ~7.676."""
    sc, res = two_point
    assert res.status is Status.SUCCESS
    (o3,) = phases(res, 2)
    tip = phases(res, 3)
    assert len(tip) == 2
    assert o3.t_start == tip[0].t_start == 0.0
    assert o3.t_end == pytest.approx(0.8284, abs=QUOTED)
    assert tip[0].t_end == pytest.approx(5.4446, abs=QUOTED)
    assert tip[1].t_start == pytest.approx(7.6764, abs=QUOTED) and tip[1].t_end == res.t_final
    # H = {O3, tip} is the LCP solution at t = 0 (reference formulas): both forces positive,
    # and holding either point alone would push the other into the wall
    x0 = sc.x0
    _, lam, _ = held_kkt(sc, x0, 0.0, [1, 2])
    assert np.all(lam > 0.1)
    for alone, other in (([1], 2), ([2], 1)):
        _, lam1, hdd = held_kkt(sc, x0, 0.0, alone)
        assert lam1[0] < 0.0 or hdd[other] < 0.0
    # along the phases: h = 0, λ >= 0, forces equal to the reference KKT at the same states
    check_phase(sc, res, o3, lambda t: [1, 2], two_point_err)
    check_phase(sc, res, tip[0], lambda t: [1, 2] if t < o3.t_end else [2], two_point_err)
    check_phase(sc, res, tip[1], lambda t: [2], two_point_err)


def test_release_is_where_the_force_reaches_zero(two_point, two_point_err):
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
    assert abs(y2 + slope * delta) <= curv * (delta + (t2 - t1)) * delta + 2 * FORCE_TOL
    # the tip's force is continuous through the release: its values before and after H changes
    # differ by the projection the release triggers and O3's residual force through the
    # Delassus coupling (module docstring)
    at = np.flatnonzero(np.asarray(tip.force_t) == o3.t_end)
    assert len(at) == 2
    before, after_ = np.asarray(tip.force)[at]
    x_rel = res.x[np.searchsorted(res.t, o3.t_end) - 1]
    M, _, G, _, _, _ = terms(sc, x_rel, o3.t_end)
    D = G @ np.linalg.solve(M, G.T)
    step = 1e-6  # central differences of the tip's KKT force in the state (only its size matters)
    dlam = np.array([(held_kkt(sc, x_rel + step * e, o3.t_end, [2])[1][0]
                      - held_kkt(sc, x_rel - step * e, o3.t_end, [2])[1][0]) / (2 * step) for e in np.eye(6)])
    correction = np.linalg.norm(np.linalg.pinv(G[1:]), 2) * max(0.1 * GAP_TOL, rate_drift_bound(sc, x_rel, two_point_err))
    bound = np.abs(dlam).sum() * correction + abs(D[2, 1] / D[2, 2]) * abs(o3.force[-1]) + FORCE_TOL
    print(f"tip force at O3's release: jump {abs(after_ - before):.3g}, bound {bound:.3g}")
    assert abs(after_ - before) <= bound and before > 0.01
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
    fine = finer(sc, dt_out=0.002, t_end=6.0)
    for lo, hi in ((0.0, o3.t_end), (o3.t_end, tip.t_end)):
        err, bound = energy_balance(sc, res, lo, hi, fine)
        print(f"energy balance on ({lo:.4g}, {hi:.4g}): {err:.3g}, bound {bound:.3g}")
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
    sc, res, ref, fine = collapse
    assert res.status is Status.SUCCESS and ref.status is Status.SUCCESS
    assert [c.constraint for c in res.contacts] == [c.constraint for c in ref.contacts] == [3]
    (ph,) = res.contacts
    # the two engines' errors plus the floor (module docstring); measured 1.4e-8 (the start)
    r2, r4 = (make_engine("reference", sc, steps_per_period=n).simulate() for n in (2000, 4000))
    e1, e2 = phase_times(ref, r2), phase_times(r2, r4)
    rho = max(e2 / e1, RK4_RHO)
    assert rho < 0.5, (e1, e2)
    tol = (e1 / (1 - rho) + ADAPTIVE_FACTOR * phase_times(res, fine)
           + FLOOR_SAFETY * arithmetic_spread(sc)["contacts"])
    print(f"collapse, pinocchio vs reference: {phase_times(res, ref):.3g}, derived {tol:.3g}")
    assert phase_times(res, ref) <= tol <= PHASE_TIME_TOL
    check_phase(sc, res, ph, lambda t: [2], state_error(res, fine))
    f = np.asarray(ph.force)
    assert f[1:-1].min() > 0 and abs(f[-1]) <= release_bound(ph)
    after = (res.t > ph.t_end) & (res.t < ph.t_end + 0.05)
    h3 = np.array([terms(sc, x, t)[4][2] for t, x in zip(res.t[after], res.x[after])])
    assert np.all(h3 > 0)
    err, bound = energy_balance(sc, res, ph.t_start, ph.t_end, fine)
    assert err <= bound


def test_stick_pressed_point_stays_and_entry_is_one_impact(accumulation):
    """e = 0.8: the tip's impacts accumulate near t = 50; the impact slower than v_stick is the
    one record of the entry (post normal rate 0, no second zero-rate impact), and the pressed
    tip stays on the wall to the end with λ > 0; start agrees with the converged reference."""
    sc, res, ref, fine = accumulation
    assert res.status is Status.SUCCESS and ref.status is Status.SUCCESS
    (ph,), (rp,) = res.contacts, ref.contacts
    assert ph.constraint == rp.constraint == 3 and ph.t_end == res.t_final
    # the two engines' errors plus the floor (module docstring); measured 1.4e-9
    conv = make_engine("reference", sc, **CONVERGED).simulate()
    tol = (DECADE_FACTOR * phase_times(ref, conv) + ADAPTIVE_FACTOR * phase_times(res, fine)
           + FLOOR_SAFETY * arithmetic_spread(sc, REF_TIGHT)["contacts"])
    print(f"accumulation, pinocchio vs reference: {phase_times(res, ref):.3g}, derived {tol:.3g}")
    assert phase_times(res, ref) <= tol <= PHASE_TIME_TOL
    assert len(res.impacts) == len(ref.impacts)
    entry = [i for i in res.impacts if i.t == ph.t_start]
    assert len(entry) == 1 and entry[0] is res.impacts[-1]
    _, _, G, _, _, _ = terms(sc, np.r_[entry[0].psi, entry[0].dpsi_minus], ph.t_start)
    assert -1e-6 < G[2] @ entry[0].dpsi_minus < 0.0     # slower than v_stick (1e-6): the rule's entry
    assert abs(G[2] @ entry[0].dpsi_plus) <= VELOCITY_TOL
    assert not np.any(np.diff(res.impact_times) == 0.0)
    check_phase(sc, res, ph, lambda t: [2], state_error(res, fine))
    assert min(ph.force) > 0.1 * max(ph.force)


# ---------------------------------------------------------- simultaneous impacts --
def conversion_roundoff(x) -> float:
    """The engine's ψ̇⁻ is the given state's through its conversion to relative angles in its own
    time and back (a few operations each): 16 EPS of |ψ̇|."""
    return 16 * EPS * max(1.0, np.abs(x[3:]).max())


def impact_at(sc, psi, rates, moving):
    """A state at ``psi`` (two gaps at 0) with normal rates ``rates`` on constraints ``moving``
    (0-based; ψ̇ on the first two joints those normals involve, 0 on the other), and the
    engine's impacts there."""
    x = np.r_[psi, 0.0, 0.0, 0.0]
    _, _, G, _, h, _ = terms(sc, x, 0.0)
    p = sc.params  # on the wall: the gaps' round-off (16 EPS of η + 1 + λ2 + λ3)
    assert np.all(np.abs(h[moving]) <= 16 * EPS * (p.eta + 1 + p.lambda2 + p.lambda3))
    free = [j for j in range(3) if np.any(np.abs(G[moving, j]) > 1e-9)][:2]   # structural zeros out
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
    hd_plus = check_newton(sc, x, imps, [1, 2], dpsi_minus_tol=conversion_roundoff(x))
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
    hd_plus = check_newton(sc, x, imps, [0], dpsi_minus_tol=conversion_roundoff(x))
    assert hd_plus[2] > 0


def test_same_geometry_both_points_active_when_both_percussions_are_positive():
    sc = v_scenario()
    x, imps, _ = impact_at(sc, V_PSI, (-0.3, -1.0), [0, 2])
    hd_plus = check_newton(sc, x, imps, [0, 2], dpsi_minus_tol=conversion_roundoff(x))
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
    # the impulse through the Delassus matrix of Pinocchio's model (FORCE_TOL relative)
    np.testing.assert_allclose(imp.dpsi_plus, vp, rtol=0, atol=FORCE_TOL * max(1.0, np.abs(vp).max()))
    tip = phases(res, 3)[1]
    assert tip.t_start < imp.t < tip.t_end
    at = np.flatnonzero(np.asarray(tip.force_t) == imp.t)
    assert len(at) == 2  # the force before and after the impact
