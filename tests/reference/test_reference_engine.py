"""The reference engine: integrators, events, impacts, persistent contact, statuses, options.

Its agreement with the independent oracle (scipy DOP853) is tested in test_oracle.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import RK45, simpson

from mbxval.engines import make_engine
from mbxval.engines.plumbing import EngineOptionError
from mbxval.reference import SimulationError, Status, model, paper_parameters
from mbxval.reference.driver.flow import Flow, IntegratorOptions
from mbxval.reference.scenario import scenario_from_params

NOWALL = paper_parameters(0.75, eta=math.inf)
PAPER = paper_parameters(0.75)
X_CHAOS = [0.0, 0.5, 1.7, 0.0, 0.0, 0.0]        # impacts a few times per period
X_RATTLE = [0.3, 0.5, 0.9, 0.0, 0.0, 0.5]
X_SMOOTH = [0.2, 0.5, 1.0, 0.0, 0.0, 0.0]


def nd_scenario(params, x0, **run):
    return scenario_from_params(params, x0, run={"t_end": 10.0, "dt_out": 0.1, **run}, name="test")


def gaps(params, x):
    h, hd, _ = model().gaps(x, params.vector())
    return np.asarray(h).ravel(), np.asarray(hd).ravel()


def energy(params, x, t):
    E, fp, dp = model().energy(x, t, params.vector())
    return float(E), float(fp), float(dp)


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


def test_rk4_converges_with_order_4():
    orders, errs = _orders(lambda N: IntegratorOptions(steps_per_period=N), (200, 400, 800))
    assert np.all((orders > 3.8) & (orders < 4.2)), (orders, errs)


def test_dopri5_fixed_steps_converge_with_order_5():
    # a tolerance that accepts every step and hmax = h0 make the adaptive code a fixed-step one
    def opts(N):
        h = 2 * math.pi / N
        return IntegratorOptions(integrator="dopri5", rtol=1e10, atol=1e10, h0=h, hmax=h)
    orders, errs = _orders(opts, (200, 400, 800))
    assert np.all((orders > 4.7) & (orders < 5.3)), (orders, errs)


def test_dopri5_tolerance_proportionality():
    T = 4 * math.pi
    ref = Flow(NOWALL, X_CHAOS, 0.0, options=IntegratorOptions(integrator="dopri5", rtol=1e-15,
                                                                atol=1e-17))
    ref.advance(T)
    err = {}
    for rtol in (1e-6, 1e-8, 1e-10):
        f = Flow(NOWALL, X_CHAOS, 0.0, options=IntegratorOptions(integrator="dopri5", rtol=rtol,
                                                                  atol=rtol * 1e-2))
        f.advance(T)
        err[rtol] = np.abs(f.x - ref.x).max()
        assert err[rtol] < 1e3 * rtol
    # global error ~ rtol^q with q >= 0.7 (what test_oracle.py's tolerances assume)
    assert err[1e-6] / err[1e-8] > 100**0.7 and err[1e-8] / err[1e-10] > 100**0.7, err


def test_dopri5_tableau_matches_scipy():
    from mbxval.reference.driver import compiled
    tab = compiled.dopri_tableau()
    A, B, C, E = tab["A"], tab["B"], tab["C"], tab["E"]
    np.testing.assert_allclose(A[:6, :5], RK45.A, rtol=0, atol=1e-15)
    assert not np.any(np.triu(A))                  # explicit
    np.testing.assert_allclose(B[:6], RK45.B, rtol=0, atol=1e-15)
    np.testing.assert_allclose(C[:6], RK45.C, rtol=0, atol=1e-15)
    np.testing.assert_allclose(E, RK45.E, rtol=0, atol=1e-15)
    np.testing.assert_allclose(A[6], B, atol=0)  # FSAL


# ----------------------------------------------------------------- events --

def test_impacts_lie_on_the_wall_and_separate():
    flow = Flow(PAPER, X_CHAOS, 0.0)
    span = flow.advance(100.0)
    assert span.status.ok and len(span.impacts) > 50
    for imp in span.impacts:
        x_minus = np.concatenate([imp.psi, imp.dpsi_minus])
        x_plus = np.concatenate([imp.psi, imp.dpsi_plus])
        h, hd_minus = gaps(PAPER, x_minus)
        _, hd_plus = gaps(PAPER, x_plus)
        i = imp.constraint - 1
        assert abs(h[i]) <= 1e-11 * max(1.0, abs(hd_minus[i]))   # located on the gap
        assert hd_minus[i] < 0 and hd_plus[i] == pytest.approx(-hd_minus[i], rel=1e-10)  # Eq. 22, e = 1
    # never fired twice: consecutive impacts on one constraint are separated in time
    for a, b in zip(span.impacts, span.impacts[1:]):
        if a.constraint == b.constraint:
            assert b.t - a.t > 1e-6
    assert flow.stats["min_gap"] > -1e-10


def test_impact_times_are_precise():
    def times(**kw):
        f = Flow(PAPER, X_CHAOS, 0.0, options=IntegratorOptions(**kw))
        return np.array([i.t for i in f.advance(15.0).impacts])
    base = times(event_tol=1e-12)
    loose = times(event_tol=1e-6)
    assert len(base) == len(loose) >= 5
    assert np.abs(base - loose).max() < 2e-6          # located to event_tol
    assert np.abs(base - loose).max() > 0            # and the tolerance matters
    fine = times(steps_per_period=2000)               # RK4 error O(h^4): times move by ~1e-9
    assert np.abs(base - fine).max() < 1e-7
    tight = Flow(PAPER, X_CHAOS, 0.0, options=IntegratorOptions(integrator="dopri5", rtol=1e-13,
                                                                 atol=1e-15))
    exact = np.array([i.t for i in tight.advance(15.0).impacts])
    assert np.abs(base - exact).max() < 1e-7


def _own_max_depth(opts, t_end=6.0):
    """Largest depth of the tip on the integrator's own trajectory (no wall), and its time."""
    g = np.linspace(0.0, t_end, 60001)
    x = Flow(NOWALL, X_SMOOTH, 0.0, options=opts).advance(t_end, t_out=g).x
    depth = np.cos(x[:, 0]) + np.cos(x[:, 1]) + np.cos(x[:, 2])
    k = int(np.argmax(depth))
    return depth[k], g[k]


