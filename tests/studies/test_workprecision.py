"""The work-precision study (mbxval workprecision) on tiny matrices: convergence orders measured
against the converged reference, the penalty wall's k^(-1/2), the NetCDF dataset, the
recommendation logic, the JSON of the command."""
from __future__ import annotations

import json
import math

import pytest

from mbxval.comparisons.cli import main
from mbxval.comparisons.studies import (
    Line,
    Plan,
    SweepOptions,
    WorkPrecisionSettings,
    recommend,
    workprecision,
)

_H = lambda *ns: tuple(2 * math.pi / n for n in ns)  # noqa: E731
SMOOTH = {"smooth": Plan("smooth", t_end=20.0, t_state=20.0, primary="state")}


def _study(lines, plans, tmp_path, **kw):
    settings = WorkPrecisionSettings(lines=tuple(lines), plans=plans, min_cpu=0.01, max_repeats=5, **kw)
    return workprecision(settings, run=SweepOptions(workers=1, store=None, progress=False))


def _orders(res):
    return {(o["engine"], o["line"]): o for o in res.orders}


@pytest.mark.tight
def test_smooth_orders_match_theory_within_their_fit_error(tmp_path):
    # RK4 4, DOPRI5 with fixed steps 5 (the reference's DOPRI5 with h0 = hmax = h and tolerances
    # that accept every step), MuJoCo's semi-implicit Euler 1, in the asymptotic range, each
    # against the yardstick (reference DOPRI5, rtol 1e-13) whose floor is far below
    lines = [Line("reference", "rk4", "steps_per_period", (1000, 2000, 4000),
                  fixed={"integrator": "rk4"}, scenarios=("smooth",), expected=4.0),
             Line("reference", "dopri5-fixed", "h", _H(200, 400, 800), fixed={"integrator": "dopri5"},
                  scenarios=("smooth",), expected=5.0)]
    from mbxval.engines import unavailable_reason
    if unavailable_reason("mujoco") is None:
        lines.append(Line("mujoco", "euler", "timestep", _H(1000, 2000, 4000),
                          fixed={"integrator": "euler"}, scenarios=("smooth",), expected=1.0))
    res = _study(lines, SMOOTH, tmp_path)
    floor = res.floors["smooth"]["state"]
    # the yardstick converged: its floor (rtol 1e-12 against 1e-13) is below every point's error
    # by the calibration's FLOOR_FACTOR (a point within it would measure round-off, not the law)
    from mbxval.comparisons.analysis.calibration import FLOOR_FACTOR
    smallest = min(min(o["errors"]) for o in res.orders)
    assert FLOOR_FACTOR * floor <= smallest, (floor, smallest)
    checks = res.to_dict()["checks"]
    assert checks["yardstick_converged"] == {"smooth": True} and not checks["mismatches"]
    orders = _orders(res)
    for line in lines:
        o = orders[(line.engine, line.label)]
        assert o["points"] == len(line.values), o  # every point above the floor, below the cap
        assert math.isfinite(o["order_ci95"])
        assert abs(o["order"] - line.expected) <= o["order_ci95"], o
        assert o["matches"] is True


def test_penalty_wall_converges_like_k_to_the_minus_half(tmp_path):
    # exudyn-penalty's impact times over the first three impacts of the blue orbit against the
    # rigid reference: the contact lasts π/2 sqrt(m*/k) (1 + 1/e), so the error ~ k^(-1/2)
    pytest.importorskip("exudyn")
    plans = {"paper-q07885-blue": Plan("paper-q07885-blue", t_end=8.0, t_state=8.0, n_impacts=3)}
    line = Line("exudyn-penalty", "dopri5", "stiffness", (1e4, 1e5, 1e6, 1e7),
                scenarios=("paper-q07885-blue",), expected=-0.5, order_scenario="paper-q07885-blue")
    res = _study([line], plans, tmp_path)
    o = _orders(res)[("exudyn-penalty", "dopri5")]
    assert o["points"] == 4 and o["axis"] == "k"
    assert abs(o["order"] - (-0.5)) <= 0.05, o   # the acceptance: within 0.05
    # the rigid-wall limit is approached: the stiffest wall's impact times are the closest
    assert o["errors"] == sorted(o["errors"], reverse=True)


