"""Resting contact, several points at once and the penalty wall of the Exudyn engines, on the
built-in contact scenarios, against the reference engine (pinocchio for two-point-contact,
which the reference engine does not hold yet) and against the reference model's formulas
(tests may use them; the engines never do).

Scenarios: ``unequal-rods`` (e = 0.8, run to 20 s = 69.77: the tip rests on [50.06, 53.92]
and [62.00, 65.28]), ``unequal-rods-collapse`` (e = 0.9: ~120 collapse impacts, rest on
[6.075, 8.280], lift-off), ``two-point-contact`` (O3 and the tip rest together from t = 0,
O3 lifts off at 0.828, the tip at 5.445, rests again from 7.676).

Measured (``python -m pytest tests/engines/test_exudyn_contact.py``; contact start/end
errors against the reference, final-state error, all non-dimensional):

* exudyn-minimal (RK4 on the lattice, held phases by Exudyn's implicit trapezoidal rule at
  16 substeps): collapse start -2.8e-10, end +8.1e-8, final 6.0e-7; two-point ends +1.6e-9,
  +1.2e-7, start +2.3e-7, final 3.2e-7; unequal-rods starts +6.4e-10, -2.4e-7, ends
  +1.5e-7, +5.0e-7, final 3.5e-6.  The held phases' error is second order in the substep
  (collapse end 3.3e-7 / 8.1e-8 at 8 / 16 substeps; at 8 substeps unequal-rods' second end
  is off by 1.6e-6, over the 1e-6 -- hence 16).
* exudyn-redundant (trapezoidal rule on the scenario's step 2π/(ω1 N) throughout): see
  ``test_redundant_contact_times_are_second_order``.
* exudyn-penalty: see ``test_penalty_contact_phases_within_the_contact_time_bound`` and
  ``test_penalty_converges_to_the_rigid_contact_phase``.

Tolerances, by kind (tests/conftest.py):

* a requirement, not a derived bound: exudyn-minimal's contact times within the issue's 1e-6
  of the reference (CONTACT_TIME_TOL).  Its release times carry an error of ~1e-7 that neither
  the lattice step (N = 1000, 2000, 4000: collapse end 8.1e-8, 6.6e-8, -8.2e-8) nor the held
  phases' substep (8 ... 64: 3.3e-7, 8.1e-8, 4.5e-8, -1.6e-8) removes -- a release is located
  where the held multiplier reaches 0, and the multiplier is known only to ~1e-7 of its
  scale (it converges slowly in the substep: 6.9e-7, 1.8e-7, 1.0e-7, 5.3e-8) -- so no error
  law of the engine bounds them more tightly; the requirement is what is asserted;
* what is derived: the final states, from the difference's own ladder (both engines at N
  and 2N steps per period: the held phases' discretisations, Exudyn's O(hs²) and the
  reference's, vanish together, so |D(N)| <= |D(N) - D(2N)| / (1 - ρ), ρ at least 2^-1.75)
  plus FLOOR_SAFETY × the floor; the held phases' order (the final state's differences over
  the substep, the order band); releases located to event_tol (|λ| <= |dλ/dt| event_tol plus
  round-off); the impacts before the first rest (the same lattice RK4: the floor); the
  engine's contract for held gaps (projected back at 0.1 gap_tol);
* maps at one state against the reference model's formulas: the crosscheck's tolerances;
* the penalty wall: its contact laws (the contact-time bound, the k^(-1/2) law with the
  constant measured here, the rest force within h max|dΛ/dt|).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mbxval.comparisons.analysis.crosscheck import tolerance as crosscheck_tolerance
from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY, SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.exudyn.engines import ExudynMinimalEngine, ExudynPenaltyEngine
from mbxval.engines.plumbing import GAP_TOL
from mbxval.reference.model import model
from mbxval.reference.results import Status
from mbxval.reference.scenario import load_scenario

pytestmark = pytest.mark.exudyn

SCENARIOS = ("unequal-rods-collapse", "two-point-contact", "unequal-rods")
#: the engine whose contact phases are the yardstick for each scenario
YARDSTICK = {"unequal-rods-collapse": "reference", "two-point-contact": "pinocchio",
             "unequal-rods": "reference"}
#: the rigid engines' contact times: the issue's requirement, 1e-6 (module docstring: a
#: requirement, not a derived bound)
CONTACT_TIME_TOL = 1e-6
DT_OUT = 0.1
EPS = float(np.finfo(float).eps)
#: the least contraction of a second-order ladder N -> 2N (order 1.75, the order band's least)
RHO_2 = 2.0**-1.75
#: DOP853 at rtol τ against τ/100: error(τ) <= 25/24 |run(τ) - run(τ/100)|
ADAPTIVE_FACTOR = 25 / 24


def scenario(name):
    return load_scenario(name)


def t_end(name):
    sc = scenario(name)
    return 20.0 * sc.scaling.alpha1 if name == "unequal-rods" else sc.run.t_end


def run(name, engine, **options):
    sc = scenario(name)
    return make_engine(engine, sc, **options).simulate(t_end=t_end(name), dt_out=DT_OUT)


@pytest.fixture(scope="module")
def yardstick():
    return {name: run(name, YARDSTICK[name]) for name in SCENARIOS}


@pytest.fixture(scope="module")
def floors():
    """The reference's arithmetic floor on each scenario (its spread over its arithmetic variants:
    contracted build, x0 + 1 ulp, events located to event_tol/100; measured here, on this machine)."""
    return {name: arithmetic_spread(scenario(name), t_end=t_end(name), dt_out=DT_OUT) for name in SCENARIOS
            if YARDSTICK[name] == "reference"}


@pytest.fixture(scope="module")
def minimal():
    return {name: run(name, "exudyn-minimal") for name in SCENARIOS}


@pytest.fixture(scope="module")
def doubled():
    """exudyn-minimal and the yardstick at twice the steps per period (Pinocchio, not on the
    lattice, at a hundredth of its tolerances instead): the ladder of their difference."""
    out = {}
    for name in SCENARIOS:
        sc = scenario(name)
        n = 2 * sc.run.steps_per_period
        other = (run(name, "reference", steps_per_period=n) if YARDSTICK[name] == "reference"
                 else run(name, "pinocchio", rtol=sc.run.rtol / 100, atol=sc.run.atol / 100))
        out[name] = (run(name, "exudyn-minimal", steps_per_period=n), other)
    return out


@pytest.fixture(scope="module")
def collapse_substeps(minimal):
    """exudyn-minimal on the collapse at 8, 16 (its default), 32 and 64 substeps per held step."""
    assert ExudynMinimalEngine(scenario("unequal-rods-collapse")).options["contact_substeps"] == 16
    out = {n: run("unequal-rods-collapse", "exudyn-minimal", contact_substeps=n) for n in (8, 32, 64)}
    return {**out, 16: minimal["unequal-rods-collapse"]}


def release_bound(phase, event_tol, scale) -> float:
    """|λ| allowed at a release located to event_tol: |dλ/dt| event_tol (dλ/dt from the last
    samples before it) plus the multiplier's round-off, 100 EPS of its scale."""
    (t1, t2), (y1, y2) = phase.force_t[-3:-1], phase.force[-3:-1]
    return abs((y2 - y1) / (t2 - t1)) * event_tol + 100 * EPS * scale


