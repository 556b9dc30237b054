"""The compiled driver against its independent oracle (scipy's DOP853 with terminal events).

The oracle (the test oracle (``tests/oracle.py``)) shares the model's CasADi functions
with the driver and nothing of its algorithm, so the two agree only to their
integration errors, never bit for bit: the tests below compare states, impact times
and contact start/end times at a tolerance derived from those errors.  (The tests of
the former Python transcription of the driver also asserted equal counts of rhs
evaluations; that tested the transcription, not the solution, and has no meaning
between different integrators, so it is gone.)

Tolerance (:func:`derived_tolerance`): each solver's global error is estimated a
posteriori from a second, more accurate run of the same solver, E = max |run - run'|,
with the error law the convergence tests check:

* adaptive (DOPRI5, DOP853) at tolerance τ = 1e-11 (atol τ/100) against τ/100: the
  global error scales like τ^q with q >= 0.7 (test_dopri5_tolerance_proportionality,
  test_oracle_tolerance_proportionality: a ratio of at least 100^0.7 = 25 per factor 100),
  so error(τ) <= E + error(τ)/25, i.e. error(τ) <= 25/24 E;
* RK4 with N = 1000 steps per period against 4N: order >= 3.8
  (test_rk4_converges_with_order_4), a ratio of at least 4^3.8 = 194, so
  error(N) <= 194/193 E;

and two correct solvers of the same problem differ by at most the sum of their errors.
Event times: the compiled driver locates them to event_tol, set to 1e-14 here (added to
the time tolerances; scipy's brentq on DOP853's dense output is exact to a few ulp).  The
maxima are taken over every sample, every impact time and every contact start/end time
separately (states, impact times, contact times).

Those self-estimates sit at round-off where the orbit amplifies it (an accumulation of
impacts): there the difference of two runs says nothing of the error.  So every tolerance
also carries the arithmetic floor: the compiled run's spread over its arithmetic variants
(:func:`mbxval.comparisons.runs.calibrate.arithmetic_spread`: its contracted build, x0 moved
by one ulp, events located to event_tol/100; measured here, on this machine), once for each
solver (the oracle's round-off is amplified by the same orbit), times the derivation's
FLOOR_SAFETY (:mod:`mbxval.comparisons.analysis.derivation`).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from oracle import solve

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.reference.flow import Flow, IntegratorOptions
from mbxval.reference import Status, load_scenario, paper_parameters
from mbxval.reference.scenario import scenario_from_params

#: agreements derived below 1e-6 (module docstring)
pytestmark = pytest.mark.tight

PAPER = paper_parameters(0.75)
NOWALL = paper_parameters(0.75, eta=math.inf)
PLASTIC = paper_parameters(0.75, e=0.0)
X_CHAOS = [0.0, 0.5, 1.7, 0.0, 0.0, 0.0]        # impacts a few times per period
X_RATTLE = [0.3, 0.5, 0.9, 0.0, 0.0, 0.5]
X_PLASTIC = [0.7677, 3.0722, -1.7888, -0.2351, -1.2674, 0.2713]  # tip: impact, rest, release, ...
TAU = 1e-11                                       # rtol of both adaptive solvers (atol = τ/100)
EVENT_TOL = 1e-14                                 # the compiled driver's event times
ADAPTIVE_FACTOR = 25 / 24                         # error(τ) <= 25/24 max |run(τ) - run(τ/100)|
RK4_FACTOR = 4**3.8 / (4**3.8 - 1)                # error(N) <= 194/193 max |run(N) - run(4N)|


def compiled(params, x0, t_end, grid, **options):
    """A compiled run as (samples (k, 6), impacts, contacts incl. an open one, status)."""
    f = Flow(params, x0, 0.0, options=IntegratorOptions(event_tol=EVENT_TOL, **options))
    span = f.advance(t_end, t_out=grid)
    contacts = list(span.contacts) + ([f.open_contact()] if f.open_contact() else [])
    return span.x, list(span.impacts), contacts, span.status


def oracle(params, x0, t_end, grid, rtol, **options):
    r = solve(params, x0, 0.0, t_end, grid, rtol=rtol, atol=rtol * 1e-2, **options)
    return r.x, list(r.impacts), list(r.contacts), r.status


def differences(a, b) -> dict:
    """Largest differences of two runs: states, impact times, contact start/end times, and the
    normal forces of the contact phases (sample by sample: both solvers sample a phase at its
    start and end, at the grid times inside and before/after each impact during it)."""
    xa, ia, ca, sa = a
    xb, ib, cb, sb = b
    assert sa is Status.SUCCESS and sb is Status.SUCCESS, (sa, sb)
    assert [i.constraint for i in ia] == [i.constraint for i in ib]   # the same impact sequence
    assert [c.constraint for c in ca] == [c.constraint for c in cb]   # and contact phases
    assert [len(c.force) for c in ca] == [len(c.force) for c in cb]   # sampled alike
    ends = lambda cs: np.array([[c.t_start, c.t_end] for c in cs]).reshape(-1, 2)  # noqa: E731
    forces = [np.abs(np.subtract(p.force, q.force)).max() for p, q in zip(ca, cb)]
    return {"x": float(np.abs(xa - xb).max()),
            "impacts": float(np.abs(np.array([i.t for i in ia]) - [i.t for i in ib]).max(initial=0.0)),
            "contacts": float(np.abs(ends(ca) - ends(cb)).max(initial=0.0)),
            "forces": float(max(forces, default=0.0))}


def derived_tolerance(own_compiled: dict, compiled_factor: float, own_oracle: dict, floor: dict) -> dict:
    """Bound on |compiled - oracle| from each solver's self-estimate and the run's arithmetic
    floor (module docstring)."""
    tol = {k: compiled_factor * own_compiled[k] + ADAPTIVE_FACTOR * own_oracle[k]
           + FLOOR_SAFETY * 2.0 * floor[k] for k in own_compiled}
    tol["impacts"] += EVENT_TOL
    tol["contacts"] += EVENT_TOL
    return tol


def floor_of(params, x0, t_end, grid, **options) -> dict:
    """The compiled run's arithmetic floor per quantity of :func:`differences`."""
    sc = scenario_from_params(params, x0, run={"t_end": t_end}, name="floor")
    options = {"event_tol": EVENT_TOL, **options}
    dt = float(grid[1] - grid[0]) if len(grid) > 1 else 0.0
    s = arithmetic_spread(sc, options, t_end=t_end, dt_out=dt)
    return {"x": s["x"], "impacts": s["impacts"], "contacts": s["contacts"], "forces": s["forces"]}


