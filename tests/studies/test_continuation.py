"""Continuation of the periodic orbits (``mbxval continuation``) on the real reference engine.

The expected values come from elsewhere than the code under test: the
monodromy of the impact-free orbit from CasADi's CVODES (an independent
integrator, :func:`~mbxval.comparisons.analysis.table1.floquet_exponents`)
and from the reference flow's own variational equations; Newton's order from
how its residual scales; a fold, a Neimark-Sacker point and a period-5 window
from short bifurcation sweeps (brute force, time integration only) that must
bracket them; a grazing from the impacts of the period map on either side of
the located value.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.linalg

from mbxval.comparisons import studies
from mbxval.comparisons.analysis.table1 import floquet_exponents
from mbxval.comparisons.cli import main
from mbxval.engines.reference.flow import Flow, IntegratorOptions
from mbxval.reference import load_scenario

#: the continuation's parameter precision (its locate_tol, the default), and the issue's
#: requirement "located to 1e-7", which that precision must meet
TOL, REQUIRED = studies.ContinuationSettings().locate_tol, 1e-7
EPS = float(np.finfo(float).eps)
#: the shooting's stopping rule: the period map's residual below this
NEWTON_TOL = studies.OrbitSettings().newton_tol


def _quiet(**kw) -> studies.SweepOptions:
    return studies.SweepOptions(workers=1, store=None, progress=False, **kw)


def _seed(name, q1=None, transient=0):
    sc = load_scenario(name)
    sc = sc if q1 is None else sc.with_params(q1=q1)
    return studies.scenario_seed(sc, transient=transient)


@pytest.fixture(scope="module")
def fig4c():
    """Fig. 4c's range: the 2-impact orbit, the 4-impact orbit of Table 1 col. 6d, blue."""
    sc = load_scenario("paper-q07885-green")
    seeds = [_seed("paper-q07885-red", transient=300), _seed("paper-q07885-table1-6d"),
             _seed("paper-q07885-blue", transient=300)]
    return studies.continuation(sc, lo=0.7880, hi=0.7885, seeds=seeds,
                                settings=studies.ContinuationSettings(locate_tol=TOL))


def _branch(res, label):
    return next(b for b in res.branches if b.seed.label == label)


# ------------------------------------------------------- the green orbit ----

def _condition_numbers(M):
    """Eigenvalues of M and their condition numbers 1 / |y^H x| (unit left/right vectors)."""
    w, vl, vr = scipy.linalg.eig(M, left=True, right=True)
    kappa = 1.0 / np.abs(np.sum(np.conj(vl) * vr, axis=0))
    return w, kappa


@pytest.mark.tight
def test_green_orbit_multipliers_equal_the_variational_flow_and_cvodes():
    sc = load_scenario("paper-q0750-green")
    res = studies.continuation(sc, lo=0.7499, hi=0.7501, seeds=[_seed("paper-q0750-green")],
                               settings=studies.ContinuationSettings(step=5e-5))
    (branch,) = res.branches
    assert not branch.bifurcations and all(p.impacts_per_period == 0 for p in branch.points)
    p = min(branch.points, key=lambda p: abs(p.value - 0.75))
    params = sc.params.replace(q1=p.value)
    # the reference flow's variational equations, integrated directly at the branch point
    flow = Flow(params, np.asarray(p.state), 0.0, variational=True,
                options=IntegratorOptions(integrator="dopri5", rtol=1e-12, atol=1e-13))
    flow.advance(flow.period)
    # on the orbit: the same period map as the shooting's (DOPRI5 at its rtol), whose residual
    # met the Newton tolerance
    assert np.abs(flow.x - np.asarray(p.state)).max() <= NEWTON_TOL
    mu_flow = np.sort_complex(np.linalg.eigvals(flow.phi))
    mu_branch = np.sort_complex(np.asarray(p.multipliers))
    # the same monodromy: its eigenvalues to their round-off, 64 EPS ‖M‖ times their condition
    w, kappa = _condition_numbers(flow.phi)
    assert np.abs(mu_flow - mu_branch).max() <= 64 * EPS * np.linalg.norm(flow.phi, 2) * kappa.max()
    # CVODES (CasADi) at tolerance 1e-12: monodromy entries O(1) with errors of at most
    # 1e-12 per step over ~1e3 steps for each integrator, ||dM||_2 <= 6 * 2e-9; first-order
    # eigenvalue perturbation |d mu_i| <= kappa_i ||dM||
    lam, *_ = floquet_exponents(params, np.asarray(p.state))
    order = np.argsort(-np.abs(w))
    mod_cvodes = np.exp(lam * flow.period)        # descending, like |w[order]|
    assert np.all(np.abs(np.abs(w[order]) - mod_cvodes) <= kappa[order] * 6 * 2e-9)
    assert p.stable and p.gap_margin > 0.3     # never near the wall