def phase_errors(result, reference):
    """(start, end) errors of the contact phases paired in order (same count and constraints)."""
    assert [c.constraint for c in result.contacts] == [c.constraint for c in reference.contacts]
    return [(a.t_start - b.t_start, a.t_end - b.t_end) for a, b in zip(result.contacts, reference.contacts)]


# ------------------------------------------------------------------ exudyn-minimal --

@pytest.mark.tight
@pytest.mark.parametrize("name", SCENARIOS)
def test_minimal_contact_phases_match_the_reference(name, minimal, yardstick, floors, doubled):
    r, ref = minimal[name], yardstick[name]
    assert r.status is Status.SUCCESS and r.t_final == pytest.approx(t_end(name))
    errors = phase_errors(r, ref)
    assert len(errors) >= 2 or name == "unequal-rods-collapse"
    # the requirement (module docstring: no law bounds the release times tighter)
    assert max(abs(e) for pair in errors for e in pair) < CONTACT_TIME_TOL, errors
    # the final state: the difference's ladder N -> 2N (module docstring), plus the floor; with
    # Pinocchio as the yardstick (off the lattice) its own error, 25/24 of its run at τ/100
    r2, ref2 = doubled[name]
    d1, d2 = r.x_final - ref.x_final, r2.x_final - ref2.x_final
    if YARDSTICK[name] == "reference":
        tol = np.abs(d1 - d2).max() / (1 - RHO_2) + FLOOR_SAFETY * floors[name]["x_final"]
    else:
        tol = (np.abs(r.x_final - r2.x_final).max() / (1 - RHO_2)
               + ADAPTIVE_FACTOR * np.abs(ref.x_final - ref2.x_final).max())
    print(f"{name}: final states {np.abs(d1).max():.3g} apart, derived {tol:.3g}")
    assert np.max(np.abs(d1)) <= tol
    # the impacts before the first phase are the reference's (same lattice RK4, the same
    # truncation error): they differ only by the two event locators and round-off, amplified
    # through the collapse -- what the reference's arithmetic floor measures (its own
    # event-location error among its variants), times the derivation's FLOOR_SAFETY
    if YARDSTICK[name] == "reference":
        tol = FLOOR_SAFETY * floors[name]["impacts"]
        first = ref.contacts[0].t_start
        a = [i for i in r.impacts if i.t <= first + tol]
        b = [i for i in ref.impacts if i.t <= first + tol]
        assert [i.constraint for i in a] == [i.constraint for i in b]
        assert max(abs(i.t - j.t) for i, j in zip(a, b)) <= tol, (tol, floors[name])


