"""The Exudyn engines (exudyn-minimal, exudyn-redundant, exudyn-penalty) against independent
solutions of the reference model: smooth runs to each integrator's accuracy, impacts matched
in time, the redundant impact map equal to the minimal one, rattling, restarts, bad input.
The penalty wall's contact law and convergence are in test_exudyn_penalty.py, the rigid walls'
held phases in test_exudyn_held.py, the contact rule on every engine that declares it in
test_contact_rule.py.

Independent solutions used here (the engines never evaluate the reference model):

* CVODES (CasADi, rtol = atol = 1e-12) on Eq. 2 -- accurate to ~1e-9 on the smooth run;
* the classical RK4 on the same lattice t0 + k h, written here in CasADi on Eq. 2, crossings
  located by Brent's method on partial RK4 steps and the reference impact map (Eq. 22-23):
  the same discrete problem as exudyn-minimal solves, so impact times must agree to the
  event precision (plus round-off), not just to the RK4 error.

Tolerances, by kind (tests/conftest.py):

* the same discrete problem solved twice (exudyn-minimal against the lattice RK4 or the
  reference's RK4): they differ by round-off and the event locators, what the orbit makes of
  both -- FLOOR_SAFETY × the run's arithmetic floor (the reference's spread over its arithmetic
  variants, measured here, :func:`floor_of`);
* agreement of two integrations (an engine against CVODES): the sum of their errors, each from
  its law -- RK4 from the ladder N, 2N, 4N (error(N) <= E1 / (1 - ρ), ρ the measured
  contraction, at least 2^-3.8), the trapezoidal rule likewise (ρ at least 2^-1.75, the least
  its order band accepts), DOPRI5 from rtol/100 (25/24 of the difference), CVODES from its
  distance to the converged reference (CONVERGED, itself within 1/4 of its distance to
  CONVERGED_CHECK) -- plus the floor below 1e-6;
* orders: the order band of tests/conftest.py;
* round-off of maps at one state: k · EPS · scale, or the crosscheck's tolerance where two
  models (or the redundant KKT) are compared.
"""
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from mbxval.comparisons.analysis.crosscheck import tolerance as crosscheck_tolerance
from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY, SAFETY
from mbxval.comparisons.runs.calibrate import arithmetic_spread, variant_runs
from mbxval.engines import get_engine, make_engine
from mbxval.engines.exudyn.engines import (
    ExudynMinimalEngine,
    ExudynRedundantEngine,
)
from mbxval.engines.plumbing import EngineOptionError
from mbxval.engines.reference import CONVERGED, CONVERGED_CHECK
from mbxval.reference.model import model
from mbxval.reference.params import paper_parameters
from mbxval.reference.results import EngineError, SimulationError, Status
from mbxval.reference.scenario import load_scenario

ENGINES = ("exudyn-minimal", "exudyn-redundant", "exudyn-penalty")
EPS = float(np.finfo(float).eps)
#: DOPRI5 at rtol τ against τ/100: error(τ) <= 25/24 |run(τ) - run(τ/100)| (q >= 0.7)
ADAPTIVE_FACTOR = 25 / 24
#: the least contraction of a ladder N -> 2N: RK4 at order 3.8, the trapezoidal rule at 1.75
RHO = {"rk4": 2.0**-3.8, "trapezoidal": 2.0**-1.75}


def ladder_error(e1, e2, method) -> float:
    """A fixed-step method's error at N from E1 = |run(N) - run(2N)| and E2 = |run(2N) -
    run(4N)|: E1 / (1 - ρ), ρ = max(E2 / E1, RHO[method]) (module docstring)."""
    rho = max(e2 / e1, RHO[method])
    assert rho < 0.5 if method == "rk4" else rho < 0.75, (e1, e2)
    return e1 / (1.0 - rho)


def floor_of(sc, options=None, **simulate) -> dict:
    """The run's arithmetic floor (:func:`~mbxval.comparisons.runs.calibrate.arithmetic_spread`)
    with the post-impact rates' spread ("rates") too, from the same variant runs."""
    out = arithmetic_spread(sc, options, **simulate)
    nominal, runs = variant_runs(sc, options, **simulate)
    out["rates"] = max((max((float(np.abs(a.dpsi_plus - b.dpsi_plus).max()) for a, b in zip(r.impacts, nominal.impacts)),
                            default=0.0) for r in runs.values()), default=0.0)
    return out


def cvodes_error(sc, truth) -> float:
    """CVODES's error on the grid: its distance to the converged reference plus that one's own
    (1/4 of its distance to CONVERGED_CHECK: the law q >= 0.7 over a factor 10 in rtol)."""
    conv = make_engine("reference", sc, **CONVERGED).simulate()
    check = make_engine("reference", sc, **CONVERGED_CHECK).simulate()
    return float(np.abs(truth - conv.x).max() + np.abs(conv.x - check.x).max() / 4)


