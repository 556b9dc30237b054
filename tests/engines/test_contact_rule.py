"""The contact rule (the project's CONTACT_RULE, the README's: the generalised Newton rule on an
active set, Eq. 22-23; resting points held as constraints; lift-off where a held point's force
reaches zero; impacts accumulating into rest) on every registered engine that declares it.

The engines come from the registry (:func:`mbxval.engines.engine_classes`), by what they
declare, never by name: the rule's engines have a rigid wall with located impacts
(``"rigid" in capabilities.contact``, ``capabilities.impacts == "located"``: event-driven),
:data:`MULTI` hold or hit several points at once (``multi_contact``), :data:`RESTING` hold a
resting point (``persistent_contact``), :data:`HOLDING` both.  The reference engine is the
yardstick of the comparisons; each test is marked with its engine's family (skipped where the
library is missing).

Independent checks rebuild, at each engine's own states, the KKT system of a held set
(M ψ̈ = r + Gᵀ λ, G ψ̈ = -Ġ ψ̇) and the impact (M Δψ̇ = G_Aᵀ Λ, G_A ψ̇⁺ = -e G_A ψ̇⁻) with NumPy
from the reference model's basic functions (M of Eq. 4, the free field of Eq. 2, the gaps of
Eq. 36 and their gradients: tests/contact_formulas.py); no engine computes with these.

Tolerances, by kind (tests/conftest.py), every engine at the scenarios' settings (its defaults)
unless said; each from a rule every engine satisfies, with the engine's own numbers
(tests/engine_errors.py: its declared error law, its model's crosscheck tolerance AGREE):

* round-off at one state: impact velocities against the NumPy Newton rule on the active set,
  and normal forces against the KKT solve at the engine's own state, through the Delassus
  matrix (condition at most KAPPA = 10 at these states, checked) of the engine's model:
  KAPPA (AGREE + 100 EPS) of their scale, at least VELOCITY_TOL of tests/contact_formulas.py
  (one linear solve); the kinetic-energy loss ½(1 - e²) wᵀ D⁻¹ w to twice that of the larger
  kinetic energy; an impact's ψ̇⁻ is the given state's through the engine's coordinate
  conversions (a few operations each way), 16 EPS of |ψ̇|;
* the engines' contract: held gaps |h| <= gap_tol (the engine's option), no sample below
  -gap_tol; a held point's rate at most the rest definition of the reference's driver,
  1e-12 (1 + |ψ̇|_1), plus the states' error seen through ḣ = ∇h·ψ̇ (true rate 0):
  (Σ|∇h| + Σλ|ψ̇|) × err_x, err_x the states' error from the engine's law;
* a force that is its integrator's multiplier (a held phase discretised) is off the KKT
  force at its state by that discretisation: the discrepancy's own error from the engine's
  law (the discrepancy at the law's finer settings), added to the round-off;
* located to event_tol (the engine's option): the force at a release |λ| <= |dλ/dt| event_tol
  + the force tolerance; the force of a point that stays held changes there by the Delassus
  coupling of the residual, |D_jk / D_jj| |λ_k|, and by the projection the release triggers
  (a held gap within gap_tol and the rates' error, moved along the min-norm correction:
  |∂λ/∂x| |G⁺| δ), plus the force tolerance;
* agreement of two integrations (an engine against the reference): the sum of their errors,
  each from its law (the reference at DOPRI5 rtol 1e-12, CONVERGED_CHECK, its error 1/(1 -
  10^-0.7) of its distance to CONVERGED), plus FLOOR_SAFETY × the reference's arithmetic floor
  (impact accumulations amplify round-off: their ends are the most sensitive times); two
  engines of the same scheme on the same lattice in free flight (the same law) have the same
  truncation error: they differ by the floor only;
* energy balance over a held phase (the wall does no work on held points): |E(b) - E(a) -
  ∫ (P_forcing - P_damping)| <= Simpson's Richardson estimate |S_h - S_2h| plus the states'
  error, from the engine's law: 2 err E + (b - a) err P (each the largest over the phase);
* phase times quoted to four decimals (0.8284, 5.4446, 7.6764): half a unit of the last digit.

Known engine properties that break a derived bound are strict xfails (:data:`FINDINGS`), with
the measurement.
"""
from __future__ import annotations

import math
from itertools import combinations

import numpy as np
import pytest
from contact_formulas import (  # tests/, on pytest's pythonpath
    V_PSI,
    check_newton,
    energy,
    held_kkt,
    newton,
    phases,
    terms,
    v_scenario,
)
from engine_errors import (
    DECADE_FACTOR,
    EPS,
    Bounds,
    check_phase,
    conversion_roundoff,
    force_bounds,
    ladder,
    ladder_values,
    law_error,
    law_of,
    option,
    run,
    same_discretisation,
    scenario,
    velocity_tol,
)
from oracle import solve

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import engine_classes, make_engine
from mbxval.engines.reference import CONVERGED, CONVERGED_CHECK
from mbxval.reference import Status, load_scenario

