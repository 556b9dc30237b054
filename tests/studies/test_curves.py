"""Two-parameter curves of codimension-one points (``mbxval curves``) on the reference engine.

The expected values come from elsewhere than the curve solver: the one-parameter
continuation's located folds and Neimark-Sacker points (bisection along a pseudo-arclength
branch, :mod:`~mbxval.comparisons.studies.continuation.located`) at two values of the second
parameter, and a grazing known without any wall: an impact-free orbit does not depend on the
wall distance η, so at each q1 the η at which it grazes is the largest depth of its points
below the pivot, max_t max_i Σ_{j<=i} λ_j cos ψ_j(t) (Eq. 36 with h_i = 0), computed here on
the wall-free orbit (η = inf) by maximising over time.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.optimize

from mbxval.comparisons import studies
from mbxval.comparisons.cli import main
from mbxval.comparisons.studies.continuation.curve_records import codim2_tests, critical_indices
from mbxval.engines.reference.flow import Flow, IntegratorOptions
from mbxval.reference import load_scenario

#: the precision in p1 of every curve point (its tol, the default) and of the one-parameter
#: location (locate_tol, set to the same); the issue's requirement, which both must meet
TOL, REQUIRED = studies.CurveSettings().tol, 1e-7
#: the p2 step of the smooth curves: the independently located point sits on the curve's grid
STEP = 1e-4


def _curve(name, kind, param2, lo2, hi2, *, transient):
    sc = load_scenario(name)
    s = studies.CurveSettings(step=STEP, max_points=1, transient=transient, max_period=1,
                              max_curves=1)
    res = studies.curves(sc, kind=kind, param="q1", lo=0.7880, hi=0.7885, param2=param2,
                         lo2=lo2, hi2=hi2, at=0.7883, settings=s)
    (curve,) = res.curves
    return sc, curve


def _located(sc, kind, *, transient):
    """The one-parameter continuation's ``kind`` point nearest 0.7883 at the scenario's
    parameters, located to TOL."""
    seed = studies.scenario_seed(sc, transient=transient, max_period=1)
    res = studies.continuation(sc, lo=0.7880, hi=0.7885, seeds=[seed],
                               settings=studies.ContinuationSettings(locate_tol=TOL,
                                                                     max_period=1))
    found = [b for br in res.branches for b in br.bifurcations if b.kind == kind]
    return min(found, key=lambda b: abs(b.value - 0.7883))


@pytest.mark.parametrize("name,kind,transient", [
    ("paper-q07885-table1-6d", "fold", 0),          # started on the orbit
    ("paper-q07885-blue", "neimark-sacker", 300),
])
def test_curve_passes_through_the_one_parameter_points_at_two_omega1(name, kind, transient):
    sc, curve = _curve(name, kind, "omega1", 1.0 - STEP, 1.0 + STEP, transient=transient)
    assert [p.p2 for p in curve.points] == [1.0 - STEP, 1.0, 1.0 + STEP]
    assert all(p.residual < studies.OrbitSettings().newton_tol for p in curve.points)
    # at the scenario's ω1 the curve starts from the located point: both are within TOL of
    # the true point (the bisection's bracket; the extended system's last Newton step), so
    # 2 TOL < REQUIRED bounds their difference
    assert curve.start["precision"] <= TOL
    assert abs(curve.p1_at(1.0) - curve.start["value"]) <= 2 * TOL < REQUIRED
    # at ω1 + STEP, located independently by the one-parameter continuation there
    other = _located(sc.with_params(omega1=1.0 + STEP), kind, transient=transient)
    assert other.precision <= TOL
    print(f"{kind}: curve - located at omega1 {1 + STEP}: {curve.p1_at(1.0 + STEP) - other.value:.2g}")
    assert abs(curve.p1_at(1.0 + STEP) - other.value) <= 2 * TOL < REQUIRED
    # the point really is the kind's: the critical multiplier(s) on the circle, to the
    # condition's first-order change over TOL in q1 (|dg/dq1| < 1e3 here: far below 1)
    for p in curve.points:
        crit = np.asarray(p.critical)
        target = 1.0 if kind == "fold" else None
        err = abs(crit[0] - target) if target is not None else abs(abs(crit[0]) - 1.0)
        assert err < 1e3 * TOL


def test_neimark_sacker_curve_meets_the_1_3_resonance_where_the_pair_is_at_a_third_turn():
    # blue's pair turns at 0.391 turns (arg μ / 2π) at ω1 = 1 and slower forcing lowers it:
    # the curve crosses 1/3 near ω1 = 0.96, where the regula falsi in ω1 locates it
    sc = load_scenario("paper-q07885-blue")
    s = studies.CurveSettings(step=5e-3, max_points=10, max_period=1, max_curves=1)
    (curve,) = studies.curves(sc, kind="neimark-sacker", lo=0.7880, hi=0.7885, param2="omega1",
                              lo2=0.955, hi2=1.0, at=0.7883, bounds=(0.75, 0.80),
                              settings=s).curves
    (r13,) = [c for c in curve.codim2 if c.kind == "1:3 resonance"]
    q1, w = r13.point
    assert r13.precision <= s.codim2_tol
    # independently: the one-parameter continuation at that ω1 (seeded from the nearest curve
    # orbit) locates a Neimark-Sacker point at the curve's q1 -- within the resonance's
    # precision, the two locations' TOL and the change of q1 along the curve over it -- whose
    # pair is at a third of a turn, to the angle's change over the same distances: along the
    # curve (|dθ/dω1| · precision) and along the branch (|dθ/dq1| · TOL)
    near = min(curve.points, key=lambda p: abs(p.p2 - w))
    seed = studies.BranchSeed(label="curve orbit", value=near.p1, state=near.state, period=1)
    res = studies.continuation(sc.with_params(omega1=w), lo=q1 - 3e-4, hi=q1 + 3e-4, seeds=[seed],
                               settings=studies.ContinuationSettings(max_period=1, locate_tol=TOL))
    (branch,) = res.branches
    (ns,) = [f for f in branch.bifurcations if f.kind == "neimark-sacker"]

    def turns(mu):
        return abs(np.angle(complex(mu))) / (2 * math.pi)
    pts = sorted(curve.points, key=lambda p: abs(p.p2 - w))[:2]
    dtheta_dw = abs(turns(pts[0].critical[0]) - turns(pts[1].critical[0])) / abs(pts[0].p2 - pts[1].p2)
    dq1_dw = abs(pts[0].p1 - pts[1].p1) / abs(pts[0].p2 - pts[1].p2)
    bp = sorted(branch.points, key=lambda p: abs(p.value - ns.value))[:2]
    upper = [max(p.multipliers, key=lambda m: (complex(m).imag > 0, -abs(abs(m) - 1))) for p in bp]
    dtheta_dq1 = abs(turns(upper[0]) - turns(upper[1])) / abs(bp[0].value - bp[1].value)
    assert abs(ns.value - q1) <= dq1_dw * r13.precision + 2 * TOL
    assert abs(turns(ns.critical) - 1 / 3) <= dtheta_dw * r13.precision + dtheta_dq1 * TOL


# ---------------------------------------------------------- a known grazing ----

def _depth(params, x0, samples=2000):
    """max_t max_i Σ_{j<=i} λ_j cos ψ_j(t) over one period of the orbit through x0, on the
    wall-free model: the densest sample, then a bounded maximisation in t around it (the
    depth is smooth there: quadratic, so xatol 1e-10 leaves ~1e-20)."""
    free = params.replace(eta=math.inf)
    opts = IntegratorOptions(integrator="dopri5", rtol=1e-12, atol=1e-13)
    lam = np.array([1.0, free.lambda2, free.lambda3])
    T = 2 * math.pi / free.omega1
    grid = np.linspace(0.0, T, samples + 1)
    span = Flow(free, x0, 0.0, options=opts).advance(T, t_out=grid)
    depths = np.cumsum(lam * np.cos(np.asarray(span.x)[:, :3]), axis=1)
    j = int(np.argmax(depths.max(axis=1)))
    i = int(np.argmax(depths[j]))

    def minus(t):
        f = Flow(free, x0, 0.0, options=opts)
        f.advance(t)
        return -float(np.cumsum(lam * np.cos(f.x[:3]))[i])

    opt = scipy.optimize.minimize_scalar(minus, bounds=(grid[max(j - 1, 0)], grid[min(j + 1, samples)]),
                                         method="bounded", options={"xatol": 1e-10})
    return -opt.fun


def test_grazing_curve_of_an_impact_free_orbit_is_its_wall_free_depth():
    # the impact-free orbit at q1 = 0.75 comes within 3.5e-5 of a wall at η = 2.1867; the
    # one-parameter continuation does not locate that grazing (the period map misses the
    # shallow penetrations just past it, so its branch ends at a failed corrector), so the
    # curve starts from that orbit, the grazing lying below q1 = 0.75 (the depth falls with q1)
    sc = load_scenario("paper-q0750-green").with_params(eta=2.1867)
    orbit = studies.newton_orbit(sc.params, studies.scenario_seed(sc, transient=0).state)
    spp = 1000
    settings = studies.CurveSettings(orbit=studies.OrbitSettings(samples_per_period=spp),
                                     step=1e-4, max_points=1)
    m = studies.orbit_measures(sc.params, orbit.x, 1, settings.orbit)
    assert orbit.converged and m.impacts == 0 and 0 < m.gap_margin < 1e-4
    start = studies.LocatedBifurcation(
        kind="grazing", value=0.7499, bracket=(0.75, 0.7499), precision=1e-4, s=0.0,
        state=tuple(orbit.x), multipliers=(), critical=None,
        sides=({"value": 0.75, "impacts_per_period": 0.0, "gap_margin": m.gap_margin,
                "min_impact_speed": None}, {"value": 0.7499, "impacts_per_period": None}))
    res = studies.curves(sc, kind="grazing", param="q1", lo=0.7495, hi=0.7505, param2="eta",
                         lo2=2.1866, hi2=2.1868, starts=[start], settings=settings)
    (curve,) = res.curves
    assert len(curve.points) == 3 and all(p.impacts_per_period == 0 for p in curve.points)
    dt = 2 * math.pi / spp
    for p in curve.points:
        depth = _depth(sc.params.replace(q1=p.p1), np.asarray(p.state))
        h = 1e-5
        slope = (_depth(sc.params.replace(q1=p.p1 + h), np.asarray(p.state))
                 - _depth(sc.params.replace(q1=p.p1 - h), np.asarray(p.state))) / (2 * h)
        # the curve's η - depth(q1) in q1 units.  Bound: the secant's last step (TOL) plus
        # the gap margin's error over |slope|: the margin is the minimum of the cubic Hermite
        # interpolant of h (values and rates at samples dt = T / spp apart), off by at most
        # dt^4 / 384 max|h|, with max|h| measured on the wall-free orbit (fourth
        # differences of its depth, doubled for their own error)
        dq1 = (p.p2 - depth) / slope
        bound = TOL + dt ** 4 / 384 * 2 * _fourth_derivative_max(sc.params.replace(q1=p.p1),
                                                                   p.state) / abs(slope)
        print(f"grazing at eta {p.p2:.5f}: q1 {p.p1:.10f}, curve - wall-free {dq1:.2g} "
              f"(bound {bound:.2g})")
        assert abs(dq1) <= bound < REQUIRED


def _fourth_derivative_max(params, x0, samples=4000):
    """max over one period of |d⁴h_i/dt⁴| (every depth Σ_{j<=i} λ_j cos ψ_j), by fourth
    differences of the wall-free orbit sampled at T / samples."""
    free = params.replace(eta=math.inf)
    lam = np.array([1.0, free.lambda2, free.lambda3])
    T = 2 * math.pi / free.omega1
    grid = np.linspace(0.0, T, samples + 1)
    opts = IntegratorOptions(integrator="dopri5", rtol=1e-12, atol=1e-13)
    span = Flow(free, np.asarray(x0), 0.0, options=opts).advance(T, t_out=grid)
    depths = np.cumsum(lam * np.cos(np.asarray(span.x)[:, :3]), axis=1)
    return float(np.abs(np.diff(depths, n=4, axis=0)).max() / (T / samples) ** 4)


# ----------------------------------------------------- the codim-2 tests ----

def test_codim2_tests_change_sign_at_the_strong_resonances_and_collisions():
    def ns(theta, r=1.0, others=(0.5, 0.3, 0.2, 0.1)):
        return np.array([r * np.exp(1j * theta), r * np.exp(-1j * theta), *others], complex)
    for ang, name in ((2 * math.pi / 3, "1:3 resonance"), (math.pi / 2, "1:4 resonance")):
        a, b = ns(ang - 0.01), ns(ang + 0.01)
        ta = codim2_tests("neimark-sacker", a, critical_indices("neimark-sacker", a))
        tb = codim2_tests("neimark-sacker", b, critical_indices("neimark-sacker", b))
        assert (ta[name] > 0) != (tb[name] > 0)
    # the pair turning real at +1: the discriminant changes sign, the tracked pair stays put
    a = ns(0.01)
    b = np.array([1.02, 0.98, 0.5, 0.3, 0.2, 0.1], complex)
    ia = critical_indices("neimark-sacker", a)
    ib = critical_indices("neimark-sacker", b, previous=tuple(a[i] for i in ia))
    assert sorted(ib) == [0, 1]
    assert codim2_tests("neimark-sacker", a, ia)["pair turns real"] < 0 < codim2_tests(
        "neimark-sacker", b, ib)["pair turns real"]
    # on a fold curve, a second multiplier through +1 (1:1) and one through -1 (fold-flip)
    f1 = np.array([1.0, 0.99, 0.5, 0.3, 0.2, -0.98], complex)
    f2 = np.array([1.0, 1.01, 0.5, 0.3, 0.2, -1.02], complex)
    t1 = codim2_tests("fold", f1, critical_indices("fold", f1))
    t2 = codim2_tests("fold", f2, critical_indices("fold", f2))
    assert (t1["1:1 resonance"] > 0) != (t2["1:1 resonance"] > 0)
    assert (t1["fold-flip"] > 0) != (t2["fold-flip"] > 0)


def test_cusp_end_extrapolates_the_normal_form_cusp():
    # the cusp's normal form x³ + β2 x + β1 = 0: its fold curve (β1, β2) = (2u³, -3u²), the
    # quadratic coefficient 3u; in parameters (p1, p2) = (β1 + 0.5 β2, β2 + 0.1 β1) + (0.78, 1)
    # the curve approaches the cusp (0.78, 1) from u = 0.3 down to 0.1, and the next step fails
    from mbxval.comparisons.studies.continuation.curve_ends import cusp_end
    from mbxval.comparisons.studies.continuation.curve_solve import Solution

    def point(u):
        b1, b2 = 2 * u ** 3, -3 * u ** 2
        return Solution(x=np.zeros(6), p1=0.78 + b1 + 0.5 * b2, p2=1.0 + b2 + 0.1 * b1,
                        mu=np.ones(6), crit=[0], residual=0.0, iterations=1, impacts=4,
                        measures=None, quadratic=3 * u)
    pts = [point(u) for u in (0.3, 0.2, 0.1)]
    c = cusp_end(pts, failed_p2=pts[-1].p2 + 0.5 * (pts[-1].p2 - pts[-2].p2))
    assert c is not None and c.kind == "cusp"
    # the fit c0 + c2 a² + c3 a³ is exact on the normal form (to round-off, 1e-12 here), and
    # its stated precision, the change from the a²-linear estimate, is not smaller than that
    err = max(abs(c.point[0] - 0.78), abs(c.point[1] - 1.0))
    assert err <= 1e-12 <= c.precision


# ------------------------------------------------------------------ CLI ----

@pytest.mark.parametrize("extra,flag", [
    (["--param2", "omega", "--range2", "0.9:1.1"], "--param2: unknown parameter 'omega'"),
    (["--param2", "q1", "--range2", "0.7:0.8"], "--param2"),
    (["--param2", "eta", "--range2", "2.6:2.7"], "--range2"),
    (["--param2", "e", "--range2", "0.99:1.01"], "--range2"),
    (["--param2", "eta", "--range2", "2.7:2.4"], "--range2"),
    (["--param2", "eta", "--range2", "2.4:2.6", "--max-points", "100000"], "--max-points"),
    (["--param2", "eta", "--range2", "2.4:2.6", "--time-budget", "1e9"], "--time-budget"),
    (["--param2", "eta", "--range2", "2.4:2.6", "--tol", "1e-300"], "--tol"),
])
def test_bad_input_is_exit_2_in_one_line_naming_the_flag(extra, flag, capsys):
    argv = ["curves", "paper-q07885-blue", "--kind", "neimark-sacker", "--range", "0.788:0.7885"]
    assert main(argv + extra) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err


def test_json_has_the_curves_format(capsys):
    argv = ["curves", "paper-q07885-blue", "--kind", "neimark-sacker", "--range", "0.7880:0.7885",
            "--param2", "omega1", "--range2", f"{1 - STEP}:{1 + STEP}", "--step", str(STEP),
            "--max-points", "1", "--max-period", "1", "--max-curves", "1", "--at", "0.7883",
            "--json"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    (c,) = d["curves"]
    assert c["kind"] == "neimark-sacker" and c["params"] == ["q1", "omega1"]
    assert len(c["points"]) == 3 and all(len(p) == 2 for p in c["points"])
    assert isinstance(c["codim2"], list)
    assert all({"kind", "point"} <= set(x) for x in c["codim2"])
