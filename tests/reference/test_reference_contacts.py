"""The reference engine's contacts beyond the contact rule's tests (tests/engines/
test_contact_rule.py, which run it with every engine that declares the rule): plastic impacts
and clean releases, rattles and the guard on them, and its driver's own handling of several
held points -- their projection onto the wall to round-off, its statistics, pauses and spans.

Tolerances, by kind (tests/conftest.py; the derivations of test_reference_engine.py):

* round-off at one state: held gaps |h| <= 1e-15 (the driver's projection stops there) plus the
  gap's round-off (16 EPS of η + 1 + λ2 + λ3), their rates |ḣ| <= the driver's rest tolerance
  1e-12 (1 + |ψ̇|_1) (its definition of a point at rest); normal forces against the KKT solve
  at the same state, :data:`FORCE_TOL` (one solve with at most 5 unknowns, ~100 operations,
  amplified by the Delassus matrix's condition, at most KAPPA = 10 at these held states);
  Eq. 22 with e = 0 to the impact map's round-off (100 EPS of |∇h| |ψ̇⁻|);
* an event located to event_tol: |h| <= |ḣ| event_tol plus the gap's round-off;
* agreement of two integrations (the reference against Pinocchio): RK4's error from its ladder
  N, 2N, 4N (:func:`reference_checks.rk4_error`), Pinocchio's DOP853 at rtol τ against τ/100
  (25/24 of the difference), plus FLOOR_SAFETY × the run's arithmetic floor.
"""
from __future__ import annotations

import numpy as np
import pytest
from contact_formulas import V_PSI, held_kkt, newton, phases, terms, v_scenario  # tests/, on pytest's pythonpath
from reference_checks import (
    ADAPTIVE_FACTOR,
    EPS,
    differences,
    gaps,
    located_bound,
    nd_scenario,
    rk4_error,
)

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.reference.flow import Flow, IntegratorOptions
from mbxval.reference import Status, load_scenario, model, paper_parameters

X_RATTLE = [0.3, 0.5, 0.9, 0.0, 0.0, 0.5]
#: the Delassus matrices' condition at the held states of these scenarios is below this (checked)
KAPPA = 10.0
#: normal forces of O(1) against a KKT solve at the same state (module docstring)
FORCE_TOL = 100 * EPS * KAPPA
#: phase times quoted to four decimals are identified to half a unit of the last digit
QUOTED = 5e-5


# ------------------------------------------- plastic impacts and releases --

PLASTIC = paper_parameters(0.75, e=0.0)
X_PLASTIC = [0.7677, 3.0722, -1.7888, -0.2351, -1.2674, 0.2713]  # tip: impact, rest, release, ...


def normal_rates(params, imp):
    """(hdot-, hdot+) of an impact's own constraint."""
    i = imp.constraint - 1
    _, minus = gaps(params, np.r_[imp.psi, imp.dpsi_minus])
    _, plus = gaps(params, np.r_[imp.psi, imp.dpsi_plus])
    return minus[i], plus[i]


@pytest.fixture(scope="module")
def plastic_runs():
    sc = nd_scenario(PLASTIC, X_PLASTIC, t_end=22.0, dt_out=0.01)
    return sc, {k: make_engine("reference", sc, integrator=k).simulate() for k in ("rk4", "dopri5")}


@pytest.mark.tight
@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_plastic_impacts_rest_at_once_and_releases_are_clean(plastic_runs, integrator):
    """e = 0: every impact leaves the tip at rest -> contact at once; every release is clean.

    Before the fix: zero-rate "impacts" (|hdot| ~ 1e-16) after releases, and MAX_EVENTS at
    the release t = 18.4447 (DOPRI5) / 21.559 (RK4)."""
    sc, runs = plastic_runs
    res = runs[integrator]
    assert res.status is Status.SUCCESS, res.message
    assert res.t_final == 22.0
    assert len(res.impacts) == len(res.contacts) == 6
    # the release the old code stopped at: the docstring's 18.4447 (DOPRI5), truncated to four
    # decimals, so within one unit of its last digit (an identification, not an accuracy)
    assert any(abs(c.t_end - 18.4447) < 1e-4 for c in res.contacts)
    m, p = model(), PLASTIC.vector()
    for imp, phase in zip(res.impacts, res.contacts):
        hd_minus, hd_plus = normal_rates(PLASTIC, imp)
        assert hd_minus < -1e-3              # a real impact, no round-off record
        # Eq. 22 with e = 0, to the impact map's round-off (3x3 solve): 100 EPS of |∇h| |ψ̇⁻|
        grad = np.array(m.gaps(np.r_[imp.psi, imp.dpsi_minus], p)[2])[imp.constraint - 1]
        assert abs(hd_plus) <= 100 * EPS * np.abs(grad).sum() * np.abs(imp.dpsi_minus).max()
        assert phase.constraint == imp.constraint == 3
        assert phase.t_start == imp.t        # the plastic impact itself starts the contact
    ends = [c.t_end for c in res.contacts if c.t_end < res.t_final]
    assert all(min([i.t - te for i in res.impacts if i.t >= te] or [1.0]) > 0.5
               for te in ends)  # no re-impact after a release
    # no sinking: held on the wall from the impact on, never below it
    lam = np.array([1.0, PLASTIC.lambda2, PLASTIC.lambda3])
    h = PLASTIC.eta - np.cumsum(lam * np.cos(res.x[:, :3]), axis=1)   # Eq. 36
    # samples are in flight or held (projected onto the wall: its round-off); the located
    # states within |ḣ| event_tol (a plastic impact is the held phase's first state)
    assert h.min() >= -located_bound(PLASTIC, res.impacts, sc.run.event_tol)
    assert res.stats["min_gap"] >= -located_bound(PLASTIC, res.impacts, sc.run.event_tol)