#: every test here asserts round-off bounds or sub-1e-6 agreements (module docstring)
pytestmark = pytest.mark.tight

CLASSES = engine_classes()


def _rule(cls) -> bool:
    return "rigid" in cls.capabilities.contact and cls.capabilities.impacts == "located"


#: the engines that declare the contact rule, those with several points at once, those that
#: hold a resting point, and both
RULE = [n for n, c in CLASSES.items() if _rule(c)]
MULTI = [n for n in RULE if CLASSES[n].capabilities.multi_contact]
RESTING = [n for n in RULE if CLASSES[n].capabilities.persistent_contact]
HOLDING = [n for n in MULTI if n in RESTING]
#: the yardstick of the comparisons
YARDSTICK = "reference"
SCENARIOS = ("two-point-contact", "unequal-rods-collapse", "unequal-rods")

#: phase times quoted to four decimals are identified to half a unit of the last digit
QUOTED = 5e-5
#: the issue's bound on contact and impact times against the reference
PHASE_TIME_TOL = 1e-6

_MINIMAL_FORCES = ("exudyn-minimal's held force (its wall joint's multiplier, the held phases substepped "
                   "16 times per lattice step) is off the KKT force at its own state by a relative {} at "
                   "N = 1000, 2000, 4000 steps per period: it does not converge in its law's setting h "
                   "(it does in contact_substeps: tests/engines/test_exudyn_held.py)")
_REDUNDANT_ISSUE = ("exudyn-redundant's trapezoidal rule on the lattice step (h^2, its law) is {} off the "
                    "reference's contact and impact times at N = 1000; the issue's 1e-6 would take "
                    "N ~ 1e5 (tests/engines/test_exudyn_held.py)")
#: (test, engine, case) -> what the engine does instead, measured (strict xfails: an engine that
#: starts to meet the bound fails the test, and its entry goes)
FINDINGS = {
    ("forces", "exudyn-minimal", "two-point-contact"): _MINIMAL_FORCES.format("1.5e-7, 8.3e-7, 7.1e-7"),
    ("forces", "exudyn-minimal", "unequal-rods-collapse"): _MINIMAL_FORCES.format("4.0e-8, 3.7e-8, 5.1e-8"),
    ("forces", "exudyn-minimal", "unequal-rods"): _MINIMAL_FORCES.format("2.3e-8, 1.3e-7, 6.5e-8"),
    ("samples", "exudyn-minimal", None): "exudyn-minimal samples a held force at the grid times only, not "
                                         "before and after a change of the held set (O3's release, O3's impact)",
    ("samples", "exudyn-redundant", None): "exudyn-redundant samples a held force at the grid times only, not "
                                           "before and after a change of the held set (O3's release, O3's impact)",
    ("reference", "exudyn-minimal", "two-point-contact"):
        "exudyn-minimal's release times do not converge in h: 2.3e-7, 4.1e-7, 1.8e-7 off the converged "
        "reference at N = 1000, 2000, 4000 (a release is where its multiplier, ~1e-7 accurate, reaches 0)",
    ("reference", "exudyn-minimal", "unequal-rods-collapse"):
        "exudyn-minimal's release time does not converge in h: 8.1e-8, 6.6e-8, 8.2e-8 off the converged "
        "reference at N = 1000, 2000, 4000 (a release is where its multiplier, ~1e-7 accurate, reaches 0)",
    ("issue", "exudyn-minimal", "unequal-rods"):
        "exudyn-minimal's RK4 at the scenario's N = 1000 puts the tip's rest 4.25e-6 late, as the reference "
        "engine's own RK4 on the same lattice does (the issue's 1e-6 needs N = 2000: 2.5e-7)",
    ("issue", "exudyn-redundant", "two-point-contact"): _REDUNDANT_ISSUE.format("1.7e-4 (impacts; contacts 3.1e-5)"),
    ("issue", "exudyn-redundant", "unequal-rods-collapse"): _REDUNDANT_ISSUE.format("2.2e-3"),
    ("issue", "exudyn-redundant", "unequal-rods"): _REDUNDANT_ISSUE.format("1.4e-2"),
}


def engines(names, test: str = "", cases=(None,)):
    """pytest params of ``names`` (× ``cases``), each marked with its engine's family and, where
    :data:`FINDINGS` holds one, a strict xfail."""
    out = []
    for name in names:
        family = CLASSES[name].probe_family
        for case in cases:
            marks = [getattr(pytest.mark, family)] if family else []
            why = FINDINGS.get((test, name, case))
            if why:
                marks.append(pytest.mark.xfail(strict=True, reason=why))
            values = (name,) if case is None else (name, case)
            out.append(pytest.param(*values, marks=marks, id="-".join(str(v) for v in values)))
    return out


def two_point_phases(res):
    """O3's phase (held with the tip) and the tip's two, with their held sets (0-based)."""
    (o3,) = phases(res, 2)
    tip = phases(res, 3)
    return [(o3, lambda t: [1, 2]), (tip[0], lambda t: [1, 2] if t < o3.t_end else [2]),
            (tip[1], lambda t: [2])]