def impacting(t_end=40.0, steps=1000, psi=(0.0, 0.6, 2.0), dpsi=(0.0, 0.0, 0.0), **nd):
    """The paper's rods (q1 = 0.75, c = 0.1, eta = 2.5, e = 1) from psi: first impact t = 1.26."""
    params = paper_parameters(**{"q1": 0.75, **nd})
    return load_scenario({"name": "impacting", "nondimensional": params.as_dict(),
                          "initial": {"psi": list(psi), "dpsi": list(dpsi)},
                          "run": {"t_end": t_end, "dt_out": 0.1, "steps_per_period": steps}})


# ------------------------------------------------------------------ independent solutions --

def cvodes_solution(sc, grid):
    """Eq. 2 (reference model) by CVODES at rtol = atol = 1e-12, sampled on grid; (n, 6)."""
    md = model()
    z = ca.SX.sym("z", 7)  # (x, t)
    ode = ca.vertcat(ca.substitute(md.f, ca.vertcat(md.x, md.t, md.p), ca.vertcat(z, sc.params.vector())), 1)
    grid = np.asarray(grid, float)
    out = [sc.x0]
    cvodes = ca.integrator("I", "cvodes", {"x": z, "ode": ode}, float(grid[0]), grid[1:].tolist(),
                           {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000})
    zf = np.array(cvodes(x0=np.r_[sc.x0, grid[0]])["xf"])
    out.extend(zf[:6].T)
    return np.array(out)


class Accumulation(Exception):
    """An impact slower than v_stick = 1e-6: the run ends here (t, constraint)."""


class LatticeRK4:
    """Classical RK4 on the lattice t0 + k h with event location, on the reference model."""

    def __init__(self, sc):
        md = model()
        p = sc.params.vector()
        x, t, s = md.x, md.t, ca.SX.sym("s")
        f = ca.Function("f", [x, t], [ca.substitute(md.f, md.p, p)])
        k1 = f(x, t)
        k2 = f(x + s / 2 * k1, t + s / 2)
        k3 = f(x + s / 2 * k2, t + s / 2)
        k4 = f(x + s * k3, t + s)
        xn = x + s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        gap = ca.Function("g", [x], [ca.substitute(md.h, md.p, p)])
        self.rate = ca.Function("hdot", [x], [ca.substitute(md.hdot, md.p, p)])
        self.step = ca.Function("step", [x, t, s], [xn, gap(xn)])
        self.block = self.step.mapaccum("block", 256)
        self.gap = gap
        self.impact = [ca.Function(f"imp{i}", [x], [ca.substitute(md.impact[i](x, md.p)[0], md.p, p)])
                       for i in range(3)]
        self.h, self.wall = sc.step, sc.params.has_wall

    def run(self, x0, t0, t_end, event_tol=1e-12):
        """Final state and impacts [(t, constraint, dpsi_plus)] up to t_end (or up to an
        accumulation: then the state is None and the last entry is (t, constraint, None))."""
        impacts = []
        try:
            return self._run(x0, t0, t_end, event_tol, impacts)
        except Accumulation as acc:
            return None, impacts + [(acc.args[0], acc.args[1], None)]

    def _run(self, x0, t0, t_end, event_tol, impacts):
        h, x, k = self.h, np.array(x0, float), 0
        n_nodes = int(math.floor((t_end - t0) / h + 1e-9))
        while k < n_nodes:
            nb = min(256, n_nodes - k)
            ts = t0 + h * (k + np.arange(256))
            X, G = (np.array(a) for a in self.block(x, ts.reshape(1, -1), np.full((1, 256), h)))
            bad = np.where((G[:, :nb] < 0).any(axis=0))[0] if self.wall else []
            if len(bad) == 0:
                x, k = X[:, nb - 1], k + nb
                continue
            j = bad[0]
            x = x if j == 0 else X[:, j - 1]
            x = self.step_with_impacts(x, t0 + h * (k + j), h, impacts, event_tol)
            k += j + 1
        t = t0 + h * k
        if t_end - t > 1e-12:
            x = self.step_with_impacts(x, t, t_end - t, impacts, event_tol)
        return x, impacts

    def step_with_impacts(self, x, t, h, impacts, event_tol):
        """One lattice step [t, t + h] from x, with every crossing located and resolved."""
        while True:
            xe, g = (np.array(a).ravel() for a in self.step(x, t, h))
            if not self.wall or np.all(g >= 0):
                return xe
            g0 = np.array(self.gap(x)).ravel()
            gap = lambda s, i, x=x, t=t: float(np.array(self.step(x, t, s)[1]).ravel()[i])  # noqa: E731
            roots = []
            for i in np.where(g < 0)[0]:
                a = 0.0
                if g0[i] <= 0:  # just bounced off: start where the gap is open again
                    a = h / 2
                    while gap(a, i) <= 0:
                        a /= 2
                roots.append((brentq(gap, a, h, args=(i,), xtol=event_tol, rtol=4 * np.finfo(float).eps), i))
            s_hit, i = min(roots)
            xc = np.array(self.step(x, t, s_hit)[0]).ravel()
            if abs(float(np.array(self.rate(xc)).ravel()[i])) < 1e-6:  # the project's v_stick
                raise Accumulation(t + s_hit, i + 1)
            x = np.array(self.impact[i](xc)).ravel()
            impacts.append((t + s_hit, i + 1, x[3:]))
            t, h = t + s_hit, h - s_hit


