"""The brute-force parameter map (mbxval map) on the real reference engine: small grids.

What a map must reproduce comes from elsewhere, never from the code under test: a direct
continuation point of the bifurcation sweep at the same parameters (the paper's blue orbit
at q1 = 0.7885, ω1 = 1, Fig. 6b), the classification of every point by its own rules (the
map without recurrence), a resumed store, another executor, the file it wrote.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mbxval.comparisons import studies
from mbxval.comparisons.cli import main
from mbxval.comparisons.report.map_figures import load_curves, map_figure
from mbxval.comparisons.runs import sweep
from mbxval.comparisons.studies.sweeps.parameter_map import MapSettings, parameter_map
from mbxval.reference import load_scenario

BLUE = "paper-q07885-blue"
#: 3 x 3 around the paper's blue point: q1 = 0.7885 and ω1 = 1 are grid values
RANGES = ((0.7865, 0.7885), (0.98, 1.02))
RES = (3, 3)


def _quiet(**kw) -> studies.SweepOptions:
    return studies.SweepOptions(progress=False, **kw)


def _map(run=None, **kw):
    return parameter_map(load_scenario(BLUE), ranges=RANGES, resolution=RES,
                         run=run or _quiet(workers=1), **kw)


@pytest.fixture(scope="module")
def base():
    return _map()


def _classes(res):
    return [[(str(k), int(p), float(i)) for k, p, i in zip(*rows)]
            for rows in zip(res.kind, res.period, res.impacts_per_period)]


def test_map_point_agrees_with_the_bifurcation_sweeps_point(base):
    sc = load_scenario(BLUE)
    i1, i2 = base.axes[0].index(0.7885), base.axes[1].index(1.0)
    # the same parameters by the bifurcation sweep's own path (run_section from the paper's
    # initial state, a long first transient): the blue orbit of Fig. 6b
    task = studies.PointTask(scenario=sc, engine="reference", options={}, param="q1",
                             value=0.7885, branch="s0-down", index=0, transient=200,
                             periods=100, exponent_periods=0,
                             classify=studies.ClassifySettings())
    direct = studies.bifurcation_point((task, list(sc.x0)))
    assert direct.kind == "periodic" and direct.period == 1
    assert base.kind[i2, i1] == "periodic" and base.period[i2, i1] == direct.period
    # a periodic orbit has a whole number of impacts per cycle: both counts are exact
    assert base.impacts_per_period[i2, i1] == direct.impacts_per_period == 4.0
    assert base.label_names[base.label[i2, i1]] == "P1, 4 impacts"
    assert base.scenario_values == (0.7885, 1.0)


def test_recurrence_gives_the_labels_of_every_point_run_by_its_own_rules(base):
    cell = MapSettings().cell
    own = _map(settings=MapSettings(cell=dataclasses.replace(cell, recurrence=False)))
    assert _classes(own) == _classes(base)
    # recognising the neighbour's attractor is what makes the map cheap
    assert base.mean_periods_per_point < own.mean_periods_per_point


def test_neighbour_start_continues_along_each_row(base):
    nb = _map(settings=MapSettings(start="neighbour"))
    first = RES[0] - 1  # a row runs along q1 decreasing: its first point starts from x0 too
    assert _classes(nb)[1][first] == _classes(base)[1][first]
    assert json.loads(nb.to_xarray().attrs["settings"])["start"] == "neighbour"
    assert set(nb.kind.ravel()) <= {"periodic", "non-periodic"}


def test_lambda1_at_the_non_periodic_points_names_their_kind():
    # q1 = 0.770, 0.771 on the paper's line: non-periodic from the paper's initial state (the
    # committed 200 x 200 map); one value of ω1 is the middle of its range
    res = parameter_map(load_scenario(BLUE), ranges=((0.770, 0.771), (0.99, 1.01)),
                        resolution=(2, 1), settings=MapSettings(exponent_periods=5),
                        run=_quiet(workers=1))
    assert res.axes[1] == (1.0,)
    lam, kind = res.lambda1[0], res.kind[0]
    for v, k in zip(lam, kind):
        # λ1 only where not periodic, and then the kind is named from it (classify's rule)
        assert (k == "periodic") == math.isnan(v)
        if k != "periodic":  # λ2 (not kept) tells chaotic from hyperchaotic
            eps = studies.ClassifySettings().chaos_eps
            assert k in ("quasi-periodic", "chaotic", "hyperchaotic")
            assert (k == "quasi-periodic") == (v < eps)
    assert not all(k == "periodic" for k in kind)


def test_resumed_store_runs_no_new_point(tmp_path, base):
    store = tmp_path / "map.jsonl"
    first = _map(run=_quiet(workers=1, store=store))
    assert first.sweep.ran == 3 and first.sweep.reused == 0  # a block of 3 per row
    again = _map(run=_quiet(workers=1, store=store, resume=True))
    assert (again.sweep.ran, again.sweep.reused) == (0, 3)
    assert _classes(again) == _classes(first) == _classes(base)
    with pytest.raises(sweep.StoreError, match="settings"):
        _map(run=_quiet(workers=1, store=store, resume=True),
             settings=MapSettings(exponent_periods=5))


def test_dask_local_cluster_gives_the_labels_of_the_process_pool(base):
    distributed = pytest.importorskip("distributed")
    pool = _map(run=_quiet(workers=2), settings=MapSettings(block=2))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        remote = _map(run=_quiet(scheduler=cluster.scheduler_address),
                      settings=MapSettings(block=2))
    assert pool.sweep.executor.startswith("local processes")
    assert remote.sweep.executor.startswith("dask")
    # labels depend on the grid only (each point knows its row neighbour's attractor), not on
    # the executor nor on the block size
    assert _classes(remote) == _classes(pool) == _classes(base)
    assert np.array_equal(remote.label, base.label)


def test_netcdf_round_trips(tmp_path, base):
    import xarray as xr
    path = base.to_netcdf(tmp_path / "map.nc")
    ds = base.to_xarray()
    with xr.open_dataset(path) as back:
        back = back.load()
    assert set(back.data_vars) == set(ds.data_vars)
    for name in ds.data_vars:
        a, b = ds[name].values, back[name].values
        if a.dtype.kind == "O":
            assert a.tolist() == b.astype(str).tolist(), name
        else:  # written and read as the same binary64 / int64 values: exact
            assert np.array_equal(a, b, equal_nan=True), name
    assert ds.attrs == back.attrs
    assert np.array_equal(back.q1.values, ds.q1.values)
    assert json.loads(back.attrs["settings"])["start"] == "paper"


def _curves_file(path, swapped=False) -> str:
    fold = {"kind": "fold", "params": ["q1", "omega1"],
            "points": [[0.7880, 0.98], [0.7883, 1.0], [0.7885, 1.02]],
            "codim2": [{"kind": "cusp", "point": [0.7883, 1.0]}]}
    ns = {"kind": "ns", "params": ["omega1", "q1"] if swapped else ["q1", "omega1"],
          "points": [[0.98, 0.787], [1.02, 0.7875]] if swapped else [[0.787, 0.98], [0.7875, 1.02]]}
    path.write_text(json.dumps({"curves": [fold, ns]}))
    return str(path)


def test_figure_renders_with_curves(tmp_path, base):
    curves = load_curves(_curves_file(tmp_path / "c.json", swapped=True), ("q1", "omega1"))
    assert curves[1]["points"][0].tolist() == [0.787, 0.98]  # put in the map's order
    assert curves[0]["codim2"][0]["point"].tolist() == [0.7883, 1.0]
    ds = base.to_xarray()
    ds["lambda1"][0, 0] = 0.01  # a second panel once some λ1 is there
    paths = map_figure(ds, tmp_path / "fig", curves=curves)
    assert [p[-3:] for p in paths] == ["png", "svg"]
    assert all((tmp_path / f"fig.{e}").stat().st_size > 1000 for e in ("png", "svg"))


def test_command_writes_map_netcdf_and_figure(tmp_path, capsys):
    curves = _curves_file(tmp_path / "c.json")
    argv = ["map", BLUE, "--range", "0.7875:0.7885", "--range2", "0.99:1.01",
            "--resolution", "2x2", "--workers", "1", "--quiet", "--store", "",
            "--out", str(tmp_path / "m.nc"), "--figure", str(tmp_path / "fig"),
            "--curves", curves, "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert sum(out["labels"].values()) == 4 and out["params"] == ["q1", "omega1"]
    assert (tmp_path / "m.nc").exists() and (tmp_path / "fig.svg").exists()


@pytest.mark.parametrize("extra, flag", [
    (["--range", "0.79:0.78"], "--range"),
    (["--range2", "a:b"], "--range2"),
    (["--resolution", "0x3"], "--resolution"),
    (["--resolution", "1000x1000"], "--resolution"),
    (["--param", "speed"], "--param"),
    (["--param2", "q1"], "--param2"),
    (["--range2", "-1:1"], "--range2"),  # ω1 must be positive: the scenario says so
    (["--curves", "missing.json", "--figure", "f"], "--curves"),
    (["--block", "0"], "--block"),
    (["--min-periods", "300"], "--min-periods"),
    (["--max-periods", "100000"], "--max-periods"),
    (["--exponent-periods", "-1"], "--exponent-periods"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
])
def test_bad_input_exits_2_with_one_line_naming_the_flag(extra, flag, capsys, tmp_path,
                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["map", BLUE, "--range", "0.78:0.7885", "--range2", "0.9:1.1", "--store", ""]
    assert main(argv + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err, err
    assert not list(tmp_path.iterdir())  # nothing ran, nothing written


def test_curves_over_other_parameters_are_refused(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"curves": [{"kind": "fold", "params": ["q1", "e"],
                                            "points": [[0.78, 1.0]]}]}))
    with pytest.raises(ValueError, match=r"curves\[0\]\.params"):
        load_curves(path, ("q1", "omega1"))