def test_minimal_held_phases_are_second_order(collapse_substeps, orders):
    """The held phases' trapezoidal rule is second order in the substep: the collapse's final
    state changes by 1.7e-6, 4.4e-7, 1.1e-7 from 8 to 16, 16 to 32, 32 to 64 substeps, the
    order band (the differences of successive runs: the reference's own held-phase error, the
    limit they tend to, cancels).  (The contact end does not: see the module docstring.)"""
    runs = [collapse_substeps[n] for n in (8, 16, 32, 64)]
    diffs = [np.abs(a.x_final - b.x_final).max() for a, b in zip(runs, runs[1:])]
    orders([1 / 8, 1 / 16, 1 / 32], diffs, 2.0, "held phases, final state")


def _force_discrepancy(r, sc):
    """(largest |N - Λ| over the rest's inner samples / max N, max N, the phase) of a collapse
    run: the engine's force against the reference model's multiplier at its own states."""
    md, p = model(), sc.params.vector()
    (phase,) = r.contacts
    samples = {round(t, 9): x for t, x in zip(r.t, r.x)}
    inside = [(t, f) for t, f in zip(phase.force_t, phase.force) if phase.t_start < t < phase.t_end]
    assert len(inside) == len(phase.force) - 2 and all(f > 0 for _, f in inside)
    scale = max(f for _, f in inside)
    lam = [np.array(md.contact_rhs[2](samples[round(t, 9)], t, p)[1]).item() for t, _ in inside]
    return max(abs(f - m) for (_, f), m in zip(inside, lam)) / scale, scale, phase


@pytest.mark.tight
def test_minimal_contact_forces_are_the_constraint_multiplier(collapse_substeps):
    """The tip's normal force of the collapse's rest (Exudyn's wall-joint multiplier, units of
    M1/l1) equals the reference model's multiplier Λ of h3 = 0 (Eq. 2 with the contact
    held, ``contact_rhs``) at the engine's own sampled states, to the held phases'
    discretisation: the discrepancy falls with the substep (order at least SHARP_BAND = 1/2
    from 16 to 32: measured 1.8e-7, 1.0e-7 relative to max N) and at the default 16 it meets
    the requirement 1e-6 of the contact times (not derived: see the module docstring); it is
    positive inside the phase and zero at its end, located to event_tol: the lift-off (rule 3)."""
    name = "unequal-rods-collapse"
    sc = scenario(name)
    d16, scale, phase = _force_discrepancy(collapse_substeps[16], sc)
    d32, _, _ = _force_discrepancy(collapse_substeps[32], sc)
    r = collapse_substeps[16]
    assert phase.constraint == 3 and len(phase.force) >= 10
    print(f"force against the multiplier: {d16:.3g} (16 substeps), {d32:.3g} (32)")
    assert d16 / d32 >= 2**0.5 and d16 < CONTACT_TIME_TOL
    # released where its force reached zero
    assert abs(phase.force[-1]) <= release_bound(phase, ExudynMinimalEngine(sc).options["event_tol"], scale)
    eng = ExudynMinimalEngine(sc)
    after = [x for t, x in zip(r.t, r.x) if phase.t_end < t < phase.t_end + 0.5]
    assert after and all(eng.gaps(x)[0][2] > 0 for x in after)  # and the tip has left the wall