def test_newton_shooting_converges_quadratically(orders):
    sc = load_scenario("paper-q07885-blue")
    f = Flow(sc.params, sc.x0, 0.0)
    f.advance(300 * f.period)
    orbit = studies.newton_orbit(sc.params, f.x)
    assert orbit.converged and orbit.residuals[-1] < NEWTON_TOL
    direction = np.random.default_rng(7).normal(size=6)
    direction /= np.linalg.norm(direction)
    r0, r1 = [], []
    for eps in (1e-3, 1e-4, 1e-5):
        sh = studies.newton_orbit(sc.params, orbit.x + eps * direction,
                                  settings=studies.OrbitSettings(newton_max=1))
        r0.append(sh.residuals[0])
        r1.append(sh.residuals[1])
    # quadratic: the first Newton residual scales like the square of the initial one (the
    # order band of r1 against r0, theory 2)
    orders(r0, r1, 2.0, "Newton's residuals")


# ------------------------------------------------------------------ fold ----

@pytest.mark.tight
def test_fold_of_the_table1_6d_orbit_located_and_bracketed_by_a_sweep(fig4c):
    b = _branch(fig4c, "paper-q07885-table1-6d")
    folds = [f for f in b.bifurcations if f.kind == "fold"]
    assert len(folds) == 1
    fold = folds[0]
    assert fold.precision <= TOL < REQUIRED
    # the branch turns there: no orbit of the branch below the fold, a stable and an unstable one above
    assert min(p.value for p in b.points) >= fold.value - REQUIRED
    assert {sd["stable"] for sd in fold.sides} == {True, False}
    # a real multiplier at +1 (a square-root fold): μ - 1 ∝ sqrt(q - q_fold), so at the located
    # value, TOL from the fold, within C sqrt(TOL), C the largest |μ - 1| / sqrt(q - q_fold)
    # of the branch's points nearest the fold (SAFETY × that: the derivation's rule)
    from mbxval.comparisons.analysis.derivation import SAFETY
    crit = lambda pt: min(abs(m - 1.0) for m in pt.multipliers)  # noqa: E731
    near = sorted((pt for pt in b.points if abs(pt.value - fold.value) > TOL), key=lambda pt: abs(pt.value - fold.value))[:4]
    C = max(crit(pt) / math.sqrt(abs(pt.value - fold.value)) for pt in near)
    print(f"fold: |μ - 1| = {abs(fold.critical - 1.0):.3g}, bound {SAFETY * C * math.sqrt(TOL):.3g}")
    assert abs(fold.critical - 1.0) <= SAFETY * C * math.sqrt(TOL)
    # the brute-force sweep (time integration, each point from the previous state) must see
    # the orbit go between the neighbours that bracket the fold, once each point runs longer
    # than the slow passage past the fold (~60 periods 8e-6 below it; with the default 50
    # transient periods the ghost of the orbit still looks periodic there).  Past the fold
    # the state falls onto the blue orbit, as periodic as the lost one: only the jump of the
    # section tells them apart, so the jump tolerance is half the distance of the two orbits
    blue = _branch(fig4c, "paper-q07885-blue")
    gap = studies.cycle_distance(np.array([b.points[-1].state]), np.array([blue.points[-1].state]))
    assert b.points[-1].value == blue.points[-1].value == 0.7885
    settings = studies.BifurcationSettings(
        transient=200, first_transient=200, classify=studies.ClassifySettings(jump_tol=gap / 2))
    sweep = studies.bifurcation(load_scenario("paper-q07885-table1-6d"), lo=0.78826,
                                hi=0.78834, points=5, directions=("down",), run=_quiet(),
                                settings=settings)
    tr = [t for t in sweep.transitions if t.from_.startswith("period-1")][0]
    assert tr.jump and min(tr.between) <= fold.value <= max(tr.between)