def assert_agree(params, x0, t_end, grid, *, integrator="dopri5", **rules):
    if integrator == "rk4":
        N = 1000
        c1 = compiled(params, x0, t_end, grid, integrator="rk4", steps_per_period=N, **rules)
        c2 = compiled(params, x0, t_end, grid, integrator="rk4", steps_per_period=4 * N, **rules)
        factor = RK4_FACTOR
        opts = {"integrator": "rk4", "steps_per_period": N}
    else:
        c1 = compiled(params, x0, t_end, grid, integrator="dopri5", rtol=TAU, atol=TAU / 100, **rules)
        c2 = compiled(params, x0, t_end, grid, integrator="dopri5", rtol=TAU / 100,
                      atol=TAU / 1e4, **rules)
        factor = ADAPTIVE_FACTOR
        opts = {"integrator": "dopri5", "rtol": TAU, "atol": TAU / 100}
    o1 = oracle(params, x0, t_end, grid, TAU, **rules)
    o2 = oracle(params, x0, t_end, grid, TAU / 100, **rules)
    floor = floor_of(params, x0, t_end, grid, **opts, **rules)
    tol = derived_tolerance(differences(c1, c2), factor, differences(o1, o2), floor)
    diff = differences(c1, o1)
    print(f"compiled ({integrator}) vs oracle: {diff}; derived tolerance {tol}")
    for k in diff:
        assert diff[k] <= tol[k], (k, diff, tol)
    return c1, o1, diff, tol


# ------------------------------------------------------------------ free flight and impacts --

@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_compiled_agrees_with_oracle_through_impacts(integrator):
    grid = np.linspace(0.0, 6.0, 25)
    c, o, diff, tol = assert_agree(PAPER, X_CHAOS, 6.0, grid, integrator=integrator)
    assert len(c[1]) == len(o[1]) >= 8
    assert tol["x"] < (1e-6 if integrator == "rk4" else 1e-9)   # the check is a sharp one


def test_compiled_agrees_with_oracle_through_contact_phases():
    """q1 = 0.4 with a large v_stick: the tip rattles (49 impacts), rests (contact), is released."""
    grid = np.linspace(0.0, 6.0, 61)
    c, o, diff, tol = assert_agree(paper_parameters(0.4), X_RATTLE, 6.0, grid, v_stick=1e-2)
    assert len(c[1]) >= 40 and len(c[2]) == 1 and c[2][0].constraint == 3
    assert c[2][0].t_end < 6.0                                    # a release, compared too


