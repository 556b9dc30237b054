"""The pseudo-arclength corrector with a reused Jacobian, and the work count a cell's estimate
rests on, on the real reference engine through its perturbation tangent (the tangent every
restart engine's continuation uses).

What the corrector promises (:meth:`Problem.corrector`): the point it returns solves the same
equations to ``newton_tol`` whatever Jacobian it starts from (a neighbour's, a wrong one, none),
its monodromy is the tangent map at its own state, and a neighbour's Jacobian saves tangent
maps (the reason for it: 13 period maps each).
"""
from __future__ import annotations

import numpy as np
import pytest

from mbxval.comparisons import studies
from mbxval.comparisons.studies._metering import counted_periods
from mbxval.comparisons.studies.continuation.arclength import Problem
from mbxval.comparisons.studies.continuation.orbits import PeriodMaps
from mbxval.comparisons.studies.dynamics import TRANSITIONS
from mbxval.comparisons.studies.dynamics.transitions import locate, reference_orbit
from mbxval.reference import load_scenario

BLUE = next(t for t in TRANSITIONS if t.key == "blue NS")
SETTINGS = studies.OrbitSettings(rtol=1e-10, tangent="perturbation")


@pytest.fixture(scope="module")
def branch():
    """The blue orbit at the window's start, as a branch point, and its problem (steps of 5e-6
    in q1, as the study's)."""
    sc = load_scenario(BLUE.seed).with_params(q1=BLUE.start)
    prob = Problem(sc.params, "q1", 1, settings=SETTINGS, step=BLUE.step, max_state_step=0.02,
                   maps=PeriodMaps(sc))
    a = prob.at_value(np.asarray(reference_orbit(BLUE)["state"], float), BLUE.start)
    assert a is not None
    return prob, a


def _counting(prob, monkeypatch):
    calls = []
    real = Problem._jacobian

    def spy(self, x, p):
        calls.append(p)
        return real(self, x, p)
    monkeypatch.setattr(Problem, "_jacobian", spy)
    return calls


def _agree_bound(prob, pt, residuals) -> float:
    """How far apart two solutions of F = 0 on one hyperplane can be, given their residuals:
    |Δz| ≤ |A⁻¹|₂ √6 (r1 + r2), A = [J; τ] at the point (F is smooth there: |Δz| is tiny)."""
    A = np.vstack([pt.jacobian, pt.tau[None, :]])
    return float(np.linalg.norm(np.linalg.inv(A), 2) * np.sqrt(6.0) * sum(residuals))


def test_a_neighbours_jacobian_gives_the_same_point_for_one_tangent_map(branch, monkeypatch):
    prob, a = branch
    z_pred = prob.z(a) + 1.0 * a.tau
    calls = _counting(prob, monkeypatch)
    fresh = prob.corrector(z_pred, a.tau)
    n_fresh = len(calls)
    calls.clear()
    reused = prob.corrector(z_pred, a.tau, jacobian=a.jacobian)
    n_reused = len(calls)
    assert fresh is not None and reused is not None
    tol = SETTINGS.newton_tol
    assert fresh.residual < tol and reused.residual < tol
    # one tangent map, at the converged iterate (the chord steps cost one period map each)
    assert n_reused == 1 and n_fresh == 2
    dz = np.abs(prob.z(fresh) - prob.z(reused)).max()
    assert dz <= _agree_bound(prob, reused, (fresh.residual, reused.residual)), dz
    # on the predictor's hyperplane (to the rounding of z, whose p/b is ~1.6e5)
    z = prob.z(reused)
    assert abs(float(a.tau @ (z - z_pred))) <= 16 * np.finfo(float).eps * np.abs(z).max()
    # the point's monodromy is the tangent map at its own state, not the neighbour's
    ev = studies.period_map(load_scenario(BLUE.seed).params.replace(q1=reused.p), reused.x, 1,
                            SETTINGS, maps=prob.maps)
    assert np.array_equal(ev.monodromy, reused.monodromy)
    assert not np.allclose(reused.monodromy, a.monodromy, rtol=0, atol=1e-9)