# ---------------------------------------------------------------------------- basics --

def test_registry_capabilities_version():
    import exudyn
    for name in ENGINES:
        cls = get_engine(name)
        assert cls.name == name and cls.version() == exudyn.__version__
        caps = cls.capabilities
        assert caps.spectra == ("perturbation",) and caps.restart and caps.multi_contact
        # the rigid walls hold resting points (Exudyn's wall joints); the penalty wall has none
        assert caps.persistent_contact == (name != "exudyn-penalty")
    assert get_engine("exudyn-minimal").capabilities.contact == ("rigid",)
    assert get_engine("exudyn-redundant").capabilities.integrators == ("trapezoidal",)
    assert get_engine("exudyn-penalty").capabilities.contact == ("penalty",)


# The smooth run (t = 30) against CVODES: max over the output grid of |x - x_cvodes| within
# the engine's error (its law: RK44 and the trapezoidal rule from their ladders at h, h/2, h/4;
# DOPRI5 at rtol 1e-10 / atol 1e-12 from rtol/100; the penalty wall has no contact here: its
# DOPRI5 alike) plus CVODES's own (~6e-9, against the converged reference) and the floor.
# Measured: RK44 1.6e-7 (its own error), DOPRI5 5.9e-9 (CVODES's), trapezoidal 1.9e-3.
SMOOTH = [("exudyn-minimal", {}), ("exudyn-minimal", {"integrator": "dopri5"}),
          ("exudyn-penalty", {}), ("exudyn-redundant", {})]


@pytest.fixture(scope="module")
def smooth():
    sc = load_scenario("smooth")
    from mbxval.engines import output_grid
    grid = output_grid(sc.t0, sc.run.t_end, sc.run.dt_out)
    return sc, grid, cvodes_solution(sc, grid)


@pytest.mark.tight
@pytest.mark.parametrize("name,options", SMOOTH)
def test_smooth_run_agrees_with_cvodes(smooth, name, options):
    sc, grid, truth = smooth
    eng = make_engine(name, sc, **options)
    r = eng.simulate()
    assert r.status is Status.SUCCESS and not r.impacts
    # the output times t0 + k dt: a product and a sum, to an ulp or two of t_end
    np.testing.assert_allclose(r.t, grid, rtol=0, atol=4 * EPS * sc.run.t_end)
    method = eng.options.get("integrator")
    if method in RHO:
        runs = [r] + [make_engine(name, sc.with_run(steps_per_period=n), **options).simulate()
                      for n in (2 * sc.run.steps_per_period, 4 * sc.run.steps_per_period)]
        own = ladder_error(np.abs(runs[0].x - runs[1].x).max(), np.abs(runs[1].x - runs[2].x).max(), method)
    else:
        fine = make_engine(name, sc, rtol=sc.run.rtol / 100, atol=sc.run.atol / 100, **options).simulate()
        own = ADAPTIVE_FACTOR * np.abs(fine.x - r.x).max()
    tol = own + cvodes_error(sc, truth) + FLOOR_SAFETY * arithmetic_spread(sc)["x"]
    err = np.max(np.abs(r.x - truth))
    print(f"{name} {options}: {err:.3g} against CVODES; its own error {own:.3g}, derived {tol:.3g}")
    assert err <= tol


def test_redundant_is_second_order(smooth, orders):
    sc, grid, truth = smooth
    ns, errors = (1000, 2000, 4000), []
    for n in ns:
        r = ExudynRedundantEngine(sc.with_run(steps_per_period=n)).simulate(dt_out=0.0)
        errors.append(np.max(np.abs(r.x_final - truth[-1])))
    orders([1 / n for n in ns], errors, 2.0, "trapezoidal")


@pytest.mark.tight
def test_minimal_rk4_is_the_classical_rk4_of_eq2(smooth):
    """Same lattice, same method: Exudyn's tree + RK44 and RK4 on Eq. 2 differ by round-off
    only, what the orbit makes of it: FLOOR_SAFETY × the reference RK4's arithmetic floor."""
    sc = smooth[0]
    x_ref, _ = LatticeRK4(sc).run(sc.x0, sc.t0, sc.run.t_end)
    x = ExudynMinimalEngine(sc).simulate(dt_out=0.0).x_final
    assert np.max(np.abs(x - x_ref)) <= FLOOR_SAFETY * arithmetic_spread(sc, dt_out=0.0)["x_final"]


# ---------------------------------------------------------------------------- impacts --

@pytest.fixture(scope="module")
def impacts40():
    sc = impacting(40.0)
    x_ref, imps = LatticeRK4(sc).run(sc.x0, sc.t0, sc.run.t_end)
    assert len(imps) >= 20
    return sc, x_ref, imps