@pytest.mark.tight
def test_netcdf_opens_with_the_configuration_coordinates(tmp_path):
    xr = pytest.importorskip("xarray")
    lines = [Line("reference", "rk4", "steps_per_period", (250, 500), fixed={"integrator": "rk4"},
                  scenarios=("smooth",)),
             Line("reference", "dopri5", "rtol", (1e-6, 1e-9), fixed={"integrator": "dopri5"},
                  scenarios=("smooth",))]
    res = _study(lines, SMOOTH, tmp_path)
    summary = res.write(tmp_path / "out")
    with xr.open_dataset(summary["netcdf"]) as ds:
        assert ds.sizes["config"] == 4
        for name in ("engine", "scenario", "integrator", "line", "axis", "axis_value",
                     "steps_per_period", "rtol", "metric"):
            assert name in ds.coords, name
        assert list(ds["engine"].values) == ["reference"] * 4
        sel = ds.where(ds["line"] == "rk4", drop=True)
        assert sorted(sel["steps_per_period"].values.tolist()) == [250.0, 500.0]
        state = ds["error"].sel(metric="state").values
        # errors, not garbage: positive, and smaller at the finer setting of each line
        assert all(v > 0 for v in state)
        for line, coord, finer in (("rk4", "steps_per_period", 500.0), ("dopri5", "rtol", 1e-9)):
            rows = [i for i in range(len(state)) if str(ds["line"].values[i]) == line]
            fine = [i for i in rows if float(ds[coord].values[i]) == finer]
            assert len(fine) == 1 and all(state[fine[0]] < state[i] for i in rows if i != fine[0]), line
        assert (ds["cpu_per_time_unit"].values > 0).all()
        # the yardstick's floor below every error by the calibration's FLOOR_FACTOR
        from mbxval.comparisons.analysis.calibration import FLOOR_FACTOR
        assert FLOOR_FACTOR * float(ds["floor"].sel(floor_scenario="smooth", metric="state")) <= state.min()
        # round trip: the file holds the errors and costs of the JSON rows, configuration by configuration
        for i, r in enumerate(res.rows):
            assert float(ds["error"].sel(metric="state").values[i]) == r["errors"]["state"]
            assert float(ds["cpu_per_time_unit"].values[i]) == r["cpu_per_time_unit"]
            assert str(ds["line"].values[i]) == r["line"]


def _row(engine, line, err, cost, status="SUCCESS", scenario="s"):
    return {"kind": "run", "scenario": scenario, "engine": engine, "line": line, "status": status,
            "settings": {"line": line}, "cpu_per_time_unit": cost,
            "errors": {"impact_time": err, "state": err}}


def test_recommendation_is_the_cheapest_reaching_eps_or_cannot_with_the_floor():
    rows = [_row("a", "fine", 1e-7, 5.0), _row("a", "coarse", 1e-3, 1.0), _row("a", "mid", 1e-5, 2.0),
            _row("a", "cheap-but-stopped", 1e-9, 0.1, status="IMPACT_ACCUMULATION"),
            _row("b", "soft", 3e-3, 0.5), _row("b", "softer", 2e-2, 0.2),
            _row("c", "chatter", math.inf, 0.1)]
    recs = {(r["engine"], r["epsilon"]): r for r in recommend(rows, (1e-2, 1e-4, 1e-6, 1e-8))}
    assert recs[("a", 1e-2)]["line"] == "coarse" and recs[("a", 1e-2)]["cpu_per_time_unit"] == 1.0
    assert recs[("a", 1e-4)]["line"] == "mid"
    assert recs[("a", 1e-6)]["line"] == "fine"
    # a run that stopped does not count as reaching ε; its error is the floor it showed
    a8 = recs[("a", 1e-8)]
    assert not a8["reached"] and a8["floor"] == 1e-9 and a8["reason"] == "floor"
    assert recs[("b", 1e-2)]["line"] == "soft"  # the cheaper one (0.2) does not reach 1e-2
    b4 = recs[("b", 1e-4)]
    assert not b4["reached"] and b4["floor"] == 3e-3 and b4["best_line"] == "soft"
    c2 = recs[("c", 1e-2)]
    assert not c2["reached"] and math.isinf(c2["floor"]) and "reproduced" in c2["reason"]


