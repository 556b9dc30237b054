"""The reference engine: integrators, events, impacts, persistent contact, statuses, options.

Its agreement with the independent oracle (scipy DOP853) is tested in test_oracle.py, its plastic
impacts, rattles and held points in test_reference_contacts.py, the contact rule on every engine
that declares it in tests/engines/test_contact_rule.py; the helpers are tests/reference_checks.py.

Tolerances, by kind (tests/conftest.py):

* round-off of an identity at one state (a gap, the impact map, an energy): k · EPS · scale;
* an event located to event_tol: |h| <= |ḣ| event_tol plus the gap's round-off;
* agreement of two integrations: each run's error from its law -- RK4 at N steps per period
  against 2N and 4N, error(N) <= E1 / (1 - ρ), E1 = |run(N) - run(2N)|, ρ = E2 / E1 the
  measured contraction of the ladder (its local order, which at the end of an impact
  accumulation is not yet 4: :func:`rk4_error`); DOPRI5 or DOP853 at rtol τ against τ/100,
  error(τ) <= 25/24 |run(τ) - run(τ/100)| (test_dopri5_tolerance_proportionality,
  test_oracle.py) -- plus FLOOR_SAFETY × the run's arithmetic floor
  (:func:`mbxval.comparisons.runs.calibrate.arithmetic_spread`, measured here);
* a convergence order: the order band of tests/conftest.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from reference_checks import (  # tests/, on pytest's pythonpath
    ADAPTIVE_FACTOR,
    EPS,
    RK4_RHO,
    gap_roundoff,
    gaps,
    located_bound,
    nd_scenario,
    rk4_error,
)
from scipy.integrate import RK45, simpson

from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY, SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread
from mbxval.engines import make_engine
from mbxval.engines.plumbing import EngineOptionError
from mbxval.engines.reference.flow import Flow, IntegratorOptions
from mbxval.reference import SimulationError, Status, model, paper_parameters

NOWALL = paper_parameters(0.75, eta=math.inf)
PAPER = paper_parameters(0.75)
X_CHAOS = [0.0, 0.5, 1.7, 0.0, 0.0, 0.0]        # impacts a few times per period
X_RATTLE = [0.3, 0.5, 0.9, 0.0, 0.0, 0.5]
X_SMOOTH = [0.2, 0.5, 1.0, 0.0, 0.0, 0.0]


# ------------------------------------------------------------ integrators --

def _orders(make_options, Ns, T=4 * math.pi):
    grid = np.linspace(0.0, T, 101)
    ref = Flow(NOWALL, X_SMOOTH, 0.0,
               options=IntegratorOptions(integrator="dopri5", rtol=1e-15, atol=1e-17)
               ).advance(T, t_out=grid).x
    errs = []
    for N in Ns:
        x = Flow(NOWALL, X_SMOOTH, 0.0, options=make_options(N)).advance(T, t_out=grid).x
        errs.append(np.abs(x - ref).max())
    return np.log2(np.array(errs[:-1]) / np.array(errs[1:])), errs


def test_rk4_converges_with_order_4(orders):
    """Order 4 within the order band; and every local order >= 3.8, what test_oracle.py's
    RK4_FACTOR assumes (the errors, 2.5e-7 and up, are far above the yardstick's 1e-13)."""
    Ns = (200, 400, 800)
    local, errs = _orders(lambda N: IntegratorOptions(steps_per_period=N), Ns)
    orders([1 / N for N in Ns], errs, 4.0, "rk4")
    assert np.all(local >= 3.8), (local, errs)


def test_dopri5_fixed_steps_converge_with_order_5(orders):
    # a tolerance that accepts every step and hmax = h0 make the adaptive code a fixed-step one
    def opts(N):
        h = 2 * math.pi / N
        return IntegratorOptions(integrator="dopri5", rtol=1e10, atol=1e10, h0=h, hmax=h)
    Ns = (200, 400, 800)
    _, errs = _orders(opts, Ns)
    orders([1 / N for N in Ns], errs, 5.0, "dopri5 fixed steps")


def test_dopri5_tolerance_proportionality():
    """The global error of the error-controlled DOPRI5 scales like rtol^q with q >= 0.7 (what
    test_oracle.py's and this file's ADAPTIVE_FACTOR assume), and it is the error control's:
    below the propagated local errors, n_steps × √6 (rtol max|x| + atol) × max ‖Φ(T, t)‖ (each
    accepted step's error estimate within the RMS norm of rtol |x| + atol over the 6
    components, the propagated fifth-order solution's local error below its embedded estimate,
    carried to T by the flow's Jacobian Φ(T, t) = Φ(T) Φ(t)⁻¹ of the variational flow): the
    bound any sum of local errors obeys."""
    T = 4 * math.pi
    ref = Flow(NOWALL, X_CHAOS, 0.0, options=IntegratorOptions(integrator="dopri5", rtol=1e-15,
                                                                atol=1e-17))
    ref.advance(T)
    # ‖Φ(T, t)‖_inf along the orbit: the growth of an error committed at t until T
    ts = np.linspace(0.0, T, 65)
    var = Flow(NOWALL, X_CHAOS, 0.0, variational=True)
    phis, xs = [], []
    for t in ts[1:]:
        var.advance(t)
        phis.append(var.phi.copy())
        xs.append(np.abs(var.x).max())
    phi_T = phis[-1]
    growth = max([np.abs(phi_T).sum(axis=1).max()]
                 + [np.abs(phi_T @ np.linalg.inv(ph)).sum(axis=1).max() for ph in phis])
    x_max = max(max(xs), np.abs(X_CHAOS).max())
    err = {}
    for rtol in (1e-6, 1e-8, 1e-10):
        f = Flow(NOWALL, X_CHAOS, 0.0, options=IntegratorOptions(integrator="dopri5", rtol=rtol,
                                                                  atol=rtol * 1e-2))
        f.advance(T)
        err[rtol] = np.abs(f.x - ref.x).max()
        steps = f.stats["steps"]
        bound = steps * math.sqrt(6) * (rtol * x_max + rtol * 1e-2) * growth
        print(f"rtol {rtol:g}: error {err[rtol]:.3g}, {steps} steps, bound {bound:.3g}")
        assert err[rtol] <= bound
    # global error ~ rtol^q with q >= 0.7 (what test_oracle.py's tolerances assume)
    assert err[1e-6] / err[1e-8] > 100**0.7 and err[1e-8] / err[1e-10] > 100**0.7, err


@pytest.mark.tight
def test_dopri5_tableau_matches_scipy():
    """The coefficients are rationals, each rounded once on each side (C literals, scipy's
    divisions): they agree to an ulp of each, 2 EPS relative (the largest, |a_43| = 11.6,
    has an ulp of 1.8e-15)."""
    from mbxval.engines.reference import compiled
    tab = compiled.dopri_tableau()
    A, B, C, E = tab["A"], tab["B"], tab["C"], tab["E"]
    ulp = dict(rtol=2 * EPS, atol=0)
    np.testing.assert_allclose(A[:6, :5], RK45.A, **ulp)
    assert not np.any(np.triu(A))                  # explicit
    np.testing.assert_allclose(B[:6], RK45.B, **ulp)
    np.testing.assert_allclose(C[:6], RK45.C, **ulp)
    np.testing.assert_allclose(E, RK45.E, **ulp)
    np.testing.assert_allclose(A[6], B, atol=0)  # FSAL


# ----------------------------------------------------------------- events --

@pytest.mark.tight
def test_impacts_lie_on_the_wall_and_separate():
    flow = Flow(PAPER, X_CHAOS, 0.0)
    event_tol = flow.options.event_tol
    span = flow.advance(100.0)
    assert span.status.ok and len(span.impacts) > 50
    m, p = model(), PAPER.vector()
    for imp in span.impacts:
        x_minus = np.concatenate([imp.psi, imp.dpsi_minus])
        x_plus = np.concatenate([imp.psi, imp.dpsi_plus])
        h, hd_minus = gaps(PAPER, x_minus)
        _, hd_plus = gaps(PAPER, x_plus)
        i = imp.constraint - 1
        # located on the gap: to event_tol in time, |h| <= |ḣ| event_tol, plus the gap's round-off
        assert abs(h[i]) <= abs(hd_minus[i]) * event_tol + gap_roundoff(PAPER)
        # Eq. 22 with e = 1: round-off of the impact map (a 3x3 solve, ~100 operations) and of
        # the rate ∇h·ψ̇: 100 EPS of the terms |∇h| |ψ̇|
        grad = np.array(m.gaps(x_minus, p)[2])[i]
        scale = np.abs(grad).sum() * max(np.abs(imp.dpsi_minus).max(), np.abs(imp.dpsi_plus).max())
        assert hd_minus[i] < 0 and abs(hd_plus[i] + hd_minus[i]) <= 100 * EPS * scale
    # never fired twice: consecutive impacts on one constraint are separated by a flight (a
    # second firing would follow within the event precision; 1e6 event_tol is no flight's limit
    # but far above that)
    for a, b in zip(span.impacts, span.impacts[1:]):
        if a.constraint == b.constraint:
            assert b.t - a.t > 1e6 * event_tol
    assert flow.stats["min_gap"] >= -located_bound(PAPER, span.impacts, event_tol)


@pytest.mark.tight
def test_impact_times_are_precise():
    """Located to event_tol: the first impact (same steps up to it, only the location differs)
    moves by at most the two event tolerances, and the tolerance matters.  Accurate to the
    integrator's error: the default RK4's impact times are within its error (from N, 2N, 4N)
    plus the converged DOPRI5's own (rtol 1e-13 against 1e-11) and FLOOR_SAFETY × the run's
    arithmetic floor of the converged times; that error is below the issue's 1e-6, the
    impact-time tolerance the rigid engines' checks are held to."""
    def run(**kw):
        return make_engine("reference", nd_scenario(PAPER, X_CHAOS, t_end=15.0), **kw).simulate()
    base, loose = run(event_tol=1e-12), run(event_tol=1e-6)
    assert len(base.impacts) == len(loose.impacts) >= 5
    assert abs(base.impacts[0].t - loose.impacts[0].t) <= 1e-6 + 1e-12     # located to event_tol
    assert np.abs(base.impact_times - loose.impact_times).max() > 0        # and the tolerance matters
    rk4 = rk4_error([base, run(steps_per_period=2000), run(steps_per_period=4000)])["impacts"]
    exact = run(integrator="dopri5", rtol=1e-13, atol=1e-15)
    check = run(integrator="dopri5", rtol=1e-11, atol=1e-13)
    own = ADAPTIVE_FACTOR * np.abs(check.impact_times - exact.impact_times).max() / 25
    floor = arithmetic_spread(nd_scenario(PAPER, X_CHAOS, t_end=15.0),
                              {"integrator": "dopri5", "rtol": 1e-13, "atol": 1e-15})["impacts"]
    tol = rk4 + own + FLOOR_SAFETY * floor
    err = np.abs(base.impact_times - exact.impact_times).max()
    print(f"impact times: RK4 vs converged {err:.3g}; RK4's error {rk4:.3g}, converged's {own:.3g}, floor {floor:.3g}")
    assert err <= tol
    assert tol < 1e-6


def _own_max_depth(opts, t_end=6.0):
    """Largest depth of the tip on the integrator's own trajectory (no wall), and its time."""
    g = np.linspace(0.0, t_end, 60001)
    x = Flow(NOWALL, X_SMOOTH, 0.0, options=opts).advance(t_end, t_out=g).x
    depth = np.cos(x[:, 0]) + np.cos(x[:, 1]) + np.cos(x[:, 2])
    k = int(np.argmax(depth))
    return depth[k], g[k], x[k], g[1] - g[0]


@pytest.mark.tight
@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_grazing_dip_inside_a_step_is_found_once(integrator):
    # RK4 step 0.157 (DOPRI5 steps up to 0.39): a penetration of 1e-7 lasts ~1e-3, so both
    # ends of the step stay outside; the wall is put 1e-7 above / below the deepest point
    # of the integrator's own wall-free trajectory (identical up to the first touch)
    # the entry is where the parabola h = -δ + ½ |ḧ| (t - t_max)² of the dip crosses 0,
    # t_max - sqrt(2 δ / |ḧ|), to the sampling of t_max (the cubic term of the dip is below it)
    opts = IntegratorOptions(integrator=integrator, steps_per_period=40, rtol=1e-10, atol=1e-12)
    dmax, tmax, xmax, dt = _own_max_depth(opts)
    delta = 1e-7
    hdd = abs(float(np.array(model().gap_acceleration(xmax, tmax, PAPER.vector())).ravel()[2]))
    for offset, expected in ((-delta, 1), (+delta, 0)):
        p = PAPER.replace(eta=dmax + offset)
        flow = Flow(p, X_SMOOTH, 0.0, options=opts)
        span = flow.advance(tmax + 0.5)
        assert len(span.impacts) == expected, (integrator, offset, [i.t for i in span.impacts])
        if expected:
            assert span.impacts[0].constraint == 3
            entry = tmax - math.sqrt(2 * delta / hdd)
            print(f"{integrator}: entry {span.impacts[0].t:.8f}, parabola {entry:.8f}, sampling {dt:.1e}")
            assert abs(span.impacts[0].t - entry) <= dt
            assert flow.stats["min_gap"] >= -located_bound(p, span.impacts, opts.event_tol)


def test_initial_penetration_is_a_clear_error():
    with pytest.raises(SimulationError, match=r"penetrates the wall: h3 = .* < 0"):
        Flow(PAPER, [0.0, 0.0, 0.0, 0, 0, 0], 0.0)
    eng = make_engine("reference", nd_scenario(PAPER, X_CHAOS))
    with pytest.raises(SimulationError, match="h3"):
        eng.simulate(x0=[0.0, 0.1, 0.1, 0, 0, 0])


# ----------------------------------------------------------------- energy --

@pytest.mark.tight
def test_energy_conserved_across_thousands_of_elastic_impacts():
    """No damping, no forcing, e = 1: every impact keeps the energy to round-off (the impact
    map's 3x3 solve and the energy's ~50 operations: 100 EPS of |E|), so the run's energy
    error is RK4's own, O(h^4): doubling the steps divides its spread by 2^4, at least by
    2^(4 - SHARP_BAND) (an impact that leaked energy would leak at every N: order ~0)."""
    p = paper_parameters(0.0, c=0.0, e=1.0)           # no damping, no forcing, e = 1
    grid = np.linspace(0.0, 5000.0, 51)
    spreads = []
    for N in (1000, 2000):
        flow = Flow(p, [0.5, -0.5, 1.0, 0, 0, 0], 0.0, options=IntegratorOptions(steps_per_period=N))
        span = flow.advance(5000.0, t_out=grid)
        assert span.status.ok and len(span.impacts) > 2000
        E, _ = energies(p, span.x, span.t)
        spreads.append(np.ptp(E))
        if N == 1000:
            imps = span.impacts[:200]                     # Eq. 22-23 keep the kinetic energy
            ts = [i.t for i in imps]
            e_minus, _ = energies(p, [np.r_[i.psi, i.dpsi_minus] for i in imps], ts)
            e_plus, _ = energies(p, [np.r_[i.psi, i.dpsi_plus] for i in imps], ts)
            assert np.all(np.abs(e_plus - e_minus) <= 100 * EPS * np.maximum(1.0, np.abs(e_minus)))
    print(f"energy spread at N = 1000, 2000: {spreads}")
    assert spreads[0] / spreads[1] >= 2.0 ** (4 - 0.5), spreads   # SHARP_BAND of conftest.py


def energies(params, xs, ts):
    """(E, forcing power - damping power) at many states: xs (n, 6), ts (n,)."""
    fn = model().energy.map(len(ts))
    E, fp, dp = fn(np.asarray(xs).T, np.asarray(ts)[None, :], params.vector())
    return np.asarray(E).ravel(), np.asarray(fp - dp).ravel()


def _balance(p, N, dt, t_end):
    """(E(t_end) - E(0), [the work by Simpson's rule on the grid of dt, on every second sample],
    the quadrature's sum of |P| dt) of a run at N steps per period, piecewise between impacts."""
    grid = np.arange(0.0, t_end + dt / 2, dt)
    flow = Flow(p, X_CHAOS, 0.0, options=IntegratorOptions(steps_per_period=N))
    span = flow.advance(t_end, t_out=grid)
    assert len(span.impacts) >= 10
    E, power = energies(p, span.x, span.t)
    imp_t = np.array([i.t for i in span.impacts])
    _, p_minus = energies(p, [np.r_[i.psi, i.dpsi_minus] for i in span.impacts], imp_t)
    _, p_plus = energies(p, [np.r_[i.psi, i.dpsi_plus] for i in span.impacts], imp_t)
    # pieces between impacts: samples strictly inside plus the one-sided end values
    bounds = np.r_[0.0, imp_t, grid[-1]]
    start_p = np.r_[power[0], p_plus]
    end_p = np.r_[p_minus, power[-1]]
    works = []
    for stride in (1, 2):
        g, pw, work = grid[::stride], power[::stride], 0.0
        for k in range(len(bounds) - 1):
            a, b = bounds[k], bounds[k + 1]
            inside = (g > a) & (g < b)
            ts = np.r_[a, g[inside], b]
            ps = np.r_[start_p[k], pw[inside], end_p[k]]
            work += simpson(ps, x=ts) if len(ts) > 2 else np.trapezoid(ps, ts)
        works.append(work)
    return E[-1] - E[0], works, float(np.abs(power).sum() * dt)


@pytest.mark.tight
def test_energy_balance_with_damping_and_forcing():
    """E(t) - E(0) = integral of (forcing power - damping power), piecewise between impacts.

    The balance holds along each run's own trajectory (whatever round-off or the step did to the
    chaotic orbit), so its residual is the quadrature's and the integrator's local errors':
    Simpson's on the grid, SAFETY × its Richardson estimate |S_h - S_2h| / 15 (h^4 law);
    RK4's, from the residual at N and 2N (order >= 3.8: error(N) <= |r(N) - r(2N)| / (1 - 2^-3.8),
    SAFETY × that); and the sums' round-off, n EPS Σ|P| dt.  Any residual the step and the grid
    do not move (a wrong power, a wall that does work) fails it."""
    p = PAPER  # e = 1, c = 0.1, q1 = 0.75
    dt, t_end, N = 0.005, 40.0, 2000
    dE, (work, coarse), total = _balance(p, N, dt, t_end)
    dE2, (work2, _), _ = _balance(p, 2 * N, dt, t_end)
    quad = abs(work - coarse) / 15
    rk4 = abs((dE - work) - (dE2 - work2)) / (1 - RK4_RHO)
    roundoff = (t_end / dt) * EPS * total
    bound = SAFETY * (quad + rk4) + roundoff
    print(f"energy balance: residual {abs(dE - work):.3g}; quadrature {quad:.3g}, RK4 {rk4:.3g}, "
          f"round-off {roundoff:.3g}: bound {bound:.3g}")
    assert abs(dE - work) <= bound
    assert abs(dE) > 1e-2  # the balance is not trivially zero


# --------------------------------------------------------------- rattling --

@pytest.mark.tight
def test_rattling_case_terminates_without_penetration():
    """The issue's case (q1 = 0.75, e = 1, t = 60): ends quickly; no gap below what an event
    located to event_tol leaves (|ḣ| event_tol, :func:`located_bound`) -- a penetration would be
    a step across the wall, of the order of the step's motion."""
    sc = nd_scenario(PAPER, X_RATTLE, t_end=60.0, dt_out=0.01)
    for integrator in ("rk4", "dopri5"):
        eng = make_engine("reference", sc, integrator=integrator)
        res = eng.simulate()
        assert res.status.ok or res.status in (Status.MAX_EVENTS, Status.IMPACT_ACCUMULATION)
        assert res.status.ok or "constraint 3" in res.message
        h = PAPER.eta - np.cumsum(np.cos(res.x[:, :3]), axis=1)
        below = located_bound(PAPER, res.impacts, eng.integrator_options.event_tol)
        assert h.min() >= -below and res.stats["min_gap"] >= -below
        assert res.t_final == 60.0 or res.contacts or not res.status.ok


@pytest.mark.tight
def test_unforced_rattling_rests_on_the_wall_or_stops_clearly():
    """q1 = 0: dampers drain the tip resting near the wall (impacts accumulate)."""
    p = paper_parameters(0.0)
    # the rattling rule catches it: one persistent contact phase, no penetration
    f = Flow(p, X_RATTLE, 0.0, options=IntegratorOptions(v_stick=1e-3))
    span = f.advance(30.0, t_out=np.linspace(0, 30, 301))
    assert span.status.ok and f.contact == 3 and f.open_contact().t_start < 20.0
    h = p.eta - np.cumsum(np.cos(span.x[:, :3]), axis=1)
    assert h.min() >= -located_bound(p, span.impacts, f.options.event_tol)
    assert abs(h[-1, 2]) <= gap_roundoff(p)           # held on the wall: projected onto h3 = 0
    # without the rule the run stops and says where
    f = Flow(p, X_RATTLE, 0.0, options=IntegratorOptions(v_stick=1e-3, persistent_contact=False))
    span = f.advance(30.0)
    assert span.status is Status.IMPACT_ACCUMULATION
    assert "constraint 3" in span.message and "t = 1" in span.message
    assert span.impacts[-1].t < 20.0


def test_engine_capabilities_and_options():
    eng = make_engine("reference", nd_scenario(PAPER, X_CHAOS), integrator="dopri5", rtol=1e-9)
    assert eng.integrator_options.integrator == "dopri5" and eng.integrator_options.rtol == 1e-9
    assert eng.capabilities.persistent_contact and "variational" in eng.capabilities.spectra
    assert eng.capabilities.time == "nondimensional"
    with pytest.raises(ValueError, match="integrator"):
        make_engine("reference", nd_scenario(PAPER, X_CHAOS), integrator="euler")
    with pytest.raises(EngineOptionError, match="reference: option stepz: unknown"):
        make_engine("reference", nd_scenario(PAPER, X_CHAOS), stepz=3)
    for name, bad in (("gap_tol", -1.0), ("v_stick", 0.0), ("wall_clock_limit", "1h"),
                      ("persistent_contact", 1), ("max_events_per_step", 0), ("hmax", -0.1)):
        with pytest.raises(EngineOptionError, match=f"reference: option {name}"):
            make_engine("reference", nd_scenario(PAPER, X_CHAOS), **{name: bad})
    # the common options' names and defaults (engines.plumbing), the scenario's [run] table
    o = make_engine("reference", nd_scenario(PAPER, X_CHAOS, steps_per_period=300)).integrator_options
    assert (o.gap_tol, o.wall_clock_limit, o.v_stick, o.max_rattle_impacts) == (1e-9, 3600.0, 1e-6, 20000)
    assert o.steps_per_period == 300 and o.h0 is None and o.hmax is None
    # the same steps with or without an output grid (DOPRI5 samples by its dense output)
    x1 = eng.advance(np.array(X_CHAOS), 0.0, 5.0)
    res = eng.simulate(t_end=5.0)
    np.testing.assert_array_equal(x1, res.x_final)


def test_simulate_cli_json(capsys):
    import json

    from mbxval.comparisons.cli import main
    assert main(["simulate", "smooth", "--t-end", "3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["engine"] == "reference" and d["final"]["t"] == 3.0 and len(d["final"]["psi"]) == 3
    assert main(["simulate", "unequal-rods", "--t-end", "10", "--json",
                 "--option", "integrator=dopri5"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["impacts"] and {"t", "constraint", "dpsi_minus", "dpsi_plus"} <= set(d["impacts"][0])
    assert all(i["constraint"] in (1, 2, 3) for i in d["impacts"])


def test_missing_compiler_is_a_clear_error(monkeypatch, tmp_path):
    from mbxval.engines.reference import compiled
    monkeypatch.setenv("CC", "no-such-compiler-mbxval")
    with pytest.raises(compiled.CompilerNotFound, match="no C compiler found.*install gcc or set CC"):
        compiled.find_compiler()
    monkeypatch.setenv("MBXVAL_CACHE", str(tmp_path / "cache"))
    assert compiled.cache_dir() == tmp_path / "cache"
    monkeypatch.delenv("MBXVAL_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compiled.cache_dir() == tmp_path / "mbxval"


def test_generated_names_are_prefixed():
    """Every non-static function of the library is mbx_*: nothing can clash with libc (``step``)."""
    import re

    from mbxval.engines.reference import compiled
    src = compiled.generate_source()
    src = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    defined = re.findall(r"^(?!static)(?:CASADI_SYMBOL_EXPORT\s+)?(?:const\s+)?[A-Za-z_]\w*[\s\*]+"
                         r"([A-Za-z_]\w*)\s*\([^;]*?\)\s*\{", src, flags=re.M)
    assert "mbx_integrate" in defined and "mbx_rhs" in defined
    # CasADi's helpers are renamed by a macro to mbx_gen_*
    assert "#define CASADI_PREFIX(ID) mbx_gen_ ## ID" in src
    renamed = {n for n in defined if f"#define {n} CASADI_PREFIX(" in src}
    assert all(name.startswith("mbx_") for name in set(defined) - renamed), sorted(set(defined))


@pytest.mark.tight
def test_driver_sincos_is_accurate_to_an_ulp():
    from mbxval.engines.reference.compiled import sincos3
    rng = np.random.default_rng(5)
    xs = np.concatenate([rng.uniform(-10, 10, 3000), rng.uniform(-1e5, 1e5, 600),
                         np.arange(-40, 41) * np.pi / 4, [1e7, -3e8, 0.0, -0.0, 1e-300]])
    xs = xs[: len(xs) // 3 * 3].reshape(-1, 3)
    worst = 0.0
    for x in xs:
        sc = sincos3(x)
        ref = np.r_[np.sin(x), np.cos(x)]
        worst = max(worst, np.abs(sc - ref).max())
    assert worst <= 2 * EPS, worst  # two ulps of the largest value, 1 (NumPy's own: within one)


# ------------------------------------------------------- return codes, pauses, wall clock --

def test_return_codes_are_generated_from_the_status_enum():
    """One definition of every number: the C enum is generated from Status and DriverCode."""
    import re
    from pathlib import Path

    from mbxval.engines.reference import compiled
    src = compiled.generate_source()
    enum = re.search(r"enum \{ (MBX_SUCCESS = 0[^}]*) \};", src).group(1)
    generated = {name: int(code) for name, code in (e.split(" = ") for e in enum.split(", "))}
    assert generated == {**{f"MBX_{s.name}": s.code for s in Status},
                         **{f"MBX_{c.name}": int(c) for c in compiled.DriverCode}}
    assert len(set(generated.values())) == len(generated)                # no code used twice
    driver = (Path(compiled.__file__).with_name("solver.c")).read_text()
    assert "enum { MBX_" not in driver                                    # not defined by hand
    assert {"MBX_SUCCESS", "MBX_IMPACT_ACCUMULATION", "MBX_NONFINITE", "MBX_MAX_EVENTS",
            "MBX_BUFFER_FULL", "MBX_BAD_INPUT", "MBX_PAUSED"} <= set(re.findall(r"MBX_[A-Z_]+", driver))


def _run(pause_evals, integrator, params, x0, t_end, grid, variational=False):
    f = Flow(params, x0, 0.0, options=IntegratorOptions(integrator=integrator, rtol=1e-9, atol=1e-11),
             variational=variational, pause_evals=pause_evals)
    span = f.advance(t_end, t_out=grid)
    return f, span


@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_pauses_do_not_change_the_trajectory(integrator):
    """The driver pauses every pause_evals rhs evaluations (for the wall-clock check) and resumes
    exactly: the same steps, events and tangent map, bit for bit, with or without pauses."""
    PLASTIC = paper_parameters(0.75, e=0.0)
    X_PLASTIC = [0.7677, 3.0722, -1.7888, -0.2351, -1.2674, 0.2713]
    grid = np.linspace(0.0, 12.0, 97)
    fa, a = _run(10**9, integrator, PLASTIC, X_PLASTIC, 12.0, grid, variational=True)
    fb, b = _run(31, integrator, PLASTIC, X_PLASTIC, 12.0, grid, variational=True)
    assert fb.stats["rhs_evaluations"] > 100 * 31                     # paused a hundred times
    assert a.status.ok and b.status.ok and len(a.impacts) == 3 and len(a.contacts) == 3
    assert np.array_equal(a.x, b.x) and np.array_equal(fa.x, fb.x) and np.array_equal(fa.phi, fb.phi)
    assert [(i.t, i.constraint, *i.dpsi_plus) for i in a.impacts] == \
        [(i.t, i.constraint, *i.dpsi_plus) for i in b.impacts]
    assert a.contacts == b.contacts
    assert {k: v for k, v in fa.stats.items()} == {k: v for k, v in fb.stats.items()}


def test_wall_clock_limit_stops_the_span_with_time_limit():
    grid = np.linspace(0.0, 200.0, 201)
    full = Flow(PAPER, X_CHAOS, 0.0).advance(200.0, t_out=grid)
    # any machine needs more than a nanosecond for 5000 rhs evaluations
    f = Flow(PAPER, X_CHAOS, 0.0, options=IntegratorOptions(wall_clock_limit=1e-9), pause_evals=5000)
    span = f.advance(200.0, t_out=grid)
    assert span.status is Status.TIME_LIMIT
    assert span.message.startswith("reference: wall-clock limit of 1e-09 s (wall_clock_limit) "
                                   f"reached at t = {f.t:.12g} of 200")
    assert "steps (rk4, 1000 steps per period)" in span.message and "impacts" in span.message
    assert 0.0 < f.t < 200.0 and 0 < len(span.t) < len(grid)
    assert np.array_equal(span.x, full.x[: len(span.t)])              # the same trajectory so far
    # through the engine: a Result with the status (the option of engines.plumbing)
    eng = make_engine("reference", nd_scenario(PAPER, X_CHAOS, t_end=2000.0), wall_clock_limit=1e-9)
    res = eng.simulate()
    assert res.status is Status.TIME_LIMIT and res.t_final < 2000.0 and "wall-clock" in res.message