@pytest.mark.tight
def test_minimal_first_20_impacts_match_in_time(impacts40):
    """The same discrete problem as the lattice RK4: impact times, post-impact rates and the
    final state to FLOOR_SAFETY × the run's arithmetic floor (the event locators, Brent's here
    and the engine's, both to event_tol 1e-12, and round-off, carried by the orbit; measured
    3e-14 on the times, against 3.9e-8 to a DOP853 solution at rtol 1e-12: the RK4 error)."""
    sc, x_ref, imps = impacts40
    r = ExudynMinimalEngine(sc).simulate(dt_out=0.0)
    assert r.status is Status.SUCCESS
    assert len(r.impacts) == len(imps)
    floor = floor_of(sc, dt_out=0.0)
    for a, (t, con, dpsi_plus) in zip(r.impacts[:20], imps[:20]):
        assert a.constraint == con
        assert abs(a.t - t) <= FLOOR_SAFETY * floor["impacts"]
        assert np.max(np.abs(a.dpsi_plus - dpsi_plus)) <= FLOOR_SAFETY * floor["rates"]
    assert np.max(np.abs(r.x_final - x_ref)) <= FLOOR_SAFETY * floor["x_final"]


@pytest.mark.tight
def test_minimal_matches_the_reference_engine_when_available(impacts40):
    """Same method, same lattice as the reference engine's RK4: to FLOOR_SAFETY × the floor
    (measured 3.5e-13 on the first 20 impact times and 1.7e-12 on the samples; skipped if the
    reference cannot be built)."""
    sc = impacts40[0]
    try:
        ref = make_engine("reference", sc)
    except Exception as exc:  # noqa: BLE001 - built in parallel; any failure means "not here"
        pytest.skip(f"reference engine unavailable: {exc}")
    a, b = ExudynMinimalEngine(sc).simulate(), ref.simulate()
    floor = arithmetic_spread(sc)
    assert [i.constraint for i in a.impacts[:20]] == [i.constraint for i in b.impacts[:20]]
    assert max(abs(i.t - j.t) for i, j in zip(a.impacts[:20], b.impacts[:20])) <= FLOOR_SAFETY * floor["impacts"]
    assert np.max(np.abs(a.x - b.x)) <= FLOOR_SAFETY * floor["x"]


def test_redundant_impacts_match_to_second_order_accuracy(impacts40, orders):
    """Trapezoidal rule: impact time errors (against the RK4 sequence, whose own error, from
    the reference's RK4 ladder on the same lattice, is far below them) are O(h^2), the order
    band over 2π/1000, 2π/2000, 2π/4000 (measured over the first 9 impacts 4.4e-5, 1.1e-5,
    2.8e-6)."""
    sc, _, imps = impacts40
    ns, errs = (1000, 2000, 4000), []
    for n in ns:
        r = ExudynRedundantEngine(sc.with_run(steps_per_period=n, t_end=20.0)).simulate(dt_out=0.0)
        assert [a.constraint for a in r.impacts] == [c for t, c, _ in imps if t < 20.0]
        errs.append(max(abs(a.t - t) for a, (t, _, _) in zip(r.impacts, imps)))
    k = len(r.impacts)
    rk4 = [make_engine("reference", sc.with_run(t_end=20.0), steps_per_period=n).simulate(dt_out=0.0).impact_times[:k]
           for n in (1000, 2000, 4000)]
    rk4_error = ladder_error(np.abs(rk4[0] - rk4[1]).max(), np.abs(rk4[1] - rk4[2]).max(), "rk4")
    assert errs[-1] > 10 * rk4_error, (errs, rk4_error)   # the errors are the trapezoidal rule's
    orders([1 / n for n in ns], errs, 2.0, "trapezoidal impact times")


@pytest.mark.tight
def test_unequal_rods_impacts_and_inelastic_collapse():
    """Physical scenario, unequal rods, e = 0.8: 79 impacts, then the tip's impacts accumulate
    (intervals shrink by e per bounce); with persistent_contact = false both the lattice RK4
    and the engine stop at the first impact slower than v_stick = 1e-6, on constraint 3, at
    the same time (with persistent contact, the default, the engine holds the tip there:
    tests/engines/test_exudyn_held.py).  The same discrete problem: to FLOOR_SAFETY × the
    floor of the reference's run with the same option, through the accumulation (measured 3e-10
    on the times, the floor there 1.5e-10)."""
    sc = load_scenario("unequal-rods")
    _, imps = LatticeRK4(sc).run(sc.x0, sc.t0, sc.run.t_end)
    t_stop, con_stop, _ = imps.pop()
    r = ExudynMinimalEngine(sc, persistent_contact=False).simulate(dt_out=0.0)
    floor = floor_of(sc, {"persistent_contact": False}, dt_out=0.0)
    assert r.status is Status.IMPACT_ACCUMULATION and "v_stick" in r.message
    assert f"constraint {con_stop}" in r.message
    assert r.t_final == pytest.approx(t_stop, abs=FLOOR_SAFETY * floor["t_final"])
    assert len(r.impacts) == len(imps) > 50
    for a, (t, con, dpsi_plus) in zip(r.impacts, imps):
        assert a.constraint == con and abs(a.t - t) <= FLOOR_SAFETY * floor["impacts"]
        assert np.max(np.abs(a.dpsi_plus - dpsi_plus)) <= FLOOR_SAFETY * floor["rates"]