# -------------------------------------------------------- neimark-sacker ----

@pytest.mark.tight
def test_neimark_sacker_of_the_blue_orbit_located_and_bracketed_by_a_sweep(fig4c):
    b = _branch(fig4c, "paper-q07885-blue")
    (ns,) = [f for f in b.bifurcations if f.kind == "neimark-sacker"]
    assert ns.precision <= TOL < REQUIRED
    # |μ| crosses 1 transversally: at the located value, TOL from the crossing, within
    # TOL × max d|μ|/dq of the branch's neighbouring points (SAFETY × that)
    from mbxval.comparisons.analysis.derivation import SAFETY
    near = sorted(b.points, key=lambda pt: abs(pt.value - ns.value))[:4]
    slope = max(abs(max(abs(m) for m in pt.multipliers) - 1.0) / abs(pt.value - ns.value) for pt in near)
    print(f"NS: ||μ| - 1| = {abs(abs(ns.critical) - 1.0):.3g}, bound {SAFETY * slope * TOL:.3g}")
    assert abs(abs(ns.critical) - 1.0) <= SAFETY * slope * TOL and abs(ns.critical.imag) > 0.1
    above = [p for p in b.points if p.value > ns.value + REQUIRED]
    below = [p for p in b.points if p.value < ns.value - REQUIRED]
    assert all(p.stable for p in above) and not any(p.stable for p in below)
    # the pair leaves the unit circle with its conjugate; the other multipliers stay inside
    assert sum(abs(m) > 1.0 for m in below[0].multipliers) == 2
    sweep = studies.bifurcation(load_scenario("paper-q07885-blue"), lo=0.7881, hi=0.7885,
                                points=5, directions=("down",), run=_quiet())
    (tr,) = [t for t in sweep.transitions if t.from_.startswith("period-1")]
    assert min(tr.between) <= ns.value <= max(tr.between)


# --------------------------------------------------------------- grazing ----

@pytest.mark.tight
def test_grazing_changes_the_impact_count_exactly_at_the_located_value():
    sc = load_scenario("paper-q07885-green")
    res = studies.continuation(sc, lo=0.7648, hi=0.7885, seeds=[_seed("paper-q07885-red",
                                                                      transient=300)],
                               directions=("down",),
                               settings=studies.ContinuationSettings(step=2e-3, locate_tol=TOL))
    (b,) = res.branches
    (g,) = [f for f in b.bifurcations if f.kind == "grazing"]
    assert g.precision <= TOL < REQUIRED and b.ends[0]["reason"].startswith("grazing")
    assert all(p.impacts_per_period == 2 for p in b.points)
    # just above: a 2-impact orbit whose tip misses the wall by the margin, vanishing linearly
    settings = studies.OrbitSettings()
    orbit = {}
    for d in (REQUIRED, 2 * REQUIRED):
        params = sc.params.replace(q1=g.value + d)
        sh = studies.newton_orbit(params, np.asarray(g.state))
        assert sh.converged and sh.impacts == 2
        orbit[d] = (sh.x, studies.orbit_measures(params, sh.x, 1, settings))
    m1, m2 = orbit[REQUIRED][1].gap_margin, orbit[2 * REQUIRED][1].gap_margin
    assert 0.0 < m1 < m2
    assert orbit[REQUIRED][1].gap_margin_constraint == 3         # the tip, O4
    zero = g.value + REQUIRED - m1 * REQUIRED / (m2 - m1)
    # the margins' zero, extrapolated linearly, is the located grazing: to its precision TOL
    # plus the extrapolation's error, which the margins' departure from linearity measures
    # (|m2 - 2 m1| against their slope, over the step)
    nonlinear = abs(m2 - 2 * m1) / (m2 - m1) * REQUIRED
    print(f"grazing: zero {zero - g.value:.3g} from the located value, bound {TOL + nonlinear:.3g}")
    assert abs(zero - g.value) <= TOL + nonlinear
    # just below: the same state hits the wall with the tip twice more per period
    below = studies.period_map(sc.params.replace(q1=g.value - REQUIRED), orbit[REQUIRED][0],
                               variational=False)
    assert len(below.impacts) > 2
    assert {i.constraint for i in below.impacts} == {3}


# ----------------------------------------------------------------- JSON ----