def agreement_bound(sc, ref_runs, pin_runs, **options) -> dict:
    """Bound on |reference RK4 (N) - Pinocchio DOP853 (τ)| per quantity of :func:`differences`:
    the reference's RK4 error (runs at N, 2N, 4N: :func:`rk4_error`), Pinocchio's
    (25/24 |run(τ) - run(τ/100)|), and FLOOR_SAFETY × the reference's arithmetic floor on the
    run (what the orbit makes of round-off, measured here)."""
    rk4 = rk4_error(ref_runs)
    pin = differences(*pin_runs)
    floor = arithmetic_spread(sc, options, t_end=sc.run.t_end, dt_out=sc.run.dt_out)
    return {k: rk4[k] + ADAPTIVE_FACTOR * pin[k] + FLOOR_SAFETY * floor[k] for k in rk4}


@pytest.mark.tight
@pytest.mark.pinocchio
def test_plastic_contact_phases_match_pinocchio(plastic_runs):
    """Contact phases, impact times and samples agree to the two engines' errors plus the floor
    (:func:`agreement_bound`; measured: the reference's RK4 error, 2e-8 on the samples and
    4e-9 on the times, is all of it), below the issue's 1e-6."""
    sc, runs = plastic_runs
    ref = runs["rk4"]
    pin = make_engine("pinocchio", sc).simulate()
    assert pin.status is Status.SUCCESS
    assert [c.constraint for c in pin.contacts] == [c.constraint for c in ref.contacts]
    # one record per impact in both engines: the plastic impact itself starts the contact
    assert len(pin.impacts) == len(ref.impacts)
    refs = [ref] + [make_engine("reference", sc, steps_per_period=n).simulate() for n in (2000, 4000)]
    pins = [pin, make_engine("pinocchio", sc, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100).simulate()]
    tol = agreement_bound(sc, refs, pins)
    diff = differences(ref, pin)
    print(f"reference vs pinocchio: {diff}; derived {tol}")
    for k in diff:
        assert diff[k] <= tol[k], (k, diff, tol)
    assert max(tol.values()) < 1e-6


@pytest.mark.tight
def test_elastic_rattle_stops_quickly_with_a_clear_message():
    """e = 1, q1 = 0: the tip's rates decay like 1/n (no finite accumulation point), so the
    default v_stick = 1e-6 would take ~1e6 impacts; the run of shrinking impacts stops it."""
    p = paper_parameters(0.0)
    f = Flow(p, X_RATTLE, 0.0)
    span = f.advance(40.0)
    assert span.status is Status.IMPACT_ACCUMULATION
    assert "constraint 3" in span.message and "t = 19.6" in span.message
    assert "20000 consecutive impacts" in span.message and "v_stick" in span.message
    assert len(span.impacts) == 20000
    assert f.stats["min_gap"] >= -located_bound(p, span.impacts, f.options.event_tol)
    rates = [-normal_rates(p, i)[0] for i in span.impacts[-50:]]
    assert np.all(np.diff(rates) < 0) and rates[-1] > 1e-6   # still above the default v_stick
    # the guard is a run length: with it off, or a larger v_stick, the rattling rule decides
    g = Flow(p, X_RATTLE, 0.0, options=IntegratorOptions(v_stick=1e-3, max_rattle_impacts=0))
    assert g.advance(14.0).status.ok and g.contact == 3 and g.impacts_total == 1229
    with pytest.raises(ValueError, match="max_rattle_impacts"):
        IntegratorOptions(max_rattle_impacts=-1)