@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_grazing_dip_inside_a_step_is_found_once(integrator):
    # RK4 step 0.157 (DOPRI5 steps up to 0.39): a penetration of 1e-7 lasts ~1e-3, so both
    # ends of the step stay outside; the wall is put 1e-7 above / below the deepest point
    # of the integrator's own wall-free trajectory (identical up to the first touch)
    opts = IntegratorOptions(integrator=integrator, steps_per_period=40, rtol=1e-10, atol=1e-12)
    dmax, tmax = _own_max_depth(opts)
    for offset, expected in ((-1e-7, 1), (+1e-7, 0)):
        p = PAPER.replace(eta=dmax + offset)
        flow = Flow(p, X_SMOOTH, 0.0, options=opts)
        span = flow.advance(tmax + 0.5)
        assert len(span.impacts) == expected, (integrator, offset, [i.t for i in span.impacts])
        if expected:
            assert span.impacts[0].constraint == 3
            assert abs(span.impacts[0].t - tmax) < 2e-3
            assert flow.stats["min_gap"] > -1e-10


def test_initial_penetration_is_a_clear_error():
    with pytest.raises(SimulationError, match=r"penetrates the wall: h3 = .* < 0"):
        Flow(PAPER, [0.0, 0.0, 0.0, 0, 0, 0], 0.0)
    eng = make_engine("reference", nd_scenario(PAPER, X_CHAOS))
    with pytest.raises(SimulationError, match="h3"):
        eng.simulate(x0=[0.0, 0.1, 0.1, 0, 0, 0])


# ----------------------------------------------------------------- energy --

def test_energy_conserved_across_thousands_of_elastic_impacts():
    p = paper_parameters(0.0, c=0.0, e=1.0)           # no damping, no forcing, e = 1
    grid = np.linspace(0.0, 5000.0, 51)
    flow = Flow(p, [0.5, -0.5, 1.0, 0, 0, 0], 0.0)
    span = flow.advance(5000.0, t_out=grid)
    assert span.status.ok and len(span.impacts) > 2000
    E, _ = energies(p, span.x, span.t)
    assert np.ptp(E) < 1e-7, np.ptp(E)
    for imp in span.impacts[:200]:                    # Eq. 22-23 keep the kinetic energy
        e_minus = energy(p, np.concatenate([imp.psi, imp.dpsi_minus]), imp.t)[0]
        e_plus = energy(p, np.concatenate([imp.psi, imp.dpsi_plus]), imp.t)[0]
        assert e_plus == pytest.approx(e_minus, abs=1e-13)


def energies(params, xs, ts):
    """(E, forcing power - damping power) at many states: xs (n, 6), ts (n,)."""
    fn = model().energy.map(len(ts))
    E, fp, dp = fn(np.asarray(xs).T, np.asarray(ts)[None, :], params.vector())
    return np.asarray(E).ravel(), np.asarray(fp - dp).ravel()


