"""The paper's studies: attractor identification, sweeps (local, Dask), resume, transitions.

Everything runs the real reference engine on short runs; the expected values
come from the mechanics (a grazing bifurcation sits at the orbit's deepest
point, cells that penetrate the wall satisfy cos ψ2 + cos ψ3 > η - 1) or from
exact constructions (synthetic cycles), never from the code under test.
"""
from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest

from mbxval.comparisons.runs import sweep
from mbxval.comparisons.studies import studies
from mbxval.reference import load_scenario

GREEN_075 = "paper-q0750-green"
GREEN_07885 = "paper-q07885-green"
#: settings that keep the tests short (the commands' defaults are longer)
SHORT = dict(transient=4, first_transient=4, periods=12)


# ---------------------------------------------------------- classification --

def _cycle(points, n, noise=None):
    """n section states cycling through ``points`` (p, 6), plus optional perturbation."""
    pts = np.asarray(points, float)
    x = np.array([pts[k % len(pts)] for k in range(n)])
    return x if noise is None else x + noise


def test_detect_period_synthetic_cycles():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (3, 6))
    # an exact 3-cycle
    p, how, res, cyc = studies.detect_period(_cycle(pts, 40))
    assert (p, how) == (3, "converged") and res < 1e-12
    # a 3-cycle approached geometrically (ratio 0.9 per period): extrapolated to the limit
    n = 200
    v = rng.normal(size=6)
    pert = np.outer(0.9 ** np.arange(n), v) * 0.3
    p, how, res, cyc = studies.detect_period(_cycle(pts, n, pert)[:100])
    assert p == 3 and how == "extrapolated"
    assert np.abs(cyc - pts[[(100 - 3 + k) % 3 for k in range(3)]]).max() < 1e-6
    # a fixed point approached on a slow spiral turning 2π/5 per period: period 1, not 5
    k = np.arange(n)[:, None]
    spiral = 0.2 * 0.995 ** k * (np.cos(2 * math.pi * k / 5) * v + np.sin(2 * math.pi * k / 5)
                                 * np.roll(v, 1))
    p, how, res, cyc = studies.detect_period(pts[0] + spiral)
    assert p == 1 and np.abs(cyc[0] - pts[0]).max() < 1e-6
    # a chaotic sequence (logistic map in every component) has no period
    z = np.empty((300, 6))
    z[0] = rng.uniform(0.1, 0.9, 6)
    for i in range(1, 300):
        z[i] = 3.99 * z[i - 1] * (1 - z[i - 1])
    assert studies.detect_period(z)[0] is None
    assert studies.settled_nonperiodic(z)


def test_classify_real_periodic_and_hyperchaotic():
    sc = load_scenario(GREEN_075)
    eng = studies.make_study_engine("reference", sc)
    green = studies.sample_section(eng, sc.x0, transient_periods=0, periods=30)
    cls = studies.classify_section(green.section, green.impacts_per_period)
    assert cls["kind"] == "periodic" and cls["period"] == 1 and green.impacts == 0
    assert studies.state_distance(cls["cycle"][0], sc.x0) < 1e-6  # x0 lies on the orbit
    chaos = studies.sample_section(eng, [0, 1.92, 1.93, 0, 0, 0], transient_periods=100,
                                   periods=120)
    assert studies.detect_period(chaos.section)[0] is None
    assert studies.settled_nonperiodic(chaos.section)
    assert chaos.impacts_per_period > 3.0  # the hyperchaotic solution hits the wall often
    # with exponents the kind is named from them
    assert studies.classify_section(chaos.section, 4.0, [0.05, 0.02])["kind"] == "hyperchaotic"
    assert studies.classify_section(chaos.section, 4.0, [0.05, -0.02])["kind"] == "chaotic"
    assert studies.classify_section(chaos.section, 0.0, [0.001, -0.02])["kind"] == "quasi-periodic"


# ------------------------------------------------------------------ basins --

