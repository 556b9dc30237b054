"""The studies' sweeps on the real reference engine: basins, resume, Dask, transitions, exponents.

Short runs throughout; the expected values come from the mechanics (a
grazing bifurcation sits at the orbit's deepest point, cells that penetrate
the wall satisfy cos ψ2 + cos ψ3 > η - 1, the green orbit's Floquet
multipliers) or from what a sweep must reproduce (a resumed store, another
executor, another engine), never from the code under test.
"""
from __future__ import annotations

import dataclasses
import io
import json
import math
import sys

import numpy as np
import pytest

from mbxval.comparisons import studies
from mbxval.comparisons.runs import sweep
from mbxval.reference import load_scenario
from mbxval.reference.geometry import state_distance

GREEN_075 = "paper-q0750-green"
GREEN_07885 = "paper-q07885-green"
#: settings that keep the tests short (the commands' defaults are longer)
SHORT = dict(transient=4, first_transient=4, periods=12)


def _quiet(**kw) -> studies.SweepOptions:
    return studies.SweepOptions(progress=False, **kw)


# ------------------------------------------------------------------ basins --

def test_basins_label_infeasible_cells_and_reach_three_attractors():
    sc = load_scenario(GREEN_07885)
    res = studies.basins(sc, resolution=(6, 6),
                         settings=studies.BasinSettings(max_periods=200, exponent_periods=0),
                         run=_quiet(workers=2))
    lab = np.asarray(res.labels)
    assert res.grid == ("psi2", "psi3")
    a2, a3 = np.meshgrid(res.axes[0], res.axes[1], indexing="ij")
    # Eq. 36 with ψ1 = 0: h3 = η - 1 - cos ψ2 - cos ψ3 < 0 for exactly these cells
    penetrating = np.cos(a2) + np.cos(a3) > sc.params.eta - 1.0
    assert penetrating.sum() == 4
    assert np.array_equal(lab == studies.INFEASIBLE, penetrating)
    assert np.all(lab[~penetrating] >= 0)
    assert math.isclose(sum(a.fraction for a in res.attractors), 1.0)
    assert math.isclose(res.infeasible_fraction, 4 / 36)
    # q1 = 0.7885: the paper's three coexisting periodic solutions (Fig. 6a), green without
    # impacts, red with 2 and blue with 4 per period (the current rules also meet a fourth,
    # strongly stable period-1 orbit with 4 impacts per period on this grid: its one cell's
    # trajectory stays within 0.1 of the blue cycle for 17 periods on its way there, so the
    # recurrence rules label it blue)
    assert {a.kind for a in res.attractors} == {"periodic"}
    assert {a.period for a in res.attractors} == {1}
    assert {round(a.impacts_per_period, 6) for a in res.attractors} == {0.0, 2.0, 4.0}
    green = next(a for a in res.attractors if a.impacts_per_period == 0)
    assert state_distance(green.cycle[0], sc.x0) < 1e-4


# ------------------------------------------------------- resume and dask ----

def _small_bif(store=None, resume=False, workers=1, scheduler=None, points=4,
               directions=("down",), engine="reference", **kw):
    sc = load_scenario(GREEN_07885)
    return studies.bifurcation(sc, lo=0.7880, hi=0.7885, points=points, seeds=[sc.x0],
                               directions=directions, engine=engine,
                               settings=studies.BifurcationSettings(**dict(SHORT, **kw)),
                               run=_quiet(store=store, resume=resume, workers=workers,
                                          scheduler=scheduler))


def _sections(res):
    return {(p.branch, p.value): p.section for p in res.points}


def _key(p) -> str:
    return f"{p.branch}/{p.index}"