# ------------------------------------------------------------------------- impacts --
def impact_at(name, sc, psi, rates, moving, dpsi=None):
    """A state at ``psi`` (the ``moving`` gaps at 0, 0-based) with normal rates ``rates`` on them
    (ψ̇ on the first joints those normals involve, 0 on the others; or ``dpsi`` itself), and
    engine ``name``'s impacts there, at t = 0 (the oracle's too: the same records)."""
    x = np.r_[psi, 0.0, 0.0, 0.0]
    _, _, G, _, h, _ = terms(sc, x, 0.0)
    p = sc.params  # on the wall: the gaps' round-off (16 EPS of η + 1 + λ2 + λ3)
    assert np.all(np.abs(h[moving]) <= 16 * EPS * (p.eta + 1 + p.lambda2 + p.lambda3))
    if dpsi is None:
        free = [j for j in range(3) if np.any(np.abs(G[moving, j]) > 1e-9)][:len(moving)]
        dpsi = np.zeros(3)
        dpsi[free] = np.linalg.solve(G[np.ix_(moving, free)], rates)
    x = np.r_[psi, dpsi]
    res = make_engine(name, sc).simulate(x0=x, t_end=1e-3, dt_out=1e-3)
    assert res.status is Status.SUCCESS, res.message
    imps = [i for i in res.impacts if i.t == 0.0]
    orc = solve(sc.params, x, 0.0, 1e-3)
    assert [(i.t, i.constraint) for i in orc.impacts] == [(i.t, i.constraint) for i in res.impacts]
    for a, b in zip(orc.impacts, imps):
        np.testing.assert_allclose(a.dpsi_plus, b.dpsi_plus, rtol=0, atol=velocity_tol(name) * max(1.0, np.abs(x[3:]).max()))
    return x, imps, res


def newton_check(name, sc, x, imps, active):
    scale = max(1.0, np.abs(x[3:]).max())
    return check_newton(sc, x, imps, active, tol=velocity_tol(name) * scale,
                        dpsi_minus_tol=conversion_roundoff(x))


def tip_alone_on_the_wall(sc):
    """A pose with O2 and O3 clear of the wall and the tip on it (h3 = 0, Eq. 36)."""
    lam, eta = (1.0, sc.params.lambda2, sc.params.lambda3), sc.params.eta
    for a in np.linspace(1.4, 0.05, 28):  # rods 1 and 2 at angle a from the vertical
        o3 = (lam[0] + lam[1]) * np.cos(a)
        if o3 < eta - 0.05 and o3 + lam[2] > eta:
            return np.array([a, a, np.arccos((eta - o3) / lam[2])])
    raise AssertionError("no pose puts the tip alone on the wall")


@pytest.mark.parametrize("engine", engines(RULE))
def test_one_impact_is_the_newton_rule(engine):
    """The tip alone moving into the wall (two-point-contact's parameters, e = 0.5): one impact
    record, ψ̇⁺ the generalised Newton rule's, the tip leaving the wall."""
    sc = load_scenario("two-point-contact")
    x, imps, res = impact_at(engine, sc, tip_alone_on_the_wall(sc), (-0.5,), [2])
    hd_plus = newton_check(engine, sc, x, imps, [2])
    assert hd_plus[2] > 0 and len(res.impacts) == 1


@pytest.mark.parametrize("rates", [(-0.6, -0.4), (-0.12, -0.62), (-0.6, -0.01)])
@pytest.mark.parametrize("engine", engines(MULTI))
def test_simultaneous_impact_of_o3_and_tip_is_one_impact(engine, rates):
    """Rod 3 flat on the wall (two-point geometry), O3 and the tip approaching at once: one
    impact with A = {O3, tip} (two records, one ψ̇⁺), not two sequential ones (e = 0.5)."""
    sc = load_scenario("two-point-contact")
    x, imps, res = impact_at(engine, sc, sc.x0[:3], rates, [1, 2])
    hd_plus = newton_check(engine, sc, x, imps, [1, 2])
    assert np.all(hd_plus[1:] > 0) and len(res.impacts) == 2
    # sequential impacts (O3 first, then the tip it drives down) would end elsewhere
    v1, _ = newton(sc, x, [1], sc.params.e)
    v2, _ = newton(sc, np.r_[x[:3], v1], [2], sc.params.e)
    assert np.abs(v2 - imps[0].dpsi_plus).max() > 1e-3


@pytest.mark.parametrize("engine", engines(MULTI))
def test_simultaneous_impact_with_every_joint_moving(engine):
    """Rod 3 on the wall moving into it at both ends with every joint moving (ψ̇ = (0.3, -0.4,
    -0.6)): one impact on A = {O3, tip}, the rule's velocities and energy loss."""
    sc = load_scenario("two-point-contact")
    x, imps, _ = impact_at(engine, sc, sc.x0[:3], None, [1, 2], dpsi=[0.3, -0.4, -0.6])
    _, _, G, _, _, _ = terms(sc, x, 0.0)
    assert np.all(G[1:] @ x[3:] < 0)
    newton_check(engine, sc, x, imps, [1, 2])