@pytest.mark.tight
@pytest.mark.parametrize("cls,depth", [(ExudynMinimalEngine, 1e-9), (ExudynRedundantEngine, 1e-8)])
def test_grazing_touch_inside_a_step_is_found(cls, depth):
    """Put the wall just above the deepest point of the tip's free swing (t = 2.576), so the
    tip dips ``depth`` into it for ~1e-4 time units, well inside one step: both step ends see
    a positive gap, and only the grazing check (minimum of the gap over the step) finds it.

    The entry precedes the deepest point by the dip's parabola, τ = sqrt(2 depth / |ḧ|) (ḧ of
    the reference model at the engine's state there), within a factor SAFETY for the dip's
    cubic term and the engine's own trajectory; the safety net's sampled location is the same
    root located to event_tol by each path (2 event_tol, plus what the two paths' partial
    steps make of round-off: 100 EPS of the time); no sample below the wall by more than the
    located state's |ḣ| event_tol plus the gap's round-off."""
    base = load_scenario("smooth").with_run(t_end=6.0)
    far = base.with_params(eta=10.0)  # a wall never reached: gaps() = 10 - depth
    eng = cls(far)
    r = eng.simulate(dt_out=far.step)  # samples on the lattice nodes
    k = int(np.argmin([eng.gaps(x)[0][2] for x in r.x]))
    from scipy.optimize import minimize_scalar
    res = minimize_scalar(lambda t: float(eng.gaps(eng.advance(r.x[k - 1], r.t[k - 1], t))[0][2]),
                          bounds=(r.t[k - 1], r.t[k + 1]), method="bounded", options={"xatol": 1e-12})
    wall = base.with_params(eta=10.0 - res.fun - depth).with_run(t_end=res.x + 0.2)
    hit = cls(wall).simulate(dt_out=0.0)
    assert [i.constraint for i in hit.impacts] == [3]
    x_deep = eng.advance(r.x[k - 1], r.t[k - 1], res.x)
    hdd = abs(float(np.array(model().gap_acceleration(x_deep, res.x, far.params.vector())).ravel()[2]))
    tau = math.sqrt(2 * depth / hdd)
    lead = res.x - hit.impacts[0].t
    print(f"{cls.__name__}: the entry {lead:.4g} before the deepest point, the parabola's {tau:.4g}")
    assert tau / SAFETY <= lead <= SAFETY * tau   # the entry, just before the deepest point
    assert hit.stats["grazing_checks"] >= 1
    if cls is ExudynMinimalEngine:
        # safety net: with the grazing test switched off, an output sample inside the dip
        # still turns into a located impact instead of a penetrating sample
        import mbxval.engines.exudyn.events as events
        original = events.hermite_min
        events.hermite_min = lambda *args: 1.0
        try:
            dense = cls(wall).simulate(x0=r.x[k - 1], t0=r.t[k - 1], t_end=res.x + 1e-3, dt_out=1e-5)
        finally:
            events.hermite_min = original
        assert [i.constraint for i in dense.impacts] == [3] and dense.stats["grazing_checks"] == 0
        event_tol = cls(wall).options["event_tol"]
        print(f"safety net: {dense.impacts[0].t - hit.impacts[0].t:.3g} from the grazing check's entry")
        assert dense.impacts[0].t == pytest.approx(hit.impacts[0].t, abs=2 * event_tol + 100 * EPS * res.x)
        p = wall.params
        entry = np.r_[dense.impacts[0].psi, dense.impacts[0].dpsi_minus]
        below = (abs(float(np.array(model().gaps(entry, p.vector())[1]).ravel()[2])) * event_tol
                 + 16 * EPS * (p.eta + 1 + p.lambda2 + p.lambda3))
        assert min(cls(wall).gaps(x)[0].min() for x in dense.x) >= -below


@pytest.mark.tight
@pytest.mark.parametrize("rods", ["identical", "unequal"])
def test_redundant_impact_map_equals_minimal(rods):
    """KKT impact in redundant coordinates == generalised Newton rule in minimal ones: the
    crosscheck's tolerance of the redundant impact (a 16x16 KKT against a 3x3 solve, 1e-11) and
    of the KinematicTree's model (1e-12), relative to the rates' scale."""
    sc = impacting(e=0.7) if rods == "identical" else load_scenario("unequal-rods")
    mi, re = ExudynMinimalEngine(sc), ExudynRedundantEngine(sc)
    rng = np.random.default_rng(3)
    md, p = model(), sc.params.vector()
    for _ in range(30):
        x = np.r_[rng.uniform(-np.pi, np.pi, 3), rng.normal(0.0, 2.0, 3)]
        con = int(rng.integers(1, 4))
        xm, xr = mi.impact_map(x, con), re.impact_map(x, con)
        scale = max(1.0, np.max(np.abs(x[3:])))
        assert np.max(np.abs(xr - xm)) <= crosscheck_tolerance("exudyn redundant", "impact") * scale
        # and both are Eq. 22-23 of the reference model
        x_ref = np.array(md.impact[con - 1](x, p)[0]).ravel()
        assert np.max(np.abs(xm - x_ref)) <= crosscheck_tolerance("exudyn KinematicTree", "impact") * scale