@pytest.mark.tight
def test_two_points_held_at_once_one_leaves_first(minimal):
    """two-point-contact: O3 and the tip are held together from t = 0 (the LCP gives both a
    positive force), O3's force reaches zero first (its phase ends at 0.828) while the tip's
    stays positive and the tip stays held until 5.445."""
    r = minimal["two-point-contact"]
    o3, tip = r.contacts[0], r.contacts[1]
    assert (o3.constraint, tip.constraint) == (2, 3) and o3.t_start == tip.t_start == 0.0
    assert o3.force[0] > 0 and tip.force[0] > 0
    event_tol = ExudynMinimalEngine(scenario("two-point-contact")).options["event_tol"]
    assert o3.t_end < tip.t_end and abs(o3.force[-1]) <= release_bound(o3, event_tol, max(o3.force))
    at_release = [f for t, f in zip(tip.force_t, tip.force) if abs(t - o3.t_end) < DT_OUT]
    assert at_release and min(at_release) > 0.1 * max(tip.force)
    assert not [i for i in r.impacts if i.t < tip.t_end]  # no impact: both rest, then release


@pytest.mark.tight
def test_stick_a_pressed_point_stays():
    """From a state with only the tip on the wall, at rest and pressed (the minimal engine's
    own state at t = 1 of two-point-contact), over [1, 3] the tip stays held: one phase over
    the whole run, force positive (min 0.094), gap within the drift projection threshold
    0.1 gap_tol (the engine's contract; measured 8.6e-11), its rate projected to round-off, no
    impact -- and the motion is Pinocchio's constrained motion from the same state, within
    the two engines' errors (exudyn-minimal's from its ladder N -> 2N, order 2 in its held
    phases; Pinocchio's from τ/100; measured 4.0e-8 apart) plus the floor."""
    sc = scenario("two-point-contact")
    eng = ExudynMinimalEngine(sc)
    x1 = eng.simulate(t_end=1.0, dt_out=0.0).x_final
    g, gd = eng.gaps(x1)
    grad = np.array(model().gaps(x1, sc.params.vector())[2])[2]
    assert abs(g[2]) <= 0.1 * GAP_TOL and abs(gd[2]) <= 100 * EPS * np.abs(grad).sum() * np.abs(x1[3:]).max()
    assert g[1] > GAP_TOL   # O3 is off the wall: beyond the touching tolerance
    r = eng.simulate(x0=x1, t0=1.0, t_end=3.0, dt_out=0.1)
    assert r.status is Status.SUCCESS and not r.impacts
    (phase,) = r.contacts
    assert (phase.constraint, phase.t_start, phase.t_end) == (3, 1.0, 3.0)
    assert min(phase.force) > 0
    assert max(abs(eng.gaps(x)[0][2]) for x in r.x) <= 0.1 * GAP_TOL
    pin = make_engine("pinocchio", sc).simulate(x0=x1, t0=1.0, t_end=3.0, dt_out=0.0)
    assert [c.constraint for c in pin.contacts] == [3]
    r2 = ExudynMinimalEngine(sc, steps_per_period=2 * sc.run.steps_per_period).simulate(
        x0=x1, t0=1.0, t_end=3.0, dt_out=0.0)
    pin2 = make_engine("pinocchio", sc, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100).simulate(
        x0=x1, t0=1.0, t_end=3.0, dt_out=0.0)
    tol = (np.abs(r.x_final - r2.x_final).max() / (1 - RHO_2) + ADAPTIVE_FACTOR * np.abs(pin.x_final - pin2.x_final).max()
           + FLOOR_SAFETY * arithmetic_spread(sc, t_end=3.0, dt_out=0.0)["x_final"])
    print(f"held motion: {np.max(np.abs(r.x_final - pin.x_final)):.3g} from Pinocchio's, derived {tol:.3g}")
    assert np.max(np.abs(r.x_final - pin.x_final)) <= tol