@pytest.mark.slow
@pytest.mark.pinocchio
def test_rattle_with_larger_v_stick_matches_pinocchio():
    """1229 ever slower impacts, then the rest: the rest's start, the end of the accumulation,
    agrees to the two engines' errors plus the floor (:func:`agreement_bound`).  There RK4 at
    1000 steps per period is not yet of order 4 (local order 2.2 from N to 2N: measured 3.1e-5,
    6.3e-6, 8.0e-7 off the converged start at N, 2N, 4N), which the ladder's measured ρ takes
    into account."""
    sc = nd_scenario(paper_parameters(0.0), X_RATTLE, t_end=14.0, dt_out=0.5)
    ref = make_engine("reference", sc, v_stick=1e-3).simulate()
    pin = make_engine("pinocchio", sc, v_stick=1e-3).simulate()
    assert ref.status.ok and pin.status.ok
    assert len(ref.impacts) == len(pin.impacts) == 1229
    assert [c.constraint for c in ref.contacts] == [c.constraint for c in pin.contacts] == [3]
    refs = [ref] + [make_engine("reference", sc, v_stick=1e-3, steps_per_period=n).simulate() for n in (2000, 4000)]
    pins = [pin, make_engine("pinocchio", sc, v_stick=1e-3, rtol=sc.run.rtol / 100,
                             atol=sc.run.atol / 100).simulate()]
    tol = agreement_bound(sc, refs, pins, v_stick=1e-3)
    diff = differences(ref, pin)
    print(f"reference vs pinocchio: {diff}; derived {tol}")
    assert diff["contacts"] <= tol["contacts"], (diff, tol)


# ----------------------------------------------------- several held points: the driver --

def gap_tol(sc) -> float:
    """A held gap: projected to 1e-15 by the driver, evaluated again here (the gap's round-off,
    16 EPS of η + 1 + λ2 + λ3)."""
    p = sc.params
    return 1e-15 + 16 * EPS * (p.eta + 1.0 + p.lambda2 + p.lambda3)


def rest_tol(x) -> float:
    return 1e-12 * (1.0 + np.abs(x[3:]).sum())


@pytest.mark.tight
def test_the_driver_holds_several_points_on_the_wall_to_round_off():
    """two-point-contact: the driver holds O3 and the tip together (its statistics: two held at
    most) and projects every held point onto the wall to 1e-15 and its rate to its rest
    tolerance; the points within that of the wall are the held ones."""
    sc = load_scenario("two-point-contact")
    res = make_engine("reference", sc).simulate()
    assert res.status is Status.SUCCESS and res.stats["max_held"] == 2
    (o3,) = phases(res, 2)
    for phase in res.contacts:
        k = phase.constraint - 1
        inside = (res.t > phase.t_start) & (res.t < phase.t_end)
        for t, x in zip(res.t[inside], res.x[inside]):
            _, _, _, _, h, hd = terms(sc, x, t)
            assert abs(h[k]) <= gap_tol(sc) and abs(hd[k]) <= rest_tol(x)
    for t in (0.2, 0.6, 2.0, 4.0, 9.0):
        x = res.x[np.searchsorted(res.t, t)]
        touching = [k for k in range(3) if abs(terms(sc, x, t)[4][k]) <= gap_tol(sc)]
        assert touching == ([1, 2] if t < o3.t_end else [2])


def test_the_driver_counts_a_simultaneous_impact_once():
    """O3 and the tip hitting together (rod 3 flat on the wall) is one impact of two points in
    the driver's statistics; O2 and the tip with a negative percussion at the tip is none."""
    sc = load_scenario("two-point-contact")
    x = np.r_[sc.x0[:3], 0.3, -0.4, -0.6]
    flow = Flow(sc.params, x, 0.0)
    assert flow.advance(1e-3).status is Status.SUCCESS
    assert flow.stats["simultaneous_impacts"] == 1 and flow.impacts_total == 2
    vs = v_scenario()
    _, _, G, _, _, _ = terms(vs, np.r_[V_PSI, 0.0, 0.0, 0.0], 0.0)
    dpsi = np.zeros(3)
    dpsi[:2] = np.linalg.solve(G[np.ix_([0, 2], [0, 1])], [-1.0, -0.05])
    x = np.r_[V_PSI, dpsi]
    _, lam = newton(vs, x, [0, 2], vs.params.e)
    assert lam[1] < 0
    flow = Flow(vs.params, x, 0.0)
    assert flow.advance(1e-3).status is Status.SUCCESS
    assert flow.stats["simultaneous_impacts"] == 0 and flow.impacts_total == 1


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