def test_energy_balance_with_damping_and_forcing():
    """E(t) - E(0) = integral of (forcing power - damping power), piecewise between impacts."""
    p = PAPER  # e = 1, c = 0.1, q1 = 0.75
    dt = 0.005
    grid = np.arange(0.0, 40.0 + dt / 2, dt)
    flow = Flow(p, X_CHAOS, 0.0, options=IntegratorOptions(steps_per_period=2000))
    span = flow.advance(40.0, t_out=grid)
    assert len(span.impacts) >= 10
    E, power = energies(p, span.x, span.t)
    imp_t = np.array([i.t for i in span.impacts])
    _, p_minus = energies(p, [np.r_[i.psi, i.dpsi_minus] for i in span.impacts], imp_t)
    _, p_plus = energies(p, [np.r_[i.psi, i.dpsi_plus] for i in span.impacts], imp_t)
    # pieces between impacts: samples strictly inside plus the one-sided end values
    bounds = np.r_[0.0, imp_t, grid[-1]]
    start_p = np.r_[power[0], p_plus]
    end_p = np.r_[p_minus, power[-1]]
    work = 0.0
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        inside = (grid > a) & (grid < b)
        ts = np.r_[a, grid[inside], b]
        ps = np.r_[start_p[k], power[inside], end_p[k]]
        work += simpson(ps, x=ts) if len(ts) > 2 else np.trapezoid(ps, ts)
    assert E[-1] - E[0] == pytest.approx(work, abs=2e-7)
    assert abs(E[-1] - E[0]) > 1e-2  # the balance is not trivially zero


# --------------------------------------------------------------- rattling --

def test_rattling_case_terminates_without_penetration():
    """The issue's case (q1 = 0.75, e = 1, t = 60): ends quickly; no gap below -1e-10."""
    sc = nd_scenario(PAPER, X_RATTLE, t_end=60.0, dt_out=0.01)
    for integrator in ("rk4", "dopri5"):
        res = make_engine("reference", sc, integrator=integrator).simulate()
        assert res.status.ok or res.status in (Status.MAX_EVENTS, Status.IMPACT_ACCUMULATION)
        assert res.status.ok or "constraint 3" in res.message
        h = PAPER.eta - np.cumsum(np.cos(res.x[:, :3]), axis=1)
        assert h.min() >= -1e-10 and res.stats["min_gap"] >= -1e-10
        assert res.t_final == 60.0 or res.contacts or not res.status.ok


def test_unforced_rattling_rests_on_the_wall_or_stops_clearly():
    """q1 = 0: dampers drain the tip resting near the wall (impacts accumulate)."""
    p = paper_parameters(0.0)
    # the rattling rule catches it: one persistent contact phase, no penetration
    f = Flow(p, X_RATTLE, 0.0, options=IntegratorOptions(v_stick=1e-3))
    span = f.advance(30.0, t_out=np.linspace(0, 30, 301))
    assert span.status.ok and f.contact == 3 and f.open_contact().t_start < 20.0
    h = p.eta - np.cumsum(np.cos(span.x[:, :3]), axis=1)
    assert h.min() > -1e-10
    assert abs(h[-1, 2]) < 1e-12                       # held on the wall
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
    x1 = eng.advance(np.array(X_CHAOS), 0.0, 5.0)
    res = eng.simulate(t_end=5.0)
    np.testing.assert_allclose(x1, res.x_final, atol=1e-12)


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
    from mbxval.reference.driver import compiled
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

    from mbxval.reference.driver import compiled
    src = compiled.generate_source()
    src = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    defined = re.findall(r"^(?!static)(?:CASADI_SYMBOL_EXPORT\s+)?(?:const\s+)?[A-Za-z_]\w*[\s\*]+"
                         r"([A-Za-z_]\w*)\s*\([^;]*?\)\s*\{", src, flags=re.M)
    assert "mbx_integrate" in defined and "mbx_rhs" in defined
    # CasADi's helpers are renamed by a macro to mbx_gen_*
    assert "#define CASADI_PREFIX(ID) mbx_gen_ ## ID" in src
    renamed = {n for n in defined if f"#define {n} CASADI_PREFIX(" in src}
    assert all(name.startswith("mbx_") for name in set(defined) - renamed), sorted(set(defined))