@pytest.mark.tight
@pytest.mark.parametrize("engine", ["exudyn-minimal", "exudyn-redundant"])
def test_simultaneous_impact_at_two_points(engine):
    """Rod 3 lying on the wall (h2 = h3 = 0) moving into it at both ends: one impact on the
    active set A = {2, 3} (rule 1, Eq. 20-23): two Impact records at the same t, percussions
    Λ >= 0 (recovered from the velocity jump with the reference model's M and ∇h: M Δψ̇ =
    ∇h_Aᵀ Λ), J_A ψ̇⁺ = -e J_A ψ̇⁻, and the kinetic energy loss (1 - e²)/2 (J ψ̇⁻)ᵀ (J M⁻¹ Jᵀ)⁻¹
    (J ψ̇⁻) of the rule: to the crosscheck's tolerance of the engine's impact map (the
    KinematicTree's 1e-12, the redundant KKT's 1e-11) relative to the terms' scale."""
    sc = scenario("two-point-contact")
    md, p, e = model(), sc.params.vector(), sc.params.e
    x0 = np.r_[sc.x0[:3], 0.3, -0.4, -0.6]
    _, rates, _ = (np.array(a) for a in md.gaps(x0, p))
    assert rates[1] < 0 and rates[2] < 0
    r = make_engine(engine, sc).simulate(x0=x0, t0=0.0, t_end=0.01, dt_out=0.0)
    assert r.status is Status.SUCCESS
    assert [(i.t, i.constraint) for i in r.impacts] == [(0.0, 2), (0.0, 3)]
    a, b = r.impacts
    assert np.array_equal(a.dpsi_plus, b.dpsi_plus) and np.array_equal(a.dpsi_minus, b.dpsi_minus)
    x_minus, x_plus = np.r_[a.psi, a.dpsi_minus], np.r_[a.psi, a.dpsi_plus]
    M = np.array(md.mass_matrix(x_minus, p))
    J = np.array(md.gaps(x_minus, p)[2])[1:]
    dv = x_plus[3:] - x_minus[3:]
    lam, *_ = np.linalg.lstsq(J.T, M @ dv, rcond=None)
    rel = crosscheck_tolerance("exudyn KinematicTree" if engine == "exudyn-minimal" else "exudyn redundant", "impact")
    vscale = max(np.abs(x_minus[3:]).max(), np.abs(x_plus[3:]).max())
    tol = rel * np.abs(M).max() * vscale
    assert np.max(np.abs(J.T @ lam - M @ dv)) <= tol and np.all(lam > 0)
    np.testing.assert_allclose(J @ x_plus[3:], -e * (J @ x_minus[3:]), rtol=0, atol=rel * np.abs(J).max() * vscale)
    w = J @ x_minus[3:]
    loss = 0.5 * (1 - e**2) * w @ np.linalg.solve(J @ np.linalg.solve(M, J.T), w)
    kinetic = lambda v: 0.5 * v @ M @ v  # noqa: E731
    # each velocity to rel of its scale: the energies to 2 rel of the larger kinetic energy
    assert kinetic(x_minus[3:]) - kinetic(x_plus[3:]) == pytest.approx(loss, abs=2 * rel * kinetic(x_minus[3:]))


@pytest.mark.tight
def test_persistent_contact_false_stops_like_the_reference():
    """persistent_contact = false: the collapse stops with IMPACT_ACCUMULATION at the impact
    where the reference engine with the same option stops, and a resting start at t = 0."""
    sc = scenario("unequal-rods-collapse")
    r = ExudynMinimalEngine(sc, persistent_contact=False).simulate(dt_out=0.0)
    ref = make_engine("reference", sc, persistent_contact=False).simulate(dt_out=0.0)
    assert r.status is Status.IMPACT_ACCUMULATION and ref.status is Status.IMPACT_ACCUMULATION
    assert "v_stick" in r.message and "constraint 3" in r.message
    # the same lattice RK4 up to the stop: the stop times differ by the event locators and
    # round-off amplified through ~120 impacts, the reference's arithmetic floor of the run
    floor = arithmetic_spread(sc, {"persistent_contact": False}, dt_out=0.0)["t_final"]
    assert r.t_final == pytest.approx(ref.t_final, abs=FLOOR_SAFETY * floor) and not r.contacts
    r = make_engine("exudyn-redundant", scenario("two-point-contact"), persistent_contact=False).simulate()
    assert r.status is Status.IMPACT_ACCUMULATION and r.t_final == 0.0
    assert "rests on the wall" in r.message and "persistent contact is disabled" in r.message