def test_json_of_the_command(tmp_path, capsys):
    out = tmp_path / "wp"
    code = main(["workprecision", "--quick", "--engines", "reference", "--scenarios",
                 "smooth,paper-q07885-blue", "--out", str(out), "--store", str(tmp_path / "s.jsonl"),
                 "--workers", "1", "--quiet", "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["netcdf"] == str(out / "workprecision.nc") and (out / "workprecision.nc").is_file()
    assert (out / "summary.json").is_file() and (out / "wp-blue.png").is_file()
    assert (out / "wp-blue.svg").is_file()
    c = data["configurations"][0]
    for key in ("engine", "scenario", "settings", "cpu_per_time_unit", "errors"):
        assert key in c
    for key in ("state", "impact_time", "restitution", "contact_start", "energy", "penetration"):
        assert key in c["errors"]
    blue = [c for c in data["configurations"] if c["scenario"] == "paper-q07885-blue"]
    assert blue and all(c["errors"]["impact_time"] is not None for c in blue)
    o = data["orders"][0]
    for key in ("engine", "scenario", "axis", "order", "order_stderr"):
        assert key in o
    recs = data["recommendations"]
    assert {r["epsilon"] for r in recs} == {1e-2, 1e-4, 1e-6, 1e-8}
    for r in recs:
        for key in ("epsilon", "engine", "settings", "cpu_per_time_unit"):
            assert key in r
    # the reference reaches 1e-8 on the blue orbit (its floor is ~1e-12)
    assert all(r["reached"] for r in recs if r["scenario"] == "paper-q07885-blue")
    assert all(data["checks"]["yardstick_converged"].values())
    # the HTML report's section reads the folder (it never runs the study)
    from mbxval.comparisons.report.build import workprecision_results
    from mbxval.comparisons.report.html import _workprecision_section
    wp = workprecision_results(out)
    assert wp is not None and len(wp["figures"]) >= 3
    html = _workprecision_section(wp)
    assert "Engine choice: work-precision" in html and "ε = 1e-08" in html and html.count("<img") == len(wp["figures"])
    # a second run into the same store is refused before any work unless --resume / --overwrite
    argv = ["workprecision", "--quick", "--engines", "reference", "--scenarios", "smooth,paper-q07885-blue",
            "--out", str(out), "--store", str(tmp_path / "s.jsonl"), "--workers", "1", "--quiet"]
    assert main(argv) == 2
    assert "--store" in capsys.readouterr().err
    assert main(argv + ["--resume", "--json"]) == 0  # every run from the store
    again = json.loads(capsys.readouterr().out)
    assert again["stats"]["reused"] == len(again["configurations"]) + 2  # + the floor runs
    assert [c["errors"] for c in again["configurations"]] == [c["errors"] for c in data["configurations"]]


def test_bad_flags_are_refused_before_work(tmp_path, capsys):
    assert main(["workprecision", "--scenarios", "nope", "--out", str(tmp_path)]) == 2
    assert "--scenarios" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["workprecision", "--quick", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["workprecision", "--run-limit", "-1"]) == 2
    capsys.readouterr()
    assert main(["workprecision", "--resume", "--overwrite", "--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["workprecision", "--kinds", "runs", "--out", str(tmp_path)]) == 2
    assert "--kinds" in capsys.readouterr().err
    assert main(["workprecision", "--quick", "--kinds", "dynamics", "--out", str(tmp_path)]) == 2
    assert "full study" in capsys.readouterr().err
    # an engine without a configuration on the chosen scenario: refused, naming --engines
    assert main(["workprecision", "--quick", "--engines", "exudyn-penalty", "--scenarios", "smooth",
                 "--out", str(tmp_path)]) == 2
    assert "--engines" in capsys.readouterr().err


def test_dynamics_metric_is_the_transitions_distance_from_the_yardsticks(tmp_path):
    """The dynamics metric (issue #21): blue's Neimark-Sacker point located on the reference's
    fixed-step DOPRI5 at two steps, against the reference at its defaults (the yardstick of
    the transition).  The error is |value - yardstick| exactly, and refining the step moves the
    transition toward the yardstick's: the coarse step's error exceeds the fine step's by more
    than both locations' floors (their precisions, ~1e-12 at dynamics_tol 1e-11, against
    2e-7 and 3e-8 measured at N = 80 and 100 steps per period: DOPRI5's O(h^5) is 3x apart
    at these steps).  Only dynamics configurations run (kinds), the README gets their table
    and the orders their fit."""
    P = 2 * math.pi / 1.0
    plans = {"paper-q07885-blue": Plan("paper-q07885-blue", t_end=5.0, t_state=5.0, n_impacts=2,
                                       transition="blue NS")}
    line = Line("reference", "dopri5-fixed", "h", (P / 80, P / 100), dynamics=(P / 80, P / 100))
    res = _study([line], plans, tmp_path, kinds=("dynamics",), dynamics_tol=1e-11)
    rows = res.rows
    assert [r["kind"] for r in rows] == ["dynamics", "dynamics"]
    ref = res.floors["paper-q07885-blue"]["dynamics_yardstick"]
    assert ref["status"] == "SUCCESS" and ref["precision"] <= 1e-11
    for r in rows:
        assert r["status"] == "SUCCESS", r["message"]
        d = r["details"]
        assert r["errors"]["dynamics"] == abs(d["value"] - ref["value"])
        assert d["floor"] == d["precision"] + ref["precision"]
        assert math.isnan(r["errors"]["impact_time"])
    coarse, fine = sorted(rows, key=lambda r: -r["axis_value"])
    assert coarse["errors"]["dynamics"] - fine["errors"]["dynamics"] > (
        coarse["details"]["floor"] + fine["details"]["floor"])
    o = next(o for o in res.orders if o.get("metric") == "dynamics")
    assert o["transition"] == "blue NS" and len(o["errors"]) == 2 and o["order"] > 0
    summary = res.write(tmp_path / "out")
    text = (tmp_path / "out" / "README.md").read_text()
    assert "Transitions located (the dynamics metric)" in text and "blue NS" in text
    assert summary["pareto"]["paper-q07885-blue"]["dynamics"]