def test_driver_sincos_is_accurate_to_an_ulp():
    from mbxval.reference.driver.compiled import sincos3
    rng = np.random.default_rng(5)
    xs = np.concatenate([rng.uniform(-10, 10, 3000), rng.uniform(-1e5, 1e5, 600),
                         np.arange(-40, 41) * np.pi / 4, [1e7, -3e8, 0.0, -0.0, 1e-300]])
    xs = xs[: len(xs) // 3 * 3].reshape(-1, 3)
    worst = 0.0
    for x in xs:
        sc = sincos3(x)
        ref = np.r_[np.sin(x), np.cos(x)]
        worst = max(worst, np.abs(sc - ref).max())
    assert worst <= 4.5e-16, worst  # about 2 ulp of values up to 1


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


@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_plastic_impacts_rest_at_once_and_releases_are_clean(plastic_runs, integrator):
    """e = 0: every impact leaves the tip at rest -> contact at once; every release is clean.

    Before the fix: zero-rate "impacts" (|hdot| ~ 1e-16) after releases, and MAX_EVENTS at
    the release t = 18.4447 (DOPRI5) / 21.559 (RK4)."""
    _, runs = plastic_runs
    res = runs[integrator]
    assert res.status is Status.SUCCESS, res.message
    assert res.t_final == 22.0
    assert len(res.impacts) == len(res.contacts) == 6
    assert any(abs(c.t_end - 18.44476450) < 1e-6 for c in res.contacts)
    for imp, phase in zip(res.impacts, res.contacts):
        hd_minus, hd_plus = normal_rates(PLASTIC, imp)
        assert hd_minus < -1e-3              # a real impact, no round-off record
        assert abs(hd_plus) < 1e-12          # Eq. 22 with e = 0
        assert phase.constraint == imp.constraint == 3
        assert phase.t_start == imp.t        # the plastic impact itself starts the contact
    ends = [c.t_end for c in res.contacts if c.t_end < res.t_final]
    assert all(min([i.t - te for i in res.impacts if i.t >= te] or [1.0]) > 0.5
               for te in ends)  # no re-impact after a release
    # no sinking: held on the wall from the impact on, never below it
    lam = np.array([1.0, PLASTIC.lambda2, PLASTIC.lambda3])
    h = PLASTIC.eta - np.cumsum(lam * np.cos(res.x[:, :3]), axis=1)   # Eq. 36
    assert h.min() > -1e-12 and res.stats["min_gap"] > -1e-12


def test_plastic_contact_phases_match_pinocchio(plastic_runs):
    sc, runs = plastic_runs
    ref = runs["rk4"]
    pin = make_engine("pinocchio", sc).simulate()
    assert pin.status is Status.SUCCESS
    assert len(pin.contacts) == len(ref.contacts)
    for a, b in zip(ref.contacts, pin.contacts):
        assert a.constraint == b.constraint
        assert a.t_start == pytest.approx(b.t_start, abs=1e-7)
        assert a.t_end == pytest.approx(b.t_end, abs=1e-7)
    # one record per impact in both engines: the plastic impact itself starts the contact
    assert len(pin.impacts) == len(ref.impacts)
    np.testing.assert_allclose(ref.impact_times, pin.impact_times, rtol=0, atol=1e-7)
    assert np.abs(ref.x - pin.x).max() < 1e-6


def test_elastic_rattle_stops_quickly_with_a_clear_message():
    """e = 1, q1 = 0: the tip's rates decay like 1/n (no finite accumulation point), so the
    default v_stick = 1e-6 would take ~1e6 impacts; the run of shrinking impacts stops it."""
    p = paper_parameters(0.0)
    f = Flow(p, X_RATTLE, 0.0)
    span = f.advance(40.0)
    assert span.status is Status.IMPACT_ACCUMULATION
    assert "constraint 3" in span.message and "t = 19.6" in span.message
    assert "20000 consecutive impacts" in span.message and "v_stick" in span.message
    assert len(span.impacts) == 20000 and f.stats["min_gap"] > -1e-10
    rates = [-normal_rates(p, i)[0] for i in span.impacts[-50:]]
    assert np.all(np.diff(rates) < 0) and rates[-1] > 1e-6
    # the guard is a run length: with it off, or a larger v_stick, the rattling rule decides
    g = Flow(p, X_RATTLE, 0.0, options=IntegratorOptions(v_stick=1e-3, max_rattle_impacts=0))
    assert g.advance(14.0).status.ok and g.contact == 3 and g.impacts_total == 1229
    with pytest.raises(ValueError, match="max_rattle_impacts"):
        IntegratorOptions(max_rattle_impacts=-1)


def test_rattle_with_larger_v_stick_matches_pinocchio():
    sc = nd_scenario(paper_parameters(0.0), X_RATTLE, t_end=14.0, dt_out=0.5)
    ref = make_engine("reference", sc, v_stick=1e-3).simulate()
    pin = make_engine("pinocchio", sc, v_stick=1e-3).simulate()
    assert ref.status.ok and pin.status.ok
    assert len(ref.impacts) == len(pin.impacts) == 1229
    assert [c.constraint for c in ref.contacts] == [c.constraint for c in pin.contacts] == [3]
    assert ref.contacts[0].t_start == pytest.approx(pin.contacts[0].t_start, abs=1e-4)


# ------------------------------------------------------- return codes, pauses, wall clock --

def test_return_codes_are_generated_from_the_status_enum():
    """One definition of every number: the C enum is generated from Status and DriverCode."""
    import re
    from pathlib import Path

    from mbxval.reference.driver import compiled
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