def test_wall_clock_limit_in_a_held_phase():
    """The limit is checked in held phases too: two-point-contact holds both points from
    t = 0, so the first check already finds them held (its message names the held step)."""
    for name in ("exudyn-minimal", "exudyn-redundant"):
        r = make_engine(name, scenario("two-point-contact"), wall_clock_limit=1e-9).simulate()
        assert r.status is Status.TIME_LIMIT and "held step" in r.message
        assert r.message.startswith(f"{name}: wall-clock limit of 1e-09 s reached at t = 0")
    r = ExudynPenaltyEngine(scenario("two-point-contact"), stiffness=1e6, wall_clock_limit=1e-9).simulate()
    assert r.status is Status.TIME_LIMIT and "2 points in contact" in r.message  # both start on the wall


# ---------------------------------------------------------------- exudyn-redundant --

def test_redundant_contact_times_are_second_order(yardstick):
    """exudyn-redundant (trapezoidal rule on the scenario's step h = 2π/(ω1 N) throughout, the
    held phases included): contact times converge like h².  Halving h (N = 1000 -> 2000)
    divides the errors by 3.8-4.3 on unequal-rods (all four phase times: 1.4e-2, 8.4e-4,
    2.7e-2, 1.3e-3 at N = 1000) and by 3.7 on the collapse's end (3.0e-5); asserted: order 2
    within SHARP_BAND = 1/2 (the band a two-point ratio is held to: it tells order 2 from 1
    and 3; a third step, N = 4000, would take ~10 s on unequal-rods).  The collapse's start,
    the accumulation point of ~120 bounces whose rebound velocities carry the rule's error,
    converges pre-asymptotically (2.2e-3, 7.7e-4, 2.3e-4 at N = 1000, 2000, 4000: ratios
    2.8, 3.4; asserted: order at least SHARP_BAND, a real convergence), and so does
    two-point-contact (O3's end 1.1e-5, 1.8e-6, 1.7e-7; the tip's 3.1e-5, 6.9e-6, 1.7e-6),
    asserted within its own ladder's bound (N, 2N: E / (1 - 2^-1.75)) plus Pinocchio's error.
    Finding: the issue's 1e-6 would take N ≈ 4000 sqrt(err(4000) / 1e-6) ≈ 60000 steps per
    period on the collapse start and ≈ 155000 on unequal-rods -- not feasible (N = 4000
    already takes ~10 s for unequal-rods); at N = 1000 the errors are as above."""
    errs, finals = {}, {}
    for name in ("unequal-rods-collapse", "unequal-rods"):
        errs[name], finals[name] = [], []
        for n in (1000, 2000):
            r = run(name, "exudyn-redundant", steps_per_period=n)
            assert r.status is Status.SUCCESS
            errs[name].append(np.array([abs(e) for pair in phase_errors(r, yardstick[name]) for e in pair]))
            finals[name].append(np.max(np.abs(r.x_final - yardstick[name].x_final)))
        # the final states too: 9.9e-4 -> 2.6e-4 (collapse), 1.1e-2 -> 3.0e-3 (unequal-rods)
        assert abs(math.log2(finals[name][0] / finals[name][1]) - 2) < 0.5, (name, finals[name])
    orders = np.log2(errs["unequal-rods"][0] / errs["unequal-rods"][1])
    assert np.all(np.abs(orders - 2) < 0.5), orders
    start, end = np.log2(errs["unequal-rods-collapse"][0] / errs["unequal-rods-collapse"][1])
    assert abs(end - 2) < 0.5 and start >= 0.5, (start, end)
    assert errs["unequal-rods-collapse"][0][0] > CONTACT_TIME_TOL  # the finding: 1e-6 is not met
    r = run("two-point-contact", "exudyn-redundant")
    r2 = run("two-point-contact", "exudyn-redundant", steps_per_period=2000)
    assert r.status is Status.SUCCESS
    pin = yardstick["two-point-contact"]
    sc = scenario("two-point-contact")
    pin2 = run("two-point-contact", "pinocchio", rtol=sc.run.rtol / 100, atol=sc.run.atol / 100)
    tol = (max(abs(e) for pair in phase_errors(r, r2) for e in pair) / (1 - RHO_2)
           + ADAPTIVE_FACTOR * max(abs(e) for pair in phase_errors(pin, pin2) for e in pair))
    err = max(abs(e) for pair in phase_errors(r, pin) for e in pair)
    print(f"two-point-contact, redundant vs pinocchio: {err:.3g}, derived {tol:.3g}")
    assert err <= tol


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
            ref = make_engine(YARDSTICK[name], sc).simulate(x0=x0, t0=t0, t_end=t_end(name), dt_out=DT_OUT)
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