@pytest.mark.parametrize("rates", [(-1.0, -0.05), (-0.5, -0.5)])
@pytest.mark.parametrize("engine", engines(MULTI))
def test_rule_drops_a_point_whose_percussion_would_be_negative(engine, rates):
    """O2 approaching as fast as (or faster than) the tip: Λ_tip < 0 for A = {O2, tip}, so the
    rule keeps A = {O2} alone, after which the tip separates; one impact record, on O2."""
    sc = v_scenario()
    x, imps, res = impact_at(engine, sc, V_PSI, rates, [0, 2])
    _, lam_pair = newton(sc, x, [0, 2], sc.params.e)
    assert lam_pair[0] > 0 > lam_pair[1]
    hd_plus = newton_check(engine, sc, x, imps, [0])
    assert hd_plus[2] > 0 and len(res.impacts) == 1


@pytest.mark.parametrize("engine", engines(MULTI))
def test_same_geometry_both_points_active_when_both_percussions_are_positive(engine):
    sc = v_scenario()
    x, imps, _ = impact_at(engine, sc, V_PSI, (-0.3, -1.0), [0, 2])
    hd_plus = newton_check(engine, sc, x, imps, [0, 2])
    assert hd_plus[0] > 0 and hd_plus[2] > 0


# ------------------------------------------------------------- two points held --
def two_point(engine) -> Bounds:
    """two-point-contact on ``engine`` (at its law's ladder: the bounds)."""
    return Bounds(engine, "two-point-contact")


@pytest.mark.parametrize("engine", engines(HOLDING))
def test_two_points_rest_together_and_o3_leaves_first(engine):
    """O3 and the tip rest on the wall from t = 0 (the LCP solution: holding either alone
    would push the other into the wall); O3's force reaches 0 near 0.828 and it lifts off;
    the tip stays until ~5.445, rattles (23 impacts), and rests again from ~7.676 to the end;
    along the phases h = 0, λ >= 0 and the forces the KKT solve's at the engine's states."""
    b = two_point(engine)
    sc, res = b.sc, b.res
    assert res.status is Status.SUCCESS, res.message
    assert len(res.impacts) == 23
    (o3,) = phases(res, 2)
    tip = phases(res, 3)
    assert [c.constraint for c in res.contacts] == [2, 3, 3]     # in the order they end
    assert o3.t_start == tip[0].t_start == 0.0                   # both held at once
    assert not [i for i in res.impacts if i.t < tip[0].t_end]   # both rest, then release: no impact
    assert o3.t_end == pytest.approx(0.8284, abs=QUOTED)
    assert tip[0].t_end == pytest.approx(5.4446, abs=QUOTED)
    assert tip[1].t_start == pytest.approx(7.6764, abs=QUOTED) and tip[1].t_end == res.t_final == sc.run.t_end
    x0 = sc.x0
    _, lam, _ = held_kkt(sc, x0, 0.0, [1, 2])
    assert np.all(lam > 0.1)
    for alone, other in (([1], 2), ([2], 1)):
        _, lam1, hdd = held_kkt(sc, x0, 0.0, alone)
        assert lam1[0] < 0.0 or hdd[other] < 0.0
    for phase, rows in two_point_phases(res):
        check_phase(b, res, phase, rows)


@pytest.mark.parametrize("engine", engines(HOLDING))
def test_lift_off_where_the_force_reaches_zero(engine):
    """At O3's lift-off its force has fallen continuously to 0 (end sample ~0, the last grid
    samples extrapolate to 0 within the Taylor remainder), the tip's force stays positive,
    and O3 rises with no impact nearby; the same at the tip's own lift-off."""
    b = two_point(engine)
    sc, res = b.sc, b.res
    (o3,) = phases(res, 2)
    tip = phases(res, 3)[0]
    f, ft = np.asarray(o3.force), np.asarray(o3.force_t)
    assert abs(f[-1]) <= b.release(o3)
    assert min(f[:-1]) > 0.01
    t0, t1, t2 = ft[-4:-1]
    y0, y1, y2 = f[-4:-1]
    slope = (y2 - y1) / (t2 - t1)
    curv = abs(((y2 - y1) / (t2 - t1) - (y1 - y0) / (t1 - t0)) / (0.5 * (t2 - t0)))
    delta = o3.t_end - t2
    assert abs(y2 + slope * delta) <= curv * (delta + (t2 - t1)) * delta + 2 * b.force
    near = [v for t, v in zip(tip.force_t, tip.force) if abs(t - o3.t_end) < 0.1]
    assert near and min(near) > 0.1
    for phase, k in ((o3, 1), (tip, 2)):
        later = (res.t > phase.t_end) & (res.t < phase.t_end + 0.2)
        hk = np.array([terms(sc, x, t)[4][k] for t, x in zip(res.t[later], res.x[later])])
        assert np.all(hk > 0.0) and np.all(np.diff(hk) > 0.0)
        assert not [i for i in res.impacts if abs(i.t - phase.t_end) < 0.5]
    assert abs(tip.force[-1]) <= b.release(tip)