def test_basins_label_infeasible_cells_and_reach_three_attractors():
    sc = load_scenario(GREEN_07885)
    res = studies.basins(sc, resolution=(6, 6), max_periods=200, workers=2, progress=False,
                         exponent_periods=0)
    lab = np.asarray(res["labels"])
    a2, a3 = np.meshgrid(res["axes"]["psi2"], res["axes"]["psi3"], indexing="ij")
    # Eq. 36 with ψ1 = 0: h3 = η - 1 - cos ψ2 - cos ψ3 < 0 for exactly these cells
    penetrating = np.cos(a2) + np.cos(a3) > sc.params.eta - 1.0
    assert penetrating.sum() == 4
    assert np.array_equal(lab == studies.INFEASIBLE, penetrating)
    assert np.all(lab[~penetrating] >= 0)
    assert math.isclose(sum(a["fraction"] for a in res["attractors"]), 1.0)
    assert math.isclose(res["infeasible_fraction"], 4 / 36)
    # q1 = 0.7885: the paper's three coexisting periodic solutions (Fig. 6a), green without
    # impacts, red with 2 and blue with 4 per period (this grid also meets a fourth, strongly
    # stable period-1 orbit with 4 impacts per period)
    assert {a["kind"] for a in res["attractors"]} == {"periodic"}
    assert {a["period"] for a in res["attractors"]} == {1}
    assert {round(a["impacts_per_period"], 6) for a in res["attractors"]} == {0.0, 2.0, 4.0}
    green = next(a for a in res["attractors"] if a["impacts_per_period"] == 0)
    assert studies.state_distance(green["cycle"][0], sc.x0) < 1e-4


# ------------------------------------------------------- resume and dask ----

def _small_bif(store=None, resume=False, workers=1, scheduler=None, points=4, **kw):
    sc = load_scenario(GREEN_07885)
    return studies.bifurcation(sc, lo=0.7880, hi=0.7885, points=points, seeds=[sc.x0],
                               directions=kw.pop("directions", ("down",)), store_path=store,
                               resume=resume, workers=workers, scheduler=scheduler,
                               progress=False, **dict(SHORT, **kw))


def _sections(res):
    return {(p["branch"], p["value"]): p["section"] for p in res["points"]}