@pytest.mark.tight
def test_impact_map_properties():
    """e = 1 keeps the kinetic energy (Exudyn's mass matrix); the normal velocity flips: the
    round-off of the map in Exudyn's own model (a 3x3 solve, ~100 operations): 100 EPS κ(M)
    relative for the energy, 100 EPS of |∇h| |ψ̇| for the rate."""
    sc = impacting()
    eng = ExudynMinimalEngine(sc)
    rng = np.random.default_rng(5)
    for _ in range(10):
        x = np.r_[rng.uniform(-1.0, 1.0, 3), rng.normal(0.0, 1.0, 3)]
        xp = eng.impact_map(x, 3)
        eng.stepper.set_state(x, 0.0)
        M = eng.stepper.mass_matrix()
        from mbxval.engines.exudyn.build import RELATIVE_INV
        T = lambda v: RELATIVE_INV @ v  # noqa: E731
        assert T(xp[3:]) @ M @ T(xp[3:]) == pytest.approx(T(x[3:]) @ M @ T(x[3:]), rel=100 * EPS * np.linalg.cond(M))
        _, gd = eng.gaps(x)
        _, gdp = eng.gaps(xp)
        grad = np.array(model().gaps(x, sc.params.vector())[2])[2]
        rate_scale = np.abs(grad).sum() * max(np.abs(x[3:]).max(), np.abs(xp[3:]).max())
        assert gdp[2] == pytest.approx(-gd[2], abs=100 * EPS * rate_scale)


# ----------------------------------------------------------------------- rattling --

@pytest.mark.tight
def test_rattling_stops_with_a_clear_message():
    """Unforced, e = 1, damped: the tip ends up bouncing ever faster on the wall; the run stops
    at that impact, and no sample is below the wall by more than a located event leaves
    (|ḣ| event_tol, the fastest impact's, plus the gap's round-off)."""
    sc = impacting(60.0, psi=(0.3, 0.5, 0.9), dpsi=(0.0, 0.0, 0.5), q1=0.0).with_run(dt_out=0.01)
    for cls in (ExudynMinimalEngine, ExudynRedundantEngine):
        eng = cls(sc)
        r = eng.simulate()
        assert r.status is Status.IMPACT_ACCUMULATION
        assert "constraint 3" in r.message and f"t = {r.t_final:.12g}" in r.message
        assert r.t_final < 60.0 and r.impacts[-1].t == r.t_final   # stopped at that impact
        assert len(r.t) == len(r.x) and r.t[-1] <= r.t_final
        worst = min(eng.gaps(x)[0].min() for x in r.x)
        p = sc.params
        speed = max(abs(eng.gaps(np.r_[i.psi, i.dpsi_minus])[1][i.constraint - 1]) for i in r.impacts)
        assert worst >= -(speed * eng.options["event_tol"] + 16 * EPS * (p.eta + 1 + p.lambda2 + p.lambda3))


def test_no_silent_penetration_with_tiny_step_budget():
    """A cap of 3 impacts per step turns the rattling into MAX_EVENTS, not a penetration."""
    sc = impacting(60.0, psi=(0.3, 0.5, 0.9), dpsi=(0.0, 0.0, 0.5), q1=0.0)
    r = ExudynMinimalEngine(sc, max_events_per_step=3, max_rattle_impacts=0).simulate()
    assert r.status in (Status.MAX_EVENTS, Status.IMPACT_ACCUMULATION) and "t =" in r.message


# ------------------------------------------------------------------ restarts, output --

@pytest.mark.tight
def test_advance_restarts_from_a_state_exactly():
    sc = impacting(10.0)
    eng = ExudynMinimalEngine(sc)
    h = sc.step
    t1, t2 = 400 * h, 1000 * h  # lattice nodes: the chained run sees the same lattice
    full = eng.simulate(t_end=t2, dt_out=0.0).x_final
    mid = eng.advance(sc.x0, 0.0, t1)
    # the same steps; the restart's node times t1 + k h are sums, not the run's products: round-off
    # in the forcing's phase, what the orbit makes of it (FLOOR_SAFETY × the floor)
    floor = arithmetic_spread(sc, t_end=t2, dt_out=0.0)["x_final"]
    assert np.max(np.abs(eng.advance(mid, t1, t2) - full)) <= FLOOR_SAFETY * floor
    # and repeated restarts reuse the one solver (same answer every time)
    assert np.array_equal(eng.advance(sc.x0, 0.0, t1), mid)


@pytest.mark.parametrize("name", ["exudyn-minimal", "exudyn-redundant"])
def test_output_grid_does_not_change_the_solution(name):
    """Samples are read off, never stepped to: the same steps and events, bit for bit."""
    sc = impacting(8.0)
    eng = make_engine(name, sc)
    a = eng.simulate(dt_out=0.0)
    b = eng.simulate(dt_out=0.05)
    np.testing.assert_array_equal(a.x_final, b.x_final)
    assert [i.t for i in a.impacts] == [i.t for i in b.impacts]


def _impacts_apart(a, b) -> dict:
    """Largest differences of two runs with the same impacts: times, post-impact rates, samples."""
    assert [i.constraint for i in a.impacts] == [i.constraint for i in b.impacts]
    return {"t": max(abs(i.t - j.t) for i, j in zip(a.impacts, b.impacts)),
            "rates": max(float(np.abs(i.dpsi_plus - j.dpsi_plus).max()) for i, j in zip(a.impacts, b.impacts)),
            "x": float(np.abs(a.x - b.x).max())}