@pytest.mark.parametrize("engine", engines(HOLDING, "samples"))
def test_a_held_force_is_sampled_where_the_held_set_changes(engine):
    """The tip's force has a sample before and one after each change of the set held with it:
    at O3's release it is continuous (the two differ by the Delassus coupling of O3's residual
    force and the projection the release triggers, module docstring), at O3's impact at 11.54
    it jumps, the sample after being the KKT force at the post-impact state."""
    b = two_point(engine)
    sc, res = b.sc, b.res
    (o3,) = phases(res, 2)
    tip = phases(res, 3)
    force = max(bound for _, bound in force_bounds(b, two_point_phases))
    at = np.flatnonzero(np.asarray(tip[0].force_t) == o3.t_end)
    assert len(at) == 2, "no samples where O3 is released"
    before, after = np.asarray(tip[0].force)[at]
    x_rel = res.x[np.searchsorted(res.t, o3.t_end) - 1]
    M, _, G, _, _, _ = terms(sc, x_rel, o3.t_end)
    D = G @ np.linalg.solve(M, G.T)
    step = 1e-6  # central differences of the tip's KKT force in the state (only its size matters)
    dlam = np.array([(held_kkt(sc, x_rel + step * e, o3.t_end, [2])[1][0]
                      - held_kkt(sc, x_rel - step * e, o3.t_end, [2])[1][0]) / (2 * step) for e in np.eye(6)])
    correction = np.linalg.norm(np.linalg.pinv(G[1:]), 2) * max(b.gap, b.rate(x_rel))
    bound = np.abs(dlam).sum() * correction + abs(D[2, 1] / D[2, 2]) * abs(o3.force[-1]) + force
    print(f"{engine}: tip force at O3's release: jump {abs(after - before):.3g}, bound {bound:.3g}")
    assert abs(after - before) <= bound and before > 0.1
    (imp,) = [i for i in res.impacts if i.t > 10.0]
    at = np.flatnonzero(np.asarray(tip[1].force_t) == imp.t)
    assert len(at) == 2, "no samples at O3's impact"
    _, lam_after, _ = held_kkt(sc, np.r_[imp.psi, imp.dpsi_plus], imp.t, [2])
    assert np.asarray(tip[1].force)[at[1]] == pytest.approx(lam_after[0], abs=force * max(1.0, abs(lam_after[0])))


@pytest.mark.parametrize("engine", engines(HOLDING))
def test_held_set_is_the_unique_lcp_solution(engine):
    """At states of the run exactly one subset of the touching points (within gap_tol) meets
    λ >= 0 and ḧ >= 0 outside it (the Delassus matrix is positive definite), and it is the
    engine's held set."""
    b = two_point(engine)
    sc, res = b.sc, b.res
    (o3,) = phases(res, 2)
    for t in (0.2, 0.6, 2.0, 4.0, 9.0):
        x = res.x[np.searchsorted(res.t, t)]
        rows = [1, 2] if t < o3.t_end else [2]
        touching = [k for k in range(3) if abs(terms(sc, x, t)[4][k]) <= b.gap]
        assert touching == rows
        ok = []
        for n in range(len(touching) + 1):
            for sub in combinations(touching, n):
                _, lam, hdd = held_kkt(sc, x, t, sub)
                if np.all(lam >= 0) and all(hdd[j] >= 0 for j in touching if j not in sub):
                    ok.append(list(sub))
        assert ok == [rows]


@pytest.mark.parametrize("engine", engines(HOLDING))
def test_impact_on_a_point_while_another_is_held(engine):
    """t = 11.54: O3 hits while the tip is held; the tip takes part in the impact (Λ_tip >= 0,
    its normal rate stays 0) and stays held."""
    b = two_point(engine)
    sc, res = b.sc, b.res
    late = [i for i in res.impacts if i.t > 10.0]
    assert [i.constraint for i in late] == [2]
    imp = late[0]
    x = np.r_[imp.psi, imp.dpsi_minus]
    vp, lam = newton(sc, x, [1, 2], sc.params.e)
    assert np.all(lam > 0)
    np.testing.assert_allclose(imp.dpsi_plus, vp, rtol=0, atol=velocity_tol(engine) * max(1.0, np.abs(vp).max()))
    tip = phases(res, 3)[1]
    assert tip.t_start < imp.t < tip.t_end