def test_a_wrong_jacobian_costs_evaluations_not_the_point(branch, monkeypatch):
    """A guess that sends the first step the wrong way (the neighbour's J negated): the residual
    does not halve, J is evaluated at the iterate, and Newton converges to the same point."""
    prob, a = branch
    z_pred = prob.z(a) + 1.0 * a.tau
    good = prob.corrector(z_pred, a.tau, jacobian=a.jacobian)
    calls = _counting(prob, monkeypatch)
    bad = prob.corrector(z_pred, a.tau, jacobian=-a.jacobian)
    assert bad is not None and len(calls) >= 2
    dz = np.abs(prob.z(good) - prob.z(bad)).max()
    assert dz <= _agree_bound(prob, good, (good.residual, bad.residual)), dz


def test_a_predictor_off_the_branch_fails_in_a_few_tangent_maps(branch, monkeypatch):
    """A predictor far off the orbit (every rod turned by 0.5 rad): Newton's residual does not
    halve even with a Jacobian of its own iterate, and the corrector gives up there instead of
    spending its corrector_max iterations (each a tangent map of 13 period maps)."""
    prob, a = branch
    z_pred = prob.z(a) + 1.0 * a.tau
    z_pred[:3] += 0.5 / prob.a
    calls = _counting(prob, monkeypatch)
    pt = prob.corrector(z_pred, a.tau, jacobian=a.jacobian)
    if pt is not None:   # Newton found an orbit from there: then it is one
        assert pt.residual < SETTINGS.newton_tol
    assert len(calls) <= 3 < prob.corrector_max


def test_counted_periods_are_the_runs_of_the_maps():
    """A period map over k periods counts k, its central perturbation tangent 13 k (the nominal
    run and ±ε along six directions), nested tallies each count everything within them."""
    sc = load_scenario(BLUE.seed)
    x = np.asarray(reference_orbit(BLUE)["state"], float)
    maps = PeriodMaps(sc)
    with counted_periods() as outer:
        studies.period_map(sc.params, x, 2, SETTINGS, variational=False, maps=maps)
        assert outer["periods"] == 2
        with counted_periods() as inner:
            studies.period_map(sc.params, x, 1, SETTINGS, maps=maps)
        assert inner["periods"] == 13
        assert outer["periods"] == 15
        forward = studies.OrbitSettings(rtol=1e-10, tangent="perturbation",
                                        tangent_scheme="forward")
        studies.period_map(sc.params, x, 1, forward, maps=maps)
        assert outer["periods"] == 22
    studies.period_map(sc.params, x, 1, SETTINGS, variational=False, maps=maps)
    assert outer["periods"] == 22


def test_a_continuation_cell_stops_once_its_projected_time_exceeds_its_budget():
    """A cell projects its time from its own measured seconds per period and the work left (the
    reference's count through its perturbation tangent): told the work is 10⁶ periods of each
    kind, it stops as 'over budget' as soon as both costs are measured (each kind's second
    call: a few tangent maps in), naming the projection; told its real work, it finishes."""
    orbit = reference_orbit(BLUE)
    task = {"engine": "reference", "transition": BLUE.key, "method": "continuation",
            "options": {}, "orbit": orbit, "budget": 600.0, "locate_tol": 1e-7,
            "orbit_settings": {"rtol": 1e-10, "tangent": "perturbation"}}
    done = locate(task)
    assert done["status"] == "ok" and done["work"]["tangent"] > 0 and done["work"]["flow"] > 0
    huge = locate({**task, "work": {"flow": 1e6, "tangent": 1e6}})
    assert huge["status"] == "over budget" and "projected" in huge["message"], huge
    assert huge["work"]["tangent"] <= 4 < done["work"]["tangent"]
    own = locate({**task, "work": done["work"]})
    assert own["status"] == "ok" and own["value"] == done["value"]
