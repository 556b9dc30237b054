"""The Exudyn rigid walls' held phases in detail (what the contact rule's tests,
tests/engines/test_contact_rule.py, leave to the engine): exudyn-minimal solves the reference
engine's discrete problem (RK4 on the same lattice) between its held phases, its held phases by
Exudyn's implicit trapezoidal rule at ``contact_substeps`` substeps per lattice step, its forces
its wall joints' multipliers; exudyn-redundant's contact times under its trapezoidal rule; the
wall-clock limit inside a held phase.

Scenarios: ``unequal-rods`` (e = 0.8, run to 20 s = 69.77: the tip rests on [50.06, 53.92]
and [62.00, 65.28]), ``unequal-rods-collapse`` (e = 0.9: ~120 collapse impacts, rest on
[6.075, 8.280], lift-off), ``two-point-contact`` (O3 and the tip rest together from t = 0,
O3 lifts off at 0.828, the tip at 5.445, rests again from 7.676); the yardstick of each is
the reference engine.

Measured (``python -m pytest tests/engines/test_exudyn_held.py``; contact start/end errors
against the reference, final-state error, all non-dimensional):

* exudyn-minimal (RK4 on the lattice, held phases by Exudyn's implicit trapezoidal rule at
  16 substeps): collapse start -2.8e-10, end +8.1e-8, final 6.0e-7; two-point ends +1.6e-9,
  +1.2e-7, start +2.3e-7, final 3.2e-7; unequal-rods starts +6.4e-10, -2.4e-7, ends
  +1.5e-7, +5.0e-7, final 3.5e-6.  The held phases' error is second order in the substep
  (collapse end 3.3e-7 / 8.1e-8 at 8 / 16 substeps; at 8 substeps unequal-rods' second end
  is off by 1.6e-6, over the 1e-6 -- hence 16).
* exudyn-redundant (trapezoidal rule on the scenario's step 2π/(ω1 N) throughout): see
  ``test_redundant_contact_times_are_second_order``.

Tolerances, by kind (tests/conftest.py):

* a requirement, not a derived bound: exudyn-minimal's contact times within the issue's 1e-6
  of the reference at the same lattice (CONTACT_TIME_TOL).  Its release times carry an error
  of ~1e-7 that neither the lattice step (N = 1000, 2000, 4000: collapse end 8.1e-8, 6.6e-8,
  -8.2e-8) nor the held phases' substep (8 ... 64: 3.3e-7, 8.1e-8, 4.5e-8, -1.6e-8) removes --
  a release is located where the held multiplier reaches 0, and the multiplier is known only
  to ~1e-7 of its scale (it converges slowly in the substep: 6.9e-7, 1.8e-7, 1.0e-7, 5.3e-8)
  -- so no error law of the engine bounds them more tightly (the contact rule's derived
  comparison is a strict xfail for it there); the requirement is what is asserted;
* what is derived: the final states, from the difference's own ladder (both engines at N
  and 2N steps per period: the held phases' discretisations, Exudyn's O(hs²) and the
  reference's, vanish together, so |D(N)| <= |D(N) - D(2N)| / (1 - ρ), ρ at least 2^-1.75)
  plus FLOOR_SAFETY × the floor; the held phases' order (the final state's differences over
  the substep, the order band); releases located to event_tol (|λ| <= |dλ/dt| event_tol plus
  round-off); the impacts before the first rest (the same lattice RK4: the floor); the
  engine's contract for held gaps (projected back at 0.1 gap_tol).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.exudyn.engines import ExudynMinimalEngine, ExudynPenaltyEngine
from mbxval.engines.plumbing import GAP_TOL
from mbxval.reference.model import model
from mbxval.reference.results import Status
from mbxval.reference.scenario import load_scenario

pytestmark = pytest.mark.exudyn

SCENARIOS = ("unequal-rods-collapse", "two-point-contact", "unequal-rods")
#: the rigid engines' contact times: the issue's requirement, 1e-6 (module docstring: a
#: requirement, not a derived bound)
CONTACT_TIME_TOL = 1e-6
DT_OUT = 0.1
EPS = float(np.finfo(float).eps)
#: the least contraction of a second-order ladder N -> 2N (order 1.75, the order band's least)
RHO_2 = 2.0**-1.75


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
    return {name: run(name, "reference") for name in SCENARIOS}


@pytest.fixture(scope="module")
def floors():
    """The reference's arithmetic floor on each scenario (its spread over its arithmetic variants:
    contracted build, x0 + 1 ulp, events located to event_tol/100; measured here, on this machine)."""
    return {name: arithmetic_spread(scenario(name), t_end=t_end(name), dt_out=DT_OUT) for name in SCENARIOS}


@pytest.fixture(scope="module")
def minimal():
    return {name: run(name, "exudyn-minimal") for name in SCENARIOS}


@pytest.fixture(scope="module")
def doubled():
    """exudyn-minimal and the reference at twice the steps per period: the ladder of their difference."""
    out = {}
    for name in SCENARIOS:
        n = 2 * scenario(name).run.steps_per_period
        out[name] = (run(name, "exudyn-minimal", steps_per_period=n), run(name, "reference", steps_per_period=n))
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
    """exudyn-minimal solves the reference's discrete problem (the same lattice RK4) between its
    held phases: contact times within the issue's 1e-6 of the reference at the same lattice (a
    requirement, module docstring), the final state within the difference's ladder plus the
    floor, the impacts before the first rest to the floor (the same truncation error)."""
    r, ref = minimal[name], yardstick[name]
    assert r.status is Status.SUCCESS and r.t_final == pytest.approx(t_end(name))
    errors = phase_errors(r, ref)
    assert len(errors) >= 2 or name == "unequal-rods-collapse"
    # the requirement (module docstring: no law bounds the release times tighter)
    assert max(abs(e) for pair in errors for e in pair) < CONTACT_TIME_TOL, errors
    # the final state: the difference's ladder N -> 2N (module docstring), plus the floor
    r2, ref2 = doubled[name]
    d1, d2 = r.x_final - ref.x_final, r2.x_final - ref2.x_final
    tol = np.abs(d1 - d2).max() / (1 - RHO_2) + FLOOR_SAFETY * floors[name]["x_final"]
    print(f"{name}: final states {np.abs(d1).max():.3g} apart, derived {tol:.3g}")
    assert np.max(np.abs(d1)) <= tol
    # the impacts before the first phase are the reference's (same lattice RK4, the same
    # truncation error): they differ only by the two event locators and round-off, amplified
    # through the collapse -- what the reference's arithmetic floor measures (its own
    # event-location error among its variants), times the derivation's FLOOR_SAFETY
    tol = FLOOR_SAFETY * floors[name]["impacts"]
    first = ref.contacts[0].t_start
    a = [i for i in r.impacts if i.t <= first + tol]
    b = [i for i in ref.impacts if i.t <= first + tol]
    assert [i.constraint for i in a] == [i.constraint for i in b]
    if a:  # two-point-contact rests from t = 0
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
def test_minimal_holds_a_pressed_point_within_its_projection():
    """From a state with only the tip on the wall, at rest and pressed (the minimal engine's
    own state at t = 1 of two-point-contact), over [1, 3]: the gap within the drift
    projection threshold 0.1 gap_tol (the engine's contract; measured 8.6e-11) at the start
    and throughout, its rate projected to round-off (the motion against the reference's is
    the contact rule's test_a_resting_start_stays_held)."""
    sc = scenario("two-point-contact")
    eng = ExudynMinimalEngine(sc)
    x1 = eng.simulate(t_end=1.0, dt_out=0.0).x_final
    g, gd = eng.gaps(x1)
    grad = np.array(model().gaps(x1, sc.params.vector())[2])[2]
    assert abs(g[2]) <= 0.1 * GAP_TOL and abs(gd[2]) <= 100 * EPS * np.abs(grad).sum() * np.abs(x1[3:]).max()
    r = eng.simulate(x0=x1, t0=1.0, t_end=3.0, dt_out=0.1)
    assert r.status is Status.SUCCESS and [c.constraint for c in r.contacts] == [3]
    assert max(abs(eng.gaps(x)[0][2]) for x in r.x) <= 0.1 * GAP_TOL


def test_persistent_contact_false_names_the_rattling_rule():
    """persistent_contact = false: the collapse stops at the impact slower than v_stick, and
    the message says so (the stop time against the reference's is the contact rule's
    test_persistent_contact_false_stops_like_the_reference); a resting start stops at t = 0,
    saying the point rests on the wall."""
    r = ExudynMinimalEngine(scenario("unequal-rods-collapse"), persistent_contact=False).simulate(dt_out=0.0)
    assert r.status is Status.IMPACT_ACCUMULATION and "v_stick" in r.message and "constraint 3" in r.message
    r = make_engine("exudyn-redundant", scenario("two-point-contact"), persistent_contact=False).simulate()
    assert r.status is Status.IMPACT_ACCUMULATION and r.t_final == 0.0 and "rests on the wall" in r.message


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
    two-point-contact (O3's end 1.1e-5, 1.8e-6, 1.7e-7; the tip's 3.1e-5, 6.9e-6, 1.7e-6: the
    contact rule's test_contact_scenarios_match_the_reference, from its law's ladder).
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