def test_compiled_agrees_with_oracle_through_plastic_impacts_and_releases():
    """e = 0: every impact leaves the tip at rest on the wall, every contact ends in a release."""
    grid = np.linspace(0.0, 22.0, 89)
    c, o, diff, tol = assert_agree(PLASTIC, X_PLASTIC, 22.0, grid)
    assert len(c[1]) == len(c[2]) == 6
    assert all(p.t_start == i.t for p, i in zip(c[2], c[1]))
    assert all(p.t_start == i.t for p, i in zip(o[2], o[1]))       # the oracle's rule too


def test_compiled_agrees_with_oracle_through_two_point_contact():
    """two-point-contact: O3 and the tip held together, O3 lifts off (its force reaches 0),
    the tip lifts off, rattles (impacts accumulating, e = 0.5) and rests again; O3 hits while
    the tip is held.  Held sets, releases, forces and the impact on the active set agree."""
    sc = load_scenario("two-point-contact")
    grid = np.linspace(0.0, 12.0, 121)
    c, o, diff, tol = assert_agree(sc.params, sc.x0, 12.0, grid)
    assert [ph.constraint for ph in c[2]] == [2, 3, 3] and len(c[1]) == 23
    assert c[2][0].t_start == c[2][1].t_start == 0.0 < c[2][0].t_end < c[2][1].t_end
    # a sharp check: far below what an integrator setting moves (RK4 at 1000 steps per period
    # is 4e-6 off the converged contact start of unequal-rods, the ci gate's persistent-contact case)
    assert tol["contacts"] < 1e-7 and tol["forces"] < 1e-6


def test_compiled_agrees_with_oracle_through_a_plastic_two_point_landing():
    """e = 0: O3 lands and is held, the tip lands while O3 is held (one impact on A = {O3, tip}
    with e = 0 on the tip's row), both are held, O3 lifts off, the tip stays."""
    p = load_scenario("two-point-contact").params.replace(e=0.0)
    x0 = [0.0, math.acos(0.8) + 0.02, math.pi / 2 + 0.01, 0.0, 0.0, 0.0]
    grid = np.linspace(0.0, 3.0, 31)
    c, o, diff, tol = assert_agree(p, x0, 3.0, grid)
    assert [i.constraint for i in c[1]] == [2, 3] and [ph.constraint for ph in c[2]] == [2, 3]
    assert c[2][0].t_end < 3.0 == c[2][1].t_end


def test_oracle_tolerance_proportionality():
    """DOP853 in the oracle: the global error scales like rtol (what the derivation assumes)."""
    T = 4 * math.pi
    grid = np.linspace(0.0, T, 11)
    ref = solve(NOWALL, X_CHAOS, 0.0, T, grid, rtol=2.3e-14, atol=1e-16).x
    err = {r: np.abs(solve(NOWALL, X_CHAOS, 0.0, T, grid, rtol=r, atol=r * 1e-2).x - ref).max()
           for r in (1e-7, 1e-9, 1e-11)}
    for a, b in ((1e-7, 1e-9), (1e-9, 1e-11)):
        assert err[a] / err[b] > 100**0.7, err   # global error ~ rtol^q with q >= 0.7


# ------------------------------------------------------------------------------ statuses --

def test_nonfinite_state_stops_both_with_status():
    x_bad = [0.1, 0.2, 0.3, 1e160, 0.0, 0.0]
    eng = make_engine("reference", scenario_from_params(NOWALL, X_CHAOS, run={"t_end": 1.0}, name="t"))
    res = eng.simulate(x0=x_bad, t_end=1.0)
    assert res.status is Status.NONFINITE
    assert "non-finite" in res.message and "t = 0" in res.message
    ref = solve(NOWALL, x_bad, 0.0, 1.0)
    assert ref.status is Status.NONFINITE and "t = 0" in ref.message
    assert ref.t_final == res.t_final == 0.0


@pytest.mark.slow
def test_compiled_agrees_with_oracle_through_a_long_rattle():
    """q1 = 0, e = 1, v_stick = 1e-3: 1229 ever slower impacts of the tip, then it rests."""
    grid = np.linspace(0.0, 14.0, 29)
    c, o, diff, tol = assert_agree(paper_parameters(0.0), X_RATTLE, 14.0, grid, v_stick=1e-3)
    assert len(c[1]) == len(o[1]) == 1229 and len(c[2]) == 1