def test_resume_reuses_finished_points(tmp_path):
    store = tmp_path / "bif.jsonl"
    first = _small_bif(store)
    # every point was run, and integrated: a section and a run time of its own
    assert (first.sweep.ran, first.sweep.reused) == (4, 0) and len(first.points) == 4
    assert all(p.ok and len(p.section) > 1 and p.wall_time > 0 for p in first.points)
    assert len(store.read_text().splitlines()) == 1 + 4  # header + one line per point
    again = _small_bif(store, resume=True)
    # nothing integrated: every record is the stored one, down to its measured run time
    assert (again.sweep.ran, again.sweep.reused) == (0, 4)
    assert again.points == first.points
    assert _sections(again) == _sections(first)
    # an interrupted sweep: two finished points and half a line
    lines = store.read_text().splitlines()
    kept = {json.loads(line)["key"] for line in lines[1:3]}
    store.write_text("\n".join(lines[:3]) + "\n" + lines[3][: len(lines[3]) // 2])
    resumed = _small_bif(store, resume=True)
    assert (resumed.sweep.ran, resumed.sweep.reused) == (2, 2)
    before = {_key(p): p for p in first.points}
    for p in resumed.points:
        if _key(p) in kept:  # taken from the store as it was
            assert p == before[_key(p)]
        else:  # run again: the same short point as before (same samples, same final state)
            assert dataclasses.replace(p, wall_time=0.0) == dataclasses.replace(
                before[_key(p)], wall_time=0.0)
    assert _sections(resumed) == _sections(first)
    assert all(json.loads(line) for line in store.read_text().splitlines())
    # another setting must not reuse the store
    with pytest.raises(sweep.StoreError, match="settings"):
        _small_bif(store, resume=True, periods=13)


def test_dask_local_cluster_matches_local_processes():
    distributed = pytest.importorskip("distributed")
    local = _small_bif(workers=2, points=3, directions=("down", "up"))
    basin_settings = studies.BasinSettings(max_periods=120, exponent_periods=0)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = _small_bif(scheduler=client, points=3, directions=("down", "up"))
        # the address form (`--scheduler tcp://host:8786`) connects a client of its own
        cells = studies.basins(load_scenario(GREEN_07885), resolution=(2, 2),
                               settings=basin_settings,
                               run=_quiet(scheduler=cluster.scheduler_address))
    assert remote.sweep.executor.startswith("dask")
    assert local.sweep.executor.startswith("local processes")
    assert _sections(remote) == _sections(local) and len(_sections(local)) == 6
    assert [t.kind for t in remote.transitions] == [t.kind for t in local.transitions]
    serial = studies.basins(load_scenario(GREEN_07885), resolution=(2, 2),
                            settings=basin_settings, run=_quiet(workers=1))
    assert cells.sweep.executor.startswith("dask")
    assert cells.labels == serial.labels
    assert [a.cycle for a in cells.attractors] == [a.cycle for a in serial.attractors]


# ------------------------------------------------------------- transitions --

@pytest.mark.tight
def test_grazing_transition_found_at_the_orbits_deepest_point():
    """Lowering the wall (η) onto the impact-free orbit of q1 = 0.75: impacts begin
    exactly when η passes the orbit's largest depth (cos ψ1 + cos ψ2 + cos ψ3 of the tip)."""
    sc = load_scenario(GREEN_075)
    eng = studies.make_study_engine("reference", sc)
    one = eng.simulate(x0=sc.x0, t0=0.0, t_end=sc.period, dt_out=sc.period / 4000)
    depth = -studies.observable("yO4", one.x, sc.params).min()
    assert 2.0 < depth < sc.params.eta  # the orbit misses the paper's wall
    res = studies.bifurcation(sc, param="eta", lo=depth - 0.013, hi=depth + 0.027, points=3,
                              seeds=[sc.x0], directions=("down",),
                              settings=studies.BifurcationSettings(
                                  transient=20, first_transient=10, periods=30, refine=0.004),
                              run=_quiet(workers=1))
    pts = sorted(res.points, key=lambda p: p.value)
    assert [p.impacts_per_period > 0 for p in pts] == [True, False, False]
    (tr,) = res.transitions
    assert tr.from_.endswith("without impacts") and tr.to.endswith("with impacts")
    assert min(tr.between) < depth < max(tr.between)
    (ref,) = res.refined
    assert ref.between[1] - ref.between[0] <= 0.004 * (1 + 16 * np.finfo(float).eps)   # the refine width
    # the depth sampled every T/4000 is short of the true maximum by at most the samples'
    # curvature over half a spacing, max |Δ²y| / 8 (a parabola through the largest samples)
    y = -studies.observable("yO4", one.x, sc.params)
    short = np.abs(np.diff(y, 2)).max() / 8
    assert ref.between[0] - short <= depth <= ref.between[1]


# --------------------------------------------------------------- exponents --

def test_exponents_along_the_sweep_and_fig8_on_the_green_orbit():
    """The green orbit of q1 = 0.75 has a complex pair of Floquet multipliers with
    ln|mu| / T = -0.068 nats (reports/errata.md, E10, from CVODES): the two largest
    exponents of Fig. 4b's computation must be that pair, whatever the RK4 step."""
    sc = load_scenario(GREEN_075)
    res = studies.bifurcation(sc, lo=0.7499, hi=0.75, points=2, seeds=[sc.x0],
                              directions=("down",),
                              settings=studies.BifurcationSettings(
                                  transient=20, first_transient=2, periods=40,
                                  exponent_periods=100),
                              run=_quiet(workers=1))
    for p in res.points:
        assert p.kind == "periodic" and len(p.exponents) == 2
        assert p.exponents == pytest.approx([-0.068, -0.068], abs=3e-3)
    fig8 = studies.exponent_vs_step(sc, steps_per_period=(1000, 200), adaptive=True,
                                    t_transient=0.0, t_end=60 * sc.period)
    assert [r.label for r in fig8.runs] == ["h = 2π/1000", "h = 2π/200", "adaptive (dopri5)"]
    l1 = [r.lambda1 for r in fig8.runs]
    assert l1 == pytest.approx([-0.068] * 3, abs=5e-3)
    # a converged integrator: the step barely matters here, but each run used its own
    assert 0.0 < max(l1) - min(l1) < 1e-3
    assert len(set(l1)) == 3
    assert all(len(r.history_t) == len(r.history_lambda1) > 10 for r in fig8.runs)


def test_studies_run_on_another_engine_through_the_protocol():
    """Pinocchio (its flow is restarts of runs, the protocol's default) gives the reference's
    section points."""
    ref = _small_bif(points=2, transient=1, first_transient=1, periods=4)
    pin = _small_bif(points=2, transient=1, first_transient=1, periods=4, engine="pinocchio")
    assert pin.engine == "pinocchio"
    for key, sec in _sections(ref).items():
        assert np.abs(np.asarray(_sections(pin)[key]) - sec).max() < 1e-6


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_goes_to_stderr_on_a_terminal_only(capsys, monkeypatch):
    sc = load_scenario(GREEN_07885)

    def sweep():
        studies.bifurcation(sc, lo=0.7884, hi=0.7885, points=2, seeds=[sc.x0], directions=("down",),
                            settings=studies.BifurcationSettings(**SHORT),
                            run=studies.SweepOptions(workers=1, progress=True))
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    sweep()
    err = terminal.getvalue()
    assert "bifurcation:" in err and "2/2 points" in err and "points/s" in err
    assert "bifurcation:" not in capsys.readouterr().out
    monkeypatch.undo()
    sweep()  # stderr is not a terminal (pytest's capture): no bar, no carriage returns
    assert "bifurcation:" not in capsys.readouterr().err


def test_a_bisection_stops_at_the_resolution_of_a_double():
    """--refine below the spacing of doubles would bisect for ever: the chain ends there."""
    from mbxval.comparisons.studies.sweeps.bifurcation import _Bisect
    a = 0.7885
    chain = _Bisect(name="b", a=a, b=float(np.nextafter(a, 1.0)), rec_a=None, task=None, tol=0.0)
    assert chain.first() is None