def energy_balance(b: Bounds, lo, hi):
    """|E(t_b) - E(t_a) - ∫ (P_forcing - P_damping) dt| and its bound over the grid samples in
    (lo, hi): an even number of intervals, Simpson's rule with its Richardson estimate, plus
    the states' error from the engine's law (module docstring)."""
    res = b.res
    idx = np.flatnonzero((res.t > lo) & (res.t < hi))
    idx = idx[: 1 + 4 * ((len(idx) - 1) // 4)]
    vals = [np.array([energy(b.sc, r.x[i], r.t[i]) for i in idx]) for r in b.runs]
    E, P = vals[0][:, 0], vals[0][:, 1]
    h = res.t[idx[1]] - res.t[idx[0]]

    def simpson(y, h):
        return h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum())
    work, coarse = simpson(P, h), simpson(P[::2], 2 * h)
    states = (2 * law_error(b.law, [v[:, 0] for v in vals], what=f"{b.name}: E")
              + (res.t[idx[-1]] - res.t[idx[0]]) * law_error(b.law, [v[:, 1] for v in vals], what=f"{b.name}: P"))
    err, bound = abs(E[-1] - E[0] - work), abs(work - coarse) + states
    print(f"{b.name}: energy balance on ({lo:.4g}, {hi:.4g}): {err:.2g} (bound {bound:.2g}, change of E "
          f"{E[-1] - E[0]:.3g})")
    assert err <= bound
    assert abs(E[-1] - E[0]) > 1e3 * bound     # a real balance: E changes


@pytest.mark.parametrize("engine", engines(HOLDING))
def test_energy_balance_through_held_phases(engine):
    """The wall does no work on held points: E(b) - E(a) = ∫ (P_forcing - P_damping) dt on the
    phase with O3 and the tip held and on the one with the tip alone (module docstring; a finer
    output grid, which changes the samples, not the trajectory)."""
    b = Bounds(engine, "two-point-contact", t_end=6.0, dt_out=0.002)
    coarse = two_point(engine).res
    for p, q in zip(b.res.contacts, coarse.contacts):
        assert (p.constraint, p.t_start, p.t_end) == (q.constraint, q.t_start, q.t_end)
    (o3,) = phases(b.res, 2)
    tip = phases(b.res, 3)[0]
    for lo, hi in ((0.0, o3.t_end), (o3.t_end, tip.t_end)):
        energy_balance(b, lo, hi)


def single_rest(res):
    """The tip's one phase of the collapse or the accumulation, held alone."""
    (ph,) = res.contacts
    return [(ph, lambda t: [2])]


FORCE_PHASES = {"two-point-contact": two_point_phases, "unequal-rods-collapse": single_rest,
                "unequal-rods": single_rest}


@pytest.mark.parametrize("engine,name", engines(HOLDING, "forces", SCENARIOS))
def test_held_forces_are_the_kkt_solve(engine, name):
    """Along every phase of the built-in contact scenarios the held points' forces are the KKT
    solve's at the engine's own states (the held set the rule's), to the force tolerance of
    the engine's model plus the force's own discretisation error from the engine's law."""
    b = Bounds(engine, name)
    for worst, bound in force_bounds(b, FORCE_PHASES[name]):
        print(f"{engine} on {name}: force against the KKT solve {worst:.3g} (bound {bound:.3g})")
        assert worst <= bound


# ------------------------------------------------- the contact scenarios against the reference --
def times(res) -> dict:
    """What is compared: contact start/end times, impact times, the final state."""
    return {"contacts": [t for c in res.contacts for t in (c.t_start, c.t_end)],
            "impacts": res.impact_times, "x_final": res.x_final}


@pytest.mark.parametrize("engine,name", engines([n for n in HOLDING if n != YARDSTICK], "reference", SCENARIOS))
def test_contact_scenarios_match_the_reference(engine, name):
    """The same contact phases and impacts as the reference (DOPRI5 at rtol 1e-12), their times
    and the final state within the two engines' errors, each from its law, plus the floor
    (module docstring)."""
    law, runs = ladder(engine, name)
    res = runs[0]
    ref = run(YARDSTICK, name, options=CONVERGED_CHECK)
    conv = run(YARDSTICK, name, options=CONVERGED)
    assert res.status is Status.SUCCESS and ref.status is Status.SUCCESS
    assert [c.constraint for c in res.contacts] == [c.constraint for c in ref.contacts]
    assert list(res.impact_constraints) == list(ref.impact_constraints)
    floor = arithmetic_spread(scenario(name), CONVERGED_CHECK)
    got, mine, yard = times(res), [times(r) for r in runs], (times(ref), times(conv))
    for key in got:
        diff = float(np.abs(np.asarray(got[key]) - yard[0][key]).max())
        tol = (law_error(law, [m[key] for m in mine], what=f"{engine}: {key}")
               + DECADE_FACTOR * float(np.abs(np.asarray(yard[0][key]) - yard[1][key]).max())
               + FLOOR_SAFETY * floor[key])
        print(f"{engine} on {name}, {key}: {diff:.3g} from the reference, derived {tol:.3g}")
        assert diff <= tol, (key, diff, tol)


@pytest.mark.parametrize("engine,name", engines([n for n in HOLDING if n != YARDSTICK], "issue", SCENARIOS))
def test_contact_times_within_the_issues_bound(engine, name):
    """The issue's requirement: at its defaults, every contact start and end and every impact
    within 1e-6 of the rule's: the distance to the reference (DOPRI5 at rtol 1e-12) plus the
    reference's own error (DECADE_FACTOR × its distance to CONVERGED, plus the floor)."""
    res, ref = run(engine, name), run(YARDSTICK, name, options=CONVERGED_CHECK)
    got, yard, conv = times(res), times(ref), times(run(YARDSTICK, name, options=CONVERGED))
    floor = arithmetic_spread(scenario(name), CONVERGED_CHECK)
    for k in ("contacts", "impacts"):
        own = DECADE_FACTOR * float(np.abs(np.asarray(yard[k]) - conv[k]).max()) + FLOOR_SAFETY * floor[k]
        diff = float(np.abs(np.asarray(got[k]) - yard[k]).max())
        print(f"{engine} on {name}: {k} {diff:.3g} from the reference, its own error {own:.3g}")
        assert diff + own <= PHASE_TIME_TOL, (k, diff, own)


@pytest.mark.parametrize("engine", engines(RESTING))
def test_collapse_comes_to_rest_and_lifts_off(engine):
    """unequal-rods-collapse (e = 0.9): the tip's impacts accumulate, it rests (held) with
    λ > 0, λ falls to 0 and it lifts off, leaving the wall; the wall does no work while it is
    held (the energy balance)."""
    b = Bounds(engine, "unequal-rods-collapse")
    res = b.res
    assert res.status is Status.SUCCESS, res.message
    (ph,) = res.contacts
    assert ph.constraint == 3 and ph.t_end < res.t_final
    check_phase(b, res, ph, lambda t: [2])
    f = np.asarray(ph.force)
    assert f[1:-1].min() > 0 and abs(f[-1]) <= b.release(ph)
    after = (res.t > ph.t_end) & (res.t < ph.t_end + 0.05)
    h3 = np.array([terms(b.sc, x, t)[4][2] for t, x in zip(res.t[after], res.x[after])])
    assert after.any() and np.all(h3 > 0)
    energy_balance(b, ph.t_start, ph.t_end)


@pytest.mark.parametrize("engine", engines(RESTING))
def test_stick_pressed_point_stays_and_entry_is_one_impact(engine):
    """unequal-rods (e = 0.8): the tip's impacts accumulate near t = 50; the impact slower than
    v_stick is the one record of the entry (post normal rate 0, no second zero-interval
    impact), and the tip, pressed by the forcing, stays on the wall to the end with λ > 0."""
    b = Bounds(engine, "unequal-rods")
    res = b.res
    assert res.status is Status.SUCCESS, res.message
    (ph,) = res.contacts
    assert ph.constraint == 3 and ph.t_end == res.t_final
    entry = [i for i in res.impacts if i.t == ph.t_start]
    assert len(entry) == 1 and entry[0] is res.impacts[-1]
    x = np.r_[entry[0].psi, entry[0].dpsi_minus]
    _, _, G, _, _, _ = terms(b.sc, x, ph.t_start)
    v_stick = option(make_engine(engine, b.sc), "v_stick")
    assert -v_stick < G[2] @ entry[0].dpsi_minus < 0.0     # slower than v_stick: the rule's entry
    assert abs(G[2] @ entry[0].dpsi_plus) <= velocity_tol(engine) * max(1.0, np.abs(x[3:]).max())
    assert not np.any(np.diff(res.impact_times) == 0.0)
    check_phase(b, res, ph, lambda t: [2])
    assert min(ph.force) > 0.1 * max(ph.force)


#: two-point geometry with e = 0, rod 3 a little above the wall: O3 lands first (plastic: held),
#: the tip then lands while O3 is held (both held), O3 lifts off, the tip stays
DROP_X0 = [0.0, math.acos(0.8) + 0.02, math.pi / 2 + 0.01, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("engine", engines(HOLDING))
def test_plastic_landing_of_a_second_point_while_one_is_held(engine):
    """The tip's plastic impact while O3 is held is one impact on A = {O3, tip} (O3's rate
    stays 0, Λ >= 0), after which both are held until O3 lifts off (the reference against the
    oracle in test_oracle.py)."""
    sc = load_scenario("two-point-contact").with_params(e=0.0)
    eng = make_engine(engine, sc)
    res = eng.simulate(x0=DROP_X0, t_end=3.0, dt_out=0.01)
    assert res.status is Status.SUCCESS, res.message
    assert [i.constraint for i in res.impacts] == [2, 3]
    assert [(c.constraint, c.t_start) for c in res.contacts] == [(2, res.impacts[0].t), (3, res.impacts[1].t)]
    assert res.contacts[0].t_end < 3.0 and res.contacts[1].t_end == 3.0      # O3 leaves first
    tip = res.impacts[1]
    x = np.r_[tip.psi, tip.dpsi_minus]
    vp, lam = newton(sc, x, [1, 2], 0.0)
    assert np.all(lam > 0)
    np.testing.assert_allclose(tip.dpsi_plus, vp, rtol=0, atol=velocity_tol(engine) * max(1.0, np.abs(vp).max()))
    h = np.array([terms(sc, x, t)[4] for t, x in zip(res.t, res.x)])
    both = (res.t > tip.t) & (res.t < res.contacts[0].t_end)
    assert both.sum() > 10 and np.abs(h[both][:, 1:]).max() <= option(eng, "gap_tol")


@pytest.mark.parametrize("engine", engines(HOLDING))
def test_a_resting_start_stays_held(engine):
    """From a state with only the tip on the wall, at rest and pressed (the engine's own state
    at t = 1 of two-point-contact), over [1, 3] the tip stays held: one phase over the whole
    run, force positive, no impact -- and the motion is the reference's constrained motion from
    the same state (which, from a tip within gap_tol of the wall but not on it to its own
    round-off, falls onto the wall and rattles into the rest within 1e-5) within the two
    engines' errors, each from its law from that state, plus the floor of the reference's run
    to t = 3."""
    sc = scenario("two-point-contact")
    x1 = run(engine, "two-point-contact", t_end=1.0, dt_out=0.0).x_final
    eng = make_engine(engine, sc)
    h = terms(sc, x1, 1.0)[4]
    assert abs(h[2]) <= option(eng, "gap_tol") and h[1] > option(eng, "gap_tol")   # O3 off the wall

    def ladder_from(name):
        law = make_engine(name, sc).error_law()
        return law, [make_engine(name, sc, **law.options_at(v)).simulate(x0=x1, t0=1.0, t_end=3.0, dt_out=0.0)
                     for v in ladder_values(law)]
    law, runs = ladder_from(engine)
    r = runs[0]
    assert r.status is Status.SUCCESS and not r.impacts
    (phase,) = r.contacts
    assert (phase.constraint, phase.t_start, phase.t_end) == (3, 1.0, 3.0)
    assert min(phase.force) > 0 and max(abs(terms(sc, x, 0.0)[4][2]) for x in r.x) <= option(eng, "gap_tol")
    ref_law, refs = ladder_from(YARDSTICK)
    assert [(c.constraint, c.t_end) for c in refs[0].contacts] == [(3, 3.0)]
    assert refs[0].contacts[0].t_start < 1.0 + 1e-5 and all(i.constraint == 3 for i in refs[0].impacts)
    tol = (law_error(law, [q.x_final for q in runs]) + law_error(ref_law, [q.x_final for q in refs])
           + FLOOR_SAFETY * arithmetic_spread(sc, t_end=3.0, dt_out=0.0)["x_final"])
    diff = float(np.abs(r.x_final - refs[0].x_final).max())
    print(f"{engine}: held motion {diff:.3g} from the reference's, derived {tol:.3g}")
    assert diff <= tol


# ------------------------------------------------------------ persistent_contact = false --
@pytest.mark.parametrize("engine", engines([n for n in RESTING if n != YARDSTICK]))
def test_persistent_contact_false_stops_like_the_reference(engine):
    """persistent_contact = false: the collapse stops with IMPACT_ACCUMULATION at the impact
    where the reference engine with the same option stops, within the two engines' errors from
    their laws (none when they run the same scheme on the same lattice: the same discrete
    problem) plus FLOOR_SAFETY × the reference's arithmetic floor of the run."""
    name, off = "unequal-rods-collapse", {"persistent_contact": False}
    r, ref = run(engine, name, options=off, dt_out=0.0), run(YARDSTICK, name, options=off, dt_out=0.0)
    assert r.status is Status.IMPACT_ACCUMULATION and ref.status is Status.IMPACT_ACCUMULATION
    assert "constraint 3" in r.message and not r.contacts
    floor = arithmetic_spread(scenario(name), off, dt_out=0.0)
    errors = 0.0
    if not same_discretisation(law_of(engine, name), law_of(YARDSTICK, name)):
        for who in (engine, YARDSTICK):
            law, runs = ladder(who, name, options=off, dt_out=0.0)
            errors += law_error(law, [q.t_final for q in runs], what=f"{who}: stop")
    tol = errors + FLOOR_SAFETY * floor["t_final"]
    print(f"{engine}: stops {r.t_final - ref.t_final:.3g} from the reference, derived {tol:.3g}")
    assert abs(r.t_final - ref.t_final) <= tol


@pytest.mark.parametrize("engine", engines(RESTING))
def test_two_resting_points_without_persistent_contact_stop_clearly(engine):
    """With persistent_contact off, the two points resting at t = 0 stop the run at once, with
    a message naming the rule."""
    res = make_engine(engine, scenario("two-point-contact"), persistent_contact=False).simulate(t_end=1.0)
    assert res.status is Status.IMPACT_ACCUMULATION and res.t_final == 0.0
    assert "t = 0" in res.message and "persistent contact is disabled" in res.message


def test_the_oracle_stops_two_resting_points_without_persistent_contact():
    """The reference's independent oracle (tests/oracle.py) stops there too, at t = 0."""
    sc = scenario("two-point-contact")
    orc = solve(sc.params, sc.x0, 0.0, 1.0, persistent_contact=False)
    assert orc.status is Status.IMPACT_ACCUMULATION and orc.t_final == 0.0
    assert "persistent contact is disabled" in orc.message