def test_resume_reuses_finished_points(tmp_path):
    store = tmp_path / "bif.jsonl"
    n0, k0 = studies.engine_runs(), studies.tasks_run()
    first = _small_bif(store)
    runs_first = studies.engine_runs() - n0
    assert studies.tasks_run() - k0 == 4 and first["sweep"]["ran"] == 4 and runs_first >= 4
    assert len(store.read_text().splitlines()) == 1 + 4  # header + one line per point
    n0, k0 = studies.engine_runs(), studies.tasks_run()
    again = _small_bif(store, resume=True)
    assert studies.engine_runs() == n0 and studies.tasks_run() == k0  # nothing integrated
    assert again["sweep"]["reused"] == 4
    assert _sections(again) == _sections(first)
    # an interrupted sweep: two finished points and half a line
    lines = store.read_text().splitlines()
    store.write_text("\n".join(lines[:3]) + "\n" + lines[3][: len(lines[3]) // 2])
    n0, k0 = studies.engine_runs(), studies.tasks_run()
    resumed = _small_bif(store, resume=True)
    assert studies.tasks_run() - k0 == 2
    assert studies.engine_runs() - n0 == runs_first // 2  # the same short points as before
    assert (resumed["sweep"]["ran"], resumed["sweep"]["reused"]) == (2, 2)
    assert _sections(resumed) == _sections(first)
    assert all(json.loads(line) for line in store.read_text().splitlines())
    # another setting must not reuse the store
    with pytest.raises(sweep.StoreError, match="settings"):
        _small_bif(store, resume=True, periods=13)


def test_dask_local_cluster_matches_local_processes():
    distributed = pytest.importorskip("distributed")
    local = _small_bif(workers=2, points=3, directions=("down", "up"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = _small_bif(scheduler=client, points=3, directions=("down", "up"))
        # the address form (`--scheduler tcp://host:8786`) connects a client of its own
        cells = studies.basins(load_scenario(GREEN_07885), resolution=(2, 2), max_periods=120,
                               scheduler=cluster.scheduler_address, progress=False,
                               exponent_periods=0)
    assert remote["sweep"]["executor"].startswith("dask")
    assert local["sweep"]["executor"].startswith("local processes")
    assert _sections(remote) == _sections(local) and len(_sections(local)) == 6
    assert [t["kind"] for t in remote["transitions"]] == [t["kind"] for t in local["transitions"]]
    serial = studies.basins(load_scenario(GREEN_07885), resolution=(2, 2), max_periods=120,
                            workers=1, progress=False, exponent_periods=0)
    assert cells["sweep"]["executor"].startswith("dask")
    assert cells["labels"] == serial["labels"]
    assert [a["cycle"] for a in cells["attractors"]] == [a["cycle"] for a in serial["attractors"]]


# ------------------------------------------------------------- transitions --

def test_grazing_transition_found_at_the_orbits_deepest_point():
    """Lowering the wall (η) onto the impact-free orbit of q1 = 0.75: impacts begin
    exactly when η passes the orbit's largest depth (cos ψ1 + cos ψ2 + cos ψ3 of the tip)."""
    sc = load_scenario(GREEN_075)
    eng = studies.make_study_engine("reference", sc)
    one = eng.simulate(x0=sc.x0, t0=0.0, t_end=sc.period, dt_out=sc.period / 4000)
    depth = -studies.observable("yO4", one.x, sc.params).min()
    assert 2.0 < depth < sc.params.eta  # the orbit misses the paper's wall
    res = studies.bifurcation(sc, param="eta", lo=depth - 0.013, hi=depth + 0.027, points=3,
                              seeds=[sc.x0], directions=("down",), transient=20,
                              first_transient=10, periods=30, workers=1, progress=False,
                              refine=0.004)
    pts = sorted(res["points"], key=lambda p: p["value"])
    assert [p["impacts_per_period"] > 0 for p in pts] == [True, False, False]
    (tr,) = res["transitions"]
    assert tr["from"].endswith("without impacts") and tr["to"].endswith("with impacts")
    assert min(tr["between"]) < depth < max(tr["between"])
    (ref,) = res["refined"]
    assert ref["between"][1] - ref["between"][0] <= 0.004 + 1e-12
    # (the depth sampled every T/4000 is short of the true maximum by ~1e-6)
    assert ref["between"][0] - 1e-5 <= depth <= ref["between"][1]


def test_find_windows_and_transition_kinds():
    def pt(v, kind, period=None, ipp=1.0):
        return {"branch": "b", "value": v, "index": int(round(v * 10)), "status": "ok",
                "kind": kind, "period": period, "impacts_per_period": ipp,
                "section": [[v, 0, 0, 0, 0, 0]]}
    pts = [pt(0.0, "chaotic"), pt(0.1, "periodic", 1), pt(0.2, "periodic", 2),
           pt(0.3, "chaotic"), pt(0.4, "periodic", 2, 0.0)]
    kinds = [t["kind"] for t in studies.find_transitions(pts)]
    assert kinds == ["chaotic-to-periodic", "period-doubling", "periodic-to-chaotic",
                     "chaotic-to-periodic"]
    (w,) = studies.find_windows(pts)
    assert w["range"] == [0.1, 0.2] and w["period"] == [1, 2]
    # finite-time exponents flicker across the thresholds: a one-point change is no transition,
    # a change that persists is
    flicker = [pt(v / 10, k) for v, k in enumerate(
        ["chaotic", "hyperchaotic", "chaotic", "chaotic", "hyperchaotic", "hyperchaotic",
         "hyperchaotic", "hyperchaotic"])]
    (t,) = studies.find_transitions(flicker)
    assert t["kind"] == "chaotic-to-hyperchaotic" and t["between"] == [0.3, 0.4]


# ------------------------------------------------------- commands, figures --

def _cli(argv) -> dict:
    from mbxval.comparisons.cli import main
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(argv) == 0
    return json.loads(out.getvalue())


def test_commands_json_shapes_and_figures(tmp_path):
    fig = tmp_path / "fig"
    bif = _cli(["bifurcation", GREEN_07885, "--range", "0.788:0.7885", "--points", "2",
                "--transient", "2", "--first-transient", "2", "--periods", "8",
                "--directions", "down", "--workers", "1", "--quiet", "--json",
                "--store", str(tmp_path / "b.jsonl"), "--figure", str(fig / "bif")])
    assert {"param", "points", "transitions"} <= set(bif) and bif["param"] == "q1"
    p = bif["points"][0]
    assert {"value", "branch", "section", "impacts_per_period", "exponents"} <= set(p)
    assert np.asarray(p["section"]).shape == (9, 6)
    bas = _cli(["basins", GREEN_07885, "--resolution", "3", "--max-periods", "80",
                "--exponent-periods", "0", "--workers", "1", "--quiet", "--json",
                "--store", str(tmp_path / "c.jsonl"), "--figure", str(fig / "basins")])
    assert set(bas["axes"]) == {"psi2", "psi3"} and np.asarray(bas["labels"]).shape == (3, 3)
    assert bas["labels"][1][1] == studies.INFEASIBLE  # ψ2 = ψ3 = 0 penetrates the wall
    for a in bas["attractors"]:
        assert {"id", "impacts_per_period", "period", "fraction", "example_initial_state"} <= set(a)
    poi = _cli(["poincare", GREEN_075, "--t-transient", "0", "--t-end", "70", "--json",
                "--figure", str(fig / "poi")])
    assert len(poi["section"]) == 12 and poi["classification"]["kind"] == "periodic"
    for stem in ("bif", "basins", "poi-section", "poi-trajectory"):
        assert (fig / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "<svg" in (fig / f"{stem}.svg").read_text()[:2000]


def test_bad_input_is_a_clear_error():
    sc = load_scenario(GREEN_07885)
    with pytest.raises(ValueError, match="--param 'zeta'"):
        studies.bifurcation(sc, param="zeta", lo=0.1, hi=0.2, points=3, progress=False)
    with pytest.raises(ValueError, match="--range"):
        studies.bifurcation(sc, lo=0.8, hi=0.7, points=3, progress=False)
    with pytest.raises(ValueError, match="--grid"):
        studies.basins(sc, grid=("psi2", "omega"), progress=False)


# --------------------------------------------------------------- exponents --

def test_exponents_along_the_sweep_and_fig8_on_the_green_orbit():
    """The green orbit of q1 = 0.75 has a complex pair of Floquet multipliers with
    ln|mu| / T = -0.068 nats (reports/errata.md, E10, from CVODES): the two largest
    exponents of Fig. 4b's computation must be that pair, whatever the RK4 step."""
    sc = load_scenario(GREEN_075)
    res = studies.bifurcation(sc, lo=0.7499, hi=0.75, points=2, seeds=[sc.x0],
                              directions=("down",), transient=20, first_transient=2,
                              periods=40, exponent_periods=100, workers=1, progress=False)
    for p in res["points"]:
        assert p["kind"] == "periodic" and len(p["exponents"]) == 2
        assert p["exponents"] == pytest.approx([-0.068, -0.068], abs=3e-3)
    fig8 = studies.exponent_vs_step(sc, steps_per_period=(1000, 200), adaptive=True,
                                    t_transient=0.0, t_end=60 * sc.period)
    assert [r["label"] for r in fig8["runs"]] == ["h = 2π/1000", "h = 2π/200",
                                                   "adaptive (dopri5)"]
    l1 = [r["lambda1"] for r in fig8["runs"]]
    assert l1 == pytest.approx([-0.068] * 3, abs=5e-3)
    # a converged integrator: the step barely matters here, but each run used its own
    assert 0.0 < max(l1) - min(l1) < 1e-3
    assert len(set(l1)) == 3
    assert all(len(r["history"]["t"]) == len(r["history"]["lambda1"]) > 10 for r in fig8["runs"])


def test_studies_run_on_another_engine_through_the_protocol():
    """Pinocchio (no Flow, restarts of simulate) gives the reference's section points."""
    ref = _small_bif(points=2, transient=1, first_transient=1, periods=4)
    pin = _small_bif(points=2, transient=1, first_transient=1, periods=4, engine="pinocchio")
    assert pin["engine"] == "pinocchio"
    for key, sec in _sections(ref).items():
        assert np.abs(np.asarray(_sections(pin)[key]) - sec).max() < 1e-6


def test_progress_goes_to_stderr(capsys):
    sc = load_scenario(GREEN_07885)
    studies.bifurcation(sc, lo=0.7884, hi=0.7885, points=2, seeds=[sc.x0], directions=("down",),
                        workers=1, progress=True, **SHORT)
    err = capsys.readouterr()
    assert "bifurcation:" in err.err and "2/2 points" in err.err and "points/s" in err.err
    assert "bifurcation:" not in err.out