def test_json_shape(capsys):
    code = main(["continuation", "paper-q07885-table1-6d", "--range", "0.7883:0.7885",
                 "--transient", "0", "--step", "2e-5", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    (branch,) = out["branches"]
    assert {"seed", "points", "bifurcations"} <= set(branch)
    for p in branch["points"]:
        assert {"value", "multipliers_abs", "stable", "impacts_per_period",
                "gap_margin"} <= set(p)
        assert len(p["multipliers_abs"]) == 6 and p["impacts_per_period"] == 4
        assert p["stable"] == (max(p["multipliers_abs"]) < 1.0)
    kinds = [b["kind"] for b in branch["bifurcations"]]
    assert kinds == ["fold"] and set(kinds) <= set(studies.KINDS)
    fold = branch["bifurcations"][0]
    assert {"kind", "value", "multipliers"} <= set(fold) and len(fold["multipliers"]) == 6
    assert 0.7883 < fold["value"] < 0.7885


def test_bad_flags_name_the_flag(capsys):
    assert main(["continuation", "paper-q07885-green", "--range", "0.79:0.78"]) == 2
    assert "--range" in capsys.readouterr().err
    assert main(["continuation", "paper-q07885-green", "--range", "0.78:0.79",
                 "--param", "q9"]) == 2
    assert "--param" in capsys.readouterr().err
    assert main(["continuation", "paper-q07885-green", "--range", "0.78:0.79",
                 "--step", "-1"]) == 2
    assert "--step" in capsys.readouterr().err


# ----------------------------------------------------- the transitions ----

def test_transition_table_rows_name_the_located_values(fig4c):
    rows = {r["transition"]: r for r in studies.transition_table(fig4c)}
    red = rows["red branch (periodic, impacts) vanishes"]
    fold = next(f for f in _branch(fig4c, "paper-q07885-table1-6d").bifurcations
                if f.kind == "fold")
    assert red["kind"] == "fold" and red["continuation"] == fold.value
    assert red["paper"] == 0.788106
    blue = rows["blue branch: periodic -> quasi-periodic"]
    assert blue["kind"] == "neimark-sacker"
    # the sweep's value lies above the NS point, on its stable side: slow convergence
    assert blue["sweep"] > blue["continuation"]
    assert blue["cause_sweep"].startswith("slow convergence near a Neimark-Sacker point")


# ----------------------------------------------------------- slow: window ----

@pytest.mark.slow
def test_period5_window_fold_grazing_and_period_doubling_switch():
    """The periodic domain of Section 5 (0.7700 down to 0.7659): a period-5 orbit born in a fold
    and ending in a grazing, with a period doubling on its unstable part (switched to period 10)."""
    sc = load_scenario("paper-q07885-blue")
    seed = studies.scenario_seed(sc.with_params(q1=0.768), transient=2000)
    assert seed.period == 5
    res = studies.continuation(sc, lo=0.7655, hi=0.7702, seeds=[seed],
                               settings=studies.ContinuationSettings(step=2e-4, max_period=10,
                                                                     max_points=30,
                                                                     locate_tol=TOL))
    b5 = next(b for b in res.branches if b.period == 5)
    kinds = {f.kind: f for f in b5.bifurcations}
    assert {"fold", "grazing", "period-doubling"} <= set(kinds)
    for f in b5.bifurcations:
        assert f.precision <= TOL < REQUIRED
    # brute force from the seed both ways (spacing 5e-4): the orbit is lost between the
    # neighbours that bracket the grazing (down) and the fold (up)
    for lo, hi, d, what in ((0.7655, 0.768, "down", "grazing"), (0.768, 0.7705, "up", "fold")):
        sweep = studies.bifurcation(sc.with_params(q1=0.768), lo=lo, hi=hi, points=6,
                                    seeds=[seed.state], directions=(d,), run=_quiet())
        ends = [t for t in sweep.transitions if t.from_.startswith("period-5")]
        assert ends and min(ends[0].between) <= kinds[what].value <= max(ends[0].between)
    b10 = [b for b in res.branches if b.period == 10]
    assert b10 and b10[0].seed.origin == "period-doubling"
    start = min(b10[0].points, key=lambda p: abs(p.value - kinds["period-doubling"].value))
    assert abs(start.value - kinds["period-doubling"].value) <= 2e-4   # within the continuation's step