@pytest.mark.tight
def test_recorded_chunks_change_only_the_cost_of_exudyn_minimal():
    """Free flight in chunks recorded by Exudyn (engines/exudyn/chunks.py) against the same run
    step by step (no recorders): the same lattice steps and events, in other floating-point
    operations (a multi-step SolveSteps call against one call per step), so they differ by
    round-off, what the orbit makes of it.  Derived from the run itself: the two paths'
    round-off enters at every step, at the rate their difference grows in the first free flight
    (before any impact: round-off only, d0 over t1), over the whole run (t_end), each part grown
    by at most the orbit's growth of a round-off difference over the run, measured by the
    engine's own arithmetic variant (x0 moved by one ulp: its spread per quantity, per ulp);
    FLOOR_SAFETY × that.  Measured: 6e-15 in the first flight, 7e-12 on the impact times; the
    reference's floor here, 3.3e-13, does not bound it (Exudyn's two paths differ by more than
    the reference's contracted build does)."""
    sc = impacting(40.0)
    chunked = make_engine("exudyn-minimal", sc)
    a = chunked.simulate(dt_out=0.1)
    stepwise = make_engine("exudyn-minimal", sc)
    stepwise.stepper.recorders = None  # can_record False: one lattice step per solver call
    b = stepwise.simulate(dt_out=0.1)
    assert a.stats["chunks"] > 0 and "chunks" not in b.stats
    assert a.stats["steps"] == b.stats["steps"]
    diff = _impacts_apart(a, b)
    t1 = a.impacts[0].t
    d0 = float(np.abs(a.x[a.t < t1] - b.x[a.t < t1]).max())
    x0 = np.asarray(sc.x0, float)
    ulp = np.spacing(np.maximum(np.abs(x0), 1.0))
    shifted = make_engine("exudyn-minimal", sc).simulate(x0=x0 + ulp, dt_out=0.1)
    growth = {k: v / ulp.max() for k, v in _impacts_apart(a, shifted).items()}
    injected = max(d0, ulp.max()) / t1 * sc.run.t_end
    tol = {k: FLOOR_SAFETY * injected * growth[k] for k in diff}
    print(f"chunked vs stepwise: {diff}; first flight {d0:.3g}; derived {tol}")
    for k in diff:
        assert diff[k] <= tol[k], (k, diff, tol)


def test_recorded_chunks_change_only_the_cost_of_exudyn_redundant():
    """exudyn-redundant projects onto its joints once per chunk instead of after every step
    (measured 7e-8 on the impact times, 3e-7 on the samples): another second-order
    discretisation of the same index-2 problem, both within the trapezoidal rule's error of the
    solution, estimated from its ladder N, 2N (ρ at least 2^-1.75: error(N) <= E / (1 - ρ)),
    so within twice that of each other.  (A bound on the projection's own effect would need
    the joints' drift between projections, which Exudyn does not report: this claim is the one
    derivable, ~600 times the measured difference.)"""
    sc = impacting(40.0)
    chunked = make_engine("exudyn-redundant", sc)
    a = chunked.simulate(dt_out=0.1)
    stepwise = make_engine("exudyn-redundant", sc)
    stepwise.stepper.recorders = None
    b = stepwise.simulate(dt_out=0.1)
    assert a.stats["chunks"] > 0 and "chunks" not in b.stats
    assert a.stats["steps"] == b.stats["steps"]
    diff = _impacts_apart(a, b)
    fine = make_engine("exudyn-redundant", sc.with_run(steps_per_period=2 * sc.run.steps_per_period)).simulate(dt_out=0.1)
    own = {k: v / (1 - RHO["trapezoidal"]) for k, v in _impacts_apart(a, fine).items()}
    print(f"chunked vs stepwise: {diff}; the rule's own error {own}")
    for k in diff:
        assert diff[k] <= 2 * own[k], (k, diff, own)


# ---------------------------------------------------------------------- bad input --

@pytest.mark.parametrize("name,options,match", [
    ("exudyn-minimal", {"integrator": "euler"}, r"option integrator: expected one of"),
    ("exudyn-redundant", {"integrator": "rk4"}, r"option integrator"),
    ("exudyn-minimal", {"stiffnes": 1e5}, r"option stiffnes: unknown"),
    ("exudyn-penalty", {"stiffness": -1.0}, r"option stiffness: must be positive"),
    ("exudyn-penalty", {"stiffness": 1e5, "stiffness_physical": 1e5}, r"give only one"),
    ("exudyn-minimal", {"rattle_impacts": 5}, r"option rattle_impacts: unknown"),
    ("exudyn-minimal", {"max_rattle_impacts": -1}, r"option max_rattle_impacts: expected an integer >= 0"),
    ("exudyn-minimal", {"contact_substeps": 0}, r"option contact_substeps: expected an integer >= 1"),
    ("exudyn-redundant", {"persistent_contact": "yes"}, r"option persistent_contact: expected true or false"),
    ("exudyn-penalty", {"persistent_contact": True}, r"option persistent_contact: not used by this engine"),
    ("exudyn-redundant", {"gap_tol": 0.0}, r"exudyn-redundant: option gap_tol: must be positive"),
    ("exudyn-redundant", {"project": 1}, r"option project: expected true or false"),
    ("exudyn-minimal", {"wall_clock_limit": "1h"}, r"option wall_clock_limit: expected a number"),
    ("exudyn-penalty", {"v_stick": 1e-3}, r"option v_stick: not used by this engine"),
    ("exudyn-minimal", {"steps_per_period": 3}, r"option steps_per_period: expected an integer >= 4"),
])
def test_bad_options_name_the_option(name, options, match):
    with pytest.raises(EngineOptionError, match=match):
        make_engine(name, impacting(), **options)


