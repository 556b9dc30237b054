"""The dynamics study (``mbxval dynamics``): a transition located through the perturbation tangent
against the variational one, a compliant wall's transition against its stiffness, the CLI.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from cli_runner import run_cli

from mbxval.comparisons import studies
from mbxval.comparisons.analysis.derivation import SAFETY
from mbxval.comparisons.studies.dynamics import TRANSITIONS, engine_plan
from mbxval.comparisons.studies.dynamics.transitions import (
    convergence_order,
    locate_by_continuation,
    reference_orbit,
)

BLUE = next(t for t in TRANSITIONS if t.key == "blue NS")
FOLD = next(t for t in TRANSITIONS if t.key == "6d fold")


@pytest.fixture(scope="module")
def blue_orbit():
    return reference_orbit(BLUE)


def _critical(mu):
    """The multiplier of the upper half plane nearest the unit circle (the Neimark-Sacker pair's)."""
    mu = np.asarray(mu, complex)
    upper = mu[mu.imag > 1e-10]
    return upper[np.argmin(np.abs(np.abs(upper) - 1.0))]


def test_perturbation_tangent_locates_the_neimark_sacker_point_of_the_variational_one(blue_orbit):
    """Blue's Neimark-Sacker point on the reference, through its variational monodromy (saltation
    matrices) and through central differences of restarts (step ε = ``tangent_eps``).

    Derivation of the tolerance.  Both locators bisect the crossing |μ| = 1 of the critical pair
    to their precision (the bracket kept, at most ``locate_tol`` = 1e-8 each).  The perturbation
    tangent's monodromy is off the variational one by its truncation ε²/6 |∂³P/∂x³| and by δ/ε
    (δ the period map's own error; the same orbit, the same engine: no orbit shift), so its
    critical multiplier is off by some δμ; near the point |μ| moves with slope s = d|μ|/dq1, so
    the located crossing moves by δμ / s.  δμ is measured at the reference's located orbit (the
    two monodromies there: the error's size at this ε, not the result under test), s is the
    smallest secant slope (|μ| - 1)/(q1 - q_NS) of the variational branch's points nearest the
    point (a lower bound of |s| there, so δμ / s bounds the shift), and the rule's SAFETY covers
    δμ's change along the bracket.  Tolerance: SAFETY δμ / s + both precisions.
    """
    var = studies.OrbitSettings()
    per = studies.OrbitSettings(tangent="perturbation")
    r_var = locate_by_continuation(BLUE, "reference", {}, blue_orbit, settings=var)
    r_per = locate_by_continuation(BLUE, "reference", {}, blue_orbit, settings=per)
    assert r_var["status"] == r_per["status"] == "ok", (r_var["message"], r_per["message"])
    assert r_var["tangent"] == {"method": "variational"}
    assert r_per["tangent"]["method"] == "perturbation"
    sc = load_blue()
    params = sc.params.replace(q1=r_var["value"])
    # the located orbit: Newton on the variational map at the located value
    sh = studies.newton_orbit(params, blue_orbit["state"], 1, var)
    assert sh.converged
    M_var = studies.period_map(params, sh.x, 1, var).monodromy
    M_per = studies.period_map(params, sh.x, 1, per).monodromy
    dmu = abs(_critical(np.linalg.eigvals(M_per)) - _critical(np.linalg.eigvals(M_var)))
    # the slope of |μ| near the crossing, from the variational branch's orbits on either side
    slopes = []
    for dq in (5e-6, -5e-6):
        q = r_var["value"] + dq
        o = studies.newton_orbit(sc.params.replace(q1=q), sh.x, 1, var)
        assert o.converged
        slopes.append(abs(np.abs(np.linalg.eigvals(o.monodromy)).max() - 1.0) / abs(dq))
    slope = min(slopes)
    tol = SAFETY * dmu / slope + r_var["precision"] + r_per["precision"]
    print(f"NS variational {r_var['value']:.12f}, perturbation {r_per['value']:.12f}, "
          f"δμ {dmu:.3g}, slope {slope:.3g}, tolerance {tol:.3g}")
    assert abs(r_per["value"] - r_var["value"]) <= tol
    # and both within the window's Neimark-Sacker point of the committed reference run
    assert abs(r_var["value"] - BLUE.reference) <= 1e-8 + r_var["precision"]


def load_blue():
    from mbxval.reference import load_scenario
    return load_scenario(BLUE.seed)


#: the cheapest compliant wall with located contacts and a smooth period map (DOPRI5 through
#: the contact): Exudyn's penalty wall, at three stiffnesses a decade apart
PENALTY = "exudyn-penalty"


@pytest.mark.slow
def test_compliant_wall_transition_moves_monotonically_with_stiffness(blue_orbit):
    """Blue's Neimark-Sacker point on the penalty wall at k = 1e6 and 1e7 (contact times a
    factor sqrt(10) apart) and on the rigid wall (k = ∞, the reference): a stiffer wall puts it
    nearer the rigid value, on one side.  (The study's third stiffness, 1e8, costs more than
    the two softer ones together; at 1e5 the orbit's shooting no longer converges in the
    predicted window.)

    Tolerance: each located value is off by its bisection's precision (``locate_tol`` 1e-6
    here, against 3.6e-4 at 1e6 and 1.1e-4 at 1e7 in reports/dynamics: the penalty's error
    law k^(-1/2)) plus what the
    perturbation tangent's error moves it by, δμ / (d|μ|/dq1): central differences at ε = 1e-5
    are off by ~4e-8 in the monodromy on blue (``OrbitSettings``' derivation), the slope is ~29,
    so ~1e-9, far below the precision.  So two values are ordered when their distances to the
    rigid value differ by more than the sum of their precisions and the reference's twice.
    (About 1.5 min of Exudyn runs: ``slow``.)"""
    plan = engine_plan(PENALTY)
    assert plan["method"] == "continuation" and plan["compliant"]
    settings = studies.OrbitSettings(rtol=1e-10, newton_tol=1e-8)
    ref = locate_by_continuation(BLUE, "reference", {}, blue_orbit, settings=settings,
                                 locate_tol=1e-6)
    assert ref["status"] == "ok", ref["message"]
    from mbxval.engines import make_engine
    vals, times = [], []
    for k in (1e6, 1e7):
        r = locate_by_continuation(BLUE, PENALTY, {plan["setting"]: k}, blue_orbit,
                                   settings=settings, locate_tol=1e-6, predict=True,
                                   max_points=20)
        assert r["status"] == "ok", r["message"]
        vals.append((r["value"], r["precision"]))
        times.append(make_engine(PENALTY, load_blue(), **{plan["setting"]: k}).contact_duration())
    d = [v - ref["value"] for v, _ in vals]
    print("NS on the penalty wall:", vals, "reference", ref["value"])
    assert all(np.sign(x) == np.sign(d[0]) for x in d)          # one side of the rigid value
    for (a, pa), (b, pb) in zip(vals, vals[1:]):                  # nearer with every decade
        assert abs(b - ref["value"]) + pa + pb + 2 * ref["precision"] < abs(a - ref["value"])
    fit = convergence_order(times, [v for v, _ in vals], ref["value"])
    assert fit["monotonic"] and fit["order"] > 0


@pytest.mark.parametrize("argv,names", [
    (["--engines", "nosuch"], "--engines"),
    (["--transitions", "nosuch"], "--transitions"),
    (["--out", "x.txt"], "--out"),
    (["--budget", "-1"], "--budget"),
    (["--workers", "0"], "--workers"),
    (["--locate-tol", "0"], "--locate-tol"),
    (["--rtol", "1e-20"], "--rtol"),
])
def test_bad_inputs_exit_2_in_one_line(argv, names):
    code, _, err = run_cli(["dynamics", *argv])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and names in lines[0], err


def test_json_keys(tmp_path, monkeypatch):
    """--json on the reference alone (one transition, no store): the issue's keys."""
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(["dynamics", "--engines", "reference", "--transitions", "6d fold",
                           "--no-attractors", "--workers", "1", "--quiet", "--json",
                           "--out", "d.nc", "--store", "s.jsonl"])
    assert code == 0, err
    d = json.loads(out)
    cell = d["engines"]["reference"]
    assert isinstance(cell["settings"], dict)
    (row,) = cell["transitions"]
    assert {"orbit", "kind", "value", "method", "reference_value", "difference"} <= set(row)
    assert row["kind"] == "fold" and row["method"] == "continuation"
    assert row["difference"] == 0.0
    import xarray as xr
    with xr.open_dataset(tmp_path / "d.nc") as ds:
        assert ds["value"].sel(engine="reference", transition="6d fold") == row["value"]


def test_engine_plans_follow_the_declarations():
    """Continuation exactly where impacts are located events and a tangent map exists at the
    engine's dynamics options (MuJoCo's aligned onsets); a compliant wall's settings are its
    declared ones (three, soft to stiff, for the order)."""
    from mbxval.engines import engine_classes, spectrum_method
    for name, cls in engine_classes().items():
        plan = engine_plan(name)
        caps = cls.capabilities_at(dict(cls.dynamics_options))
        flow = spectrum_method(caps) is not None and caps.impacts == "located"
        assert plan["method"] == ("continuation" if flow else "sweep"), name
        assert plan["compliant"] == (cls.compliance is not None), name
        if plan["compliant"]:
            declared = cls.dynamics_compliance or cls.compliance
            assert plan["setting"] == declared[0] and plan["values"] == list(declared[1])
            assert len(set(declared[1])) == len(declared[1]) >= 2, name
            assert plan["rungs"] == [cls.dynamics_rung(v) for v in plan["values"]], name
            for v, rung in zip(plan["values"], plan["rungs"]):
                assert rung[plan["setting"]] == v, name
        else:
            assert plan["rungs"] == [], name
            with pytest.raises(ValueError, match=f"{name}: dynamics_rung"):
                cls.dynamics_rung(1.0)
        assert plan["options"] == dict(cls.dynamics_options), name


def test_a_cell_runs_at_its_rungs_options():
    """A compliant cell's options are the engine's dynamics options and its rung's (the setting
    and what the engine refines with it); a rigid cell's the dynamics options alone."""
    from mbxval.comparisons.studies.dynamics.study import _cell_options
    plan = {"options": {"integrator": "x"}, "setting": "stiffness", "values": [1e6, 1e8],
            "rungs": [{"stiffness": 1e6, "time_step": 1e-4}, {"stiffness": 1e8, "time_step": 1e-6}]}
    assert _cell_options(plan, 1e8) == {"integrator": "x", "stiffness": 1e8, "time_step": 1e-6}
    assert _cell_options(plan, None) == {"integrator": "x"}


def test_the_discrete_plant_refines_its_step_with_its_stiffness():
    """Drake's discrete plant's ladder: its step's restitution deficit, (π/2) ω Δt (finding D1),
    falls as its contact time τ = π/ω, so both parts of a transition's offset fall at order 1
    (``DrakeDiscreteEngine.dynamics_rung``): ω Δt / τ is one number over the rungs, the
    softest rung's ω Δt is LADDER_OMEGA_DT, the stiffnesses are the continuous plant's, and a
    sweep cell's estimated work grows as k.  Built at each rung where Drake is installed: the
    engine runs at that step and its contact time is the study's."""
    from mbxval.engines import get_engine, make_engine, unavailable_reason
    from mbxval.engines.drake.engine import LADDER_OMEGA_DT
    from mbxval.reference import load_scenario
    cls = get_engine("drake-discrete")
    plan = engine_plan("drake-discrete")
    assert plan["method"] == "sweep" and plan["setting"] == "stiffness"
    assert plan["values"] == list(get_engine("drake").dynamics_compliance[1])
    ks = np.array(plan["values"])
    dts = np.array([r["time_step"] for r in plan["rungs"]])
    tau = np.pi / np.sqrt(ks)
    omega_dt = np.sqrt(ks) * dts
    assert omega_dt[0] == pytest.approx(LADDER_OMEGA_DT, rel=1e-12)
    np.testing.assert_allclose(omega_dt / tau, omega_dt[0] / tau[0], rtol=1e-12)
    sc = load_scenario(BLUE.seed)
    work = np.array([cls.relative_work(r, sc) for r in plan["rungs"]])
    np.testing.assert_allclose(work / work[0], ks / ks[0], rtol=1e-12)
    if unavailable_reason("drake-discrete"):
        return
    for rung, t in zip(plan["rungs"], tau):
        eng = make_engine("drake-discrete", sc, **rung)
        assert eng.time_step == rung["time_step"]
        assert eng.contact_duration() == pytest.approx(t, rel=1e-12)


def test_declared_dynamics_options_are_the_engines_own():
    """An engine's ``dynamics_options`` are options it accepts (its parser names a bad one),
    and they are what its maps run at: Drake's integrator and accuracy in its error law."""
    from mbxval.engines import available_engines, engine_classes, make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario(BLUE.seed)
    declared = {n: c.dynamics_options for n, c in engine_classes().items() if c.dynamics_options}
    assert "drake" in declared
    for name, options in declared.items():
        if name not in available_engines():
            continue
        eng = make_engine(name, sc, **options)
        for k, v in options.items():
            assert eng.options[k] == v, (name, k)


def test_convergence_order_of_an_exact_power_law():
    """|v - rigid| = c T^p exactly: the fit returns p, a band at rounding level, monotonic."""
    times = [1e-3, 3e-4, 1e-4]
    fit = convergence_order(times, [0.5 - 2.0 * t ** 1.5 for t in times], 0.5)
    assert abs(fit["order"] - 1.5) < 1e-9 and fit["band"] < 1e-9 and fit["monotonic"]
    assert np.isnan(convergence_order(times[:1], [0.4], 0.5)["order"])


def test_sweep_engines_are_measured_from_the_references_sweep_and_planned_by_cost():
    """A sweep engine's difference is taken from the reference's value found by the same sweep
    (its bias, sweep minus continuation, is reported), never from the continuation value; a
    cell whose estimate (the engine's probed seconds per period × the cell's periods) exceeds
    the budget is not run and says so with the estimate.  Moreau-Jean (stepped impacts: a
    sweep engine) on the 6d fold, with a 3 s budget: its sweep of 4 points integrates ~1050
    periods at ~0.06 s each, so it is estimated past the budget on any machine within 20x of
    this one (else it runs, and its estimate was within the budget)."""
    from mbxval.comparisons.studies.dynamics import DynamicsSettings, dynamics
    from mbxval.engines import unavailable_reason
    engine = "siconos-moreau-jean"
    if unavailable_reason(engine):
        pytest.skip(unavailable_reason(engine))
    res = dynamics([engine], transitions=["6d fold"], include_attractors=False,
                   settings=DynamicsSettings(budget=3.0, sweep_points=4),
                   run=studies.SweepOptions(workers=1, store=None, progress=False))
    d = res.to_dict()
    ref, sweep = d["reference_values"]["6d fold"], d["sweep_reference_values"]["6d fold"]
    assert d["sweep_bias"]["6d fold"] == sweep - ref
    (own,) = d["engines"]["reference"]["transitions"]
    assert own["method"] == "continuation" and own["value"] == ref
    (cell,) = d["engines"][engine]["transitions"]
    assert cell["method"] == "sweep"
    assert cell["reference_value"] == sweep and cell["reference_continuation_value"] == ref
    rec = next(r for r in d["records"] if r["engine"] == engine)
    if rec["status"] == "over budget":
        assert rec["estimate"] > 3.0 and "estimated" in rec["message"] and rec["wall_time"] == 0.0
    else:
        assert rec["estimate"] is None or rec["estimate"] <= 3.0


@pytest.mark.tight
def test_a_fold_already_bracketed_within_the_tolerance_is_located_not_passed():
    """At --quick's locate_tol (1e-7) and the study's steps, the two branch points either side
    of the 6d turning point already lie within the tolerance in q1 (q1 is quadratic in the
    arclength there): the fold detector reports it from that bracket (it used to pass it,
    leaving the turning-point fallback), within the two tolerances of the fold at 1e-9."""
    orbit = reference_orbit(FOLD)
    loose = locate_by_continuation(FOLD, "reference", {}, orbit, locate_tol=1e-7)
    tight = locate_by_continuation(FOLD, "reference", {}, orbit, locate_tol=1e-9)
    for r in (loose, tight):
        assert r["status"] == "ok" and r["message"].startswith("turning point: the branch"), r
    assert loose["precision"] <= 1e-7 and tight["precision"] <= 1e-9
    assert abs(loose["value"] - tight["value"]) <= loose["precision"] + tight["precision"]


def test_the_projection_waits_for_each_kinds_cost_and_counts_only_the_work_left():
    """A cell's projection (the watch of its tally): from first calls alone (whose time may
    hold the engine's construction) only past twice the budget, a kind not yet measured costed
    from the other by its runs per period, then the seconds spent plus the work left at the
    measured costs against the budget."""
    import time

    from mbxval.comparisons.studies.dynamics.transitions import OverBudget, _projection

    def tally(flow, tangent):
        return {k: {"calls": 2 if d else 0, "done": d, "periods": p, "seconds": s, "runs": 13,
                    "first": (1.0, s / max(p, 1))}
                for k, (d, p, s) in (("flow", flow), ("tangent", tangent))}

    watch = _projection({"flow": 100.0, "tangent": 50.0}, 100.0, time.perf_counter())
    first = {"flow": {"calls": 0, "done": 0.0, "periods": 0.0, "seconds": 0.0, "runs": 1},
             "tangent": {"calls": 1, "done": 5.0, "periods": 0.0, "seconds": 0.0, "runs": 13,
                         "first": (5.0, 15.0)}}
    watch(first)        # from a first call alone: 100 × 3/13 + 45 × 3 = 158 s, under twice 100
    first["tangent"]["first"] = (5.0, 25.0)
    with pytest.raises(OverBudget):   # 100 × 5/13 + 45 × 5 = 263 s: past twice the budget
        watch(first)
    with pytest.raises(OverBudget):                  # a tangent's cost, 13 runs of a run's:
        watch(tally((0, 0, 0.0), (10, 9, 26.0)))     # 100 × 2/9 + 40 × 26/9 = 138 s left
    watch(tally((10, 9, 0.9), (10, 9, 9.0)))         # 90 × 0.1 + 40 × 1 = 49 s left
    with pytest.raises(OverBudget, match="projected"):
        watch(tally((10, 9, 0.9), (10, 9, 27.0)))    # 9 + 40 × 3 = 129 s left
    watch(tally((100, 99, 99.0), (50, 49, 490.0)))   # all done: nothing left to project
    sweep = _projection({"flow": 100.0}, 10.0, time.perf_counter())
    with pytest.raises(OverBudget):
        sweep(tally((20, 19, 1.9 * 19), (0, 0, 0.0)))  # 80 × 1.9 s: a sweep has no tangents


def test_a_continuation_cell_is_not_run_only_past_twice_its_budget_from_the_probe():
    """Before it runs, a continuation cell is estimated from one probed period map of its engine
    at its options × the reference's work on the transition (a tangent map's period 13 runs):
    one measurement, so it is left out only past twice the budget; below, it runs and
    projects its own time."""
    from mbxval.comparisons.studies.dynamics.study import _estimate
    plan = {"engine": "pinocchio", "method": "continuation"}
    work = {"flow": 100.0, "tangent": 10.0}            # 100 + 13 × 10 = 230 periods
    rates = {("pinocchio", ()): 0.5}                   # 115 s
    assert _estimate(FOLD, plan, {}, {}, work=work, flow_rates=rates, budget=60.0) is None
    est, how = _estimate(FOLD, plan, {}, {}, work=work, flow_rates=rates, budget=50.0)
    assert est == 115.0 and "230 periods" in how
    assert _estimate(FOLD, plan, {}, {}, work=work, flow_rates={}, budget=1.0) is None


@pytest.mark.parametrize("kind_spec,engine_test,expect", [
    # blue's NS (down from 0.78828; reference test 4.7e-4 at the start): an engine whose
    # orbit is already past it there (test < 0) has it beyond the start, above it
    (BLUE, -4.7e-4, "beyond"),
    (BLUE, 2 * 4.7e-4, "ahead"),       # twice the reference's distance: a jump ahead
    (FOLD, 0.5, "start"),              # a fold: always from the start itself
])
def test_a_compliant_walls_predicted_start_and_window(monkeypatch, kind_spec, engine_test, expect):
    """The rules of the compliant wall's predicted start (``_predicted_start``), on synthetic
    test functions (the engine's at the start against the reference's, the reference's 4.7e-4
    for blue's NS, 1 - 0.953 for the 6d fold): the predicted move on the test function's
    line (a fold's: on its square-root law), a Neimark-Sacker point past which the engine's
    orbit already is lies beyond the start, the continuation starts at the near end of the
    move's range (``PREDICTION_SPREAD``) and its window reaches the far end; a fold's
    continuation starts at the start."""
    from mbxval.comparisons.studies.dynamics import transitions as tr
    ref_test = 4.7e-4 if kind_spec.kind == "neimark-sacker" else 1 - 0.953

    class Shot:
        converged, x = True, np.zeros(6)

    calls = iter([engine_test, ref_test])
    monkeypatch.setattr(tr, "newton_orbit", lambda *a, **k: Shot())
    monkeypatch.setattr(tr, "_test_function", lambda *a, **k: next(calls))
    start, state, move, home = tr._predicted_start(kind_spec, "maps", {"state": [0.0] * 6},
                                                   studies.OrbitSettings())
    assert home == [0.0] * 6      # the engine's orbit at the spec's start, for a second try
    towards = -1.0 if kind_spec.direction == "down" else 1.0
    ratio = engine_test / ref_test if kind_spec.kind != "fold" else (engine_test / ref_test) ** 2
    assert move == pytest.approx((ratio - 1.0) * abs(kind_spec.start - kind_spec.reference))
    spread = tr.PREDICTION_SPREAD
    near, far = sorted((move / spread, move * spread))
    if expect == "start":
        assert start == kind_spec.start
    else:   # at the near end of the predicted range, less the width
        assert start == pytest.approx(kind_spec.reference + towards * (near - kind_spec.width))
        assert (towards * (start - kind_spec.start) < 0) == (expect == "beyond")
    # the window reaches the range's far end and the width past it
    lo, hi = tr._window(kind_spec, start, move)
    end = kind_spec.reference + towards * (far + kind_spec.width)
    assert (lo, hi) == tuple(sorted((start, end)))
    assert lo <= kind_spec.reference + towards * move <= hi


def test_a_compliant_wall_too_far_for_newton_is_shot_after_its_own_flow(monkeypatch):
    """Where Newton shooting from the reference's orbit does not converge on the engine's maps
    (a soft wall's orbit out of its reach), the engine's orbit at start is shot again from
    ``SETTLE_PERIODS`` periods of the engine's own flow from it (``_settled``); the reference's
    maps are never settled, and a start Newton reaches at once is not."""
    from mbxval.comparisons.studies.dynamics import transitions as tr
    settled = np.full(6, 0.5)
    shots, flows = [], []

    class Shot:
        def __init__(self, ok):
            self.converged, self.x = ok, np.zeros(6)

    def newton(params, x, k, settings, maps=None):
        shots.append((maps if isinstance(maps, str) else "reference", np.asarray(x).copy()))
        # the engine's shot converges only from the settled state
        return Shot(not isinstance(maps, str) or bool(np.all(np.asarray(x) == settled)))

    class Ev:
        ok, x_end = True, settled

    def flow(params, x, k, settings, variational=True, maps=None):
        flows.append((maps, k, variational))
        return Ev()

    monkeypatch.setattr(tr, "newton_orbit", newton)
    monkeypatch.setattr(tr, "period_map", flow)
    monkeypatch.setattr(tr, "_test_function", lambda *a, **k: 0.5)
    tr._predicted_start(FOLD, "maps", {"state": [0.0] * 6}, studies.OrbitSettings())
    assert flows == [("maps", tr.SETTLE_PERIODS * FOLD.period, False)]
    assert [m for m, _ in shots] == ["maps", "maps", "reference"]
    assert np.all(shots[1][1] == settled) and np.all(shots[2][1] == 0.0)


def test_a_cell_that_locates_nothing_from_its_predicted_start_walks_from_the_start(monkeypatch):
    """A compliant wall's cell whose continuation from the predicted start locates nothing
    continues once more from the engine's orbit at the spec's start, over the window from
    there (``locate_by_continuation``); the record says what the first try missed, and a
    cell already started at the start is not repeated."""
    from mbxval.comparisons.studies.dynamics import transitions as tr
    runs = []

    class Res:
        def __init__(self, found):
            self.branches = [type("B", (), {"bifurcations": found, "points": [], "ends": []})()]
            self.skipped, self.settings = [], {}

    class Bif:
        kind, value, precision, multipliers, critical, detail = (
            "neimark-sacker", 0.7875, 1e-8, [], None, "pair")

    def cont(spec, engine, options, start, state, move, *rest):
        runs.append((start, tuple(state)))
        return Res([Bif()] if start == spec.start else []), tr._window(spec, start, move)

    monkeypatch.setattr(tr, "_continue", cont)
    monkeypatch.setattr(tr, "probed_settings", lambda s, *a, **k: (s, None))
    monkeypatch.setattr(tr, "PeriodMaps", lambda *a, **k: "maps")
    for predicted in (0.7877, BLUE.start):
        runs.clear()
        monkeypatch.setattr(tr, "_predicted_start",
                            lambda *a, q=predicted: (q, [1.0] * 6, 5e-4, [2.0] * 6))
        rec = tr.locate_by_continuation(BLUE, "mujoco", {}, {"state": [0.0] * 6}, predict=True)
        if predicted != BLUE.start:
            assert runs == [(0.7877, (1.0,) * 6), (BLUE.start, (2.0,) * 6)]
            assert rec["status"] == "ok" and rec["start"] == BLUE.start
            assert "from 0.7877000" in rec["message"]
        else:
            assert runs == [(BLUE.start, (1.0,) * 6)] and rec["status"] == "ok"


def test_the_text_names_every_option_of_a_rung():
    """The matrix's method column lists a ladder an option at a time, the per-engine tables a
    rung's options; a plan without rungs (a store written before them) shows its setting."""
    from mbxval.comparisons.studies.dynamics.text import _rung, ladder_text
    s = {"setting": "stiffness", "values": [1e6, 1e7],
         "rungs": [{"stiffness": 1e6, "time_step": 1e-4}, {"stiffness": 1e7, "time_step": 1e-5}]}
    assert ladder_text(s) == "stiffness 1e+06, 1e+07; time_step 0.0001, 1e-05"
    assert _rung(s, 1e7) == "stiffness 1e+07, time_step 1e-05"
    old = {"setting": "contact_time", "values": [3e-3, 1e-3]}
    assert ladder_text(old) == "contact_time 0.003, 0.001" and _rung(old, 1e-3) == "contact_time 0.001"