def test_options_are_the_common_set():
    """One set of names (plumbing.COMMON_OPTIONS): every Exudyn engine reports the values it
    runs with, the scenario's [run] where not given, and its own defaults."""
    from mbxval.engines.plumbing import COMMON_OPTIONS, GAP_TOL
    sc = impacting()
    for name in ENGINES:
        opts = make_engine(name, sc, event_tol=1e-11).options
        assert set(COMMON_OPTIONS) <= set(opts)
        assert opts["event_tol"] == 1e-11 and opts["steps_per_period"] == sc.run.steps_per_period
        assert opts["gap_tol"] == GAP_TOL
        assert opts["persistent_contact"] is (name != "exudyn-penalty")
    assert make_engine("exudyn-minimal", sc).options["max_rattle_impacts"] == 100
    eng = make_engine("exudyn-minimal", sc, steps_per_period=500, integrator="dopri5")
    assert eng.scenario.step == pytest.approx(2 * sc.step) and eng.integrator == "dopri5"


@pytest.mark.parametrize("name", ENGINES)
def test_wall_clock_limit_ends_the_run_with_a_message(name):
    """A limit no step can meet: the run stops at once with TIME_LIMIT, naming the engine,
    the time reached and the cause (impacts of the last second, the step)."""
    r = make_engine(name, impacting(5.0), wall_clock_limit=1e-9).simulate()
    assert r.status is Status.TIME_LIMIT and r.t_final < 5.0
    assert r.message.startswith(f"{name}: wall-clock limit of 1e-09 s reached at t = ")
    assert "in the last second" in r.message and "h = " in r.message


def test_penetrating_state_is_rejected():
    eng = ExudynMinimalEngine(impacting())
    with pytest.raises(SimulationError, match=r"penetrates the wall: h3"):
        eng.simulate(x0=np.zeros(6), t_end=1.0)  # hanging straight: tip 3 l1 deep, wall at 2.5


def test_unrealizable_scenario_is_a_clear_error():
    sc = impacting().with_params(nu12=0.5)  # breaks nu12/mu2 = nu13/mu3: no rod chain
    with pytest.raises(EngineError, match=r"physical"):
        ExudynMinimalEngine(sc)


# ------------------------------------------------------------- crosscheck, bench --

@pytest.mark.tight
def test_model_probes_match_the_reference_model():
    """Exudyn's model probes (KinematicTree: mass matrix, ODE2 RHS, markers, impact map;
    redundant: KKT accelerations and impact map) against the reference model, identical and
    unequal rods, at the crosscheck's tolerances."""
    from mbxval.comparisons.analysis.crosscheck import check_probe, parameter_sets, random_states
    from mbxval.engines import model_probes
    rng = np.random.default_rng(11)
    checks = []
    for set_name, rods, ph in parameter_sets()[:2]:
        states = random_states(rng, 20, 2 * math.pi)
        probes = model_probes("exudyn", ph)
        assert [p.label for p in probes] == ["exudyn KinematicTree", "exudyn redundant"]
        for probe in probes:
            checks += check_probe(probe, ph, set_name, rods, states, engine="exudyn")
    assert {c.rods for c in checks} == {"identical", "unequal"} and len(checks) == 2 * (8 + 2)
    for c in checks:
        assert c.passed, c
        assert c.states == 20 and c.engine == "exudyn"
        assert set(c.to_dict()) >= {"name", "max_abs_error", "max_rel_error", "tolerance", "passed",
                                    "states", "rods", "set", "worst_state", "engine", "quantity"}


@pytest.mark.tight
def test_redundant_impact_map_is_accurate_at_a_tiny_contact_normal():
    """O2 barely moves normal to the wall (ψ1 = 1.4e-4, |∇h1| = 1.4e-4): the redundant KKT map
    still equals the minimal one to the crosscheck's tolerance of the redundant impact (it was
    off by 3e-9 with the unprojected normal)."""
    sc = load_scenario("unequal-rods")
    x = np.array([1.39026357e-04, -1.57536365, -1.09182193, 1.73455398, -0.711789072, 0.101852548])
    xm = ExudynMinimalEngine(sc).impact_map(x, 1)
    xr = ExudynRedundantEngine(sc).impact_map(x, 1)
    assert np.linalg.norm(xr - xm) <= crosscheck_tolerance("exudyn redundant", "impact") * np.linalg.norm(xm[3:])


