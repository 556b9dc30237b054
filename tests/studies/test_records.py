"""The studies' typed records: their JSON form is what a store holds and gives them back."""
from __future__ import annotations

import json

from mbxval.comparisons import studies
from mbxval.comparisons.runs.results_folder import jsonable
from mbxval.reference import load_scenario

GREEN_07885 = "paper-q07885-green"

#: the keys of today's JSON records (stores, figures and --json read them)
POINT_KEYS = {"value", "branch", "index", "status", "message", "section", "impacts_per_period",
              "exponents", "kind", "period", "how", "residual", "carry", "wall_time"}
CELL_KEYS = {"feasible", "kind", "period", "how", "residual", "impacts_per_period", "cycle",
             "periods_run", "x_final", "status", "wall_time"}


def _through_json(d: dict) -> dict:
    return json.loads(json.dumps(jsonable(d)))


def test_records_round_trip_through_their_json_form():
    sc = load_scenario(GREEN_07885)
    x0 = tuple(float(v) for v in sc.x0)
    point = studies.PointTask(scenario=sc, engine="reference", options={}, param="q1",
                              value=0.7885, branch="s0-down", index=0, transient=2, periods=12,
                              exponent_periods=0, classify=studies.ClassifySettings())
    ran = studies.bifurcation_point((point, list(x0)))
    assert ran.ok and ran.kind == "periodic" and set(ran.to_dict()) == POINT_KEYS
    # a point that never ran (its start penetrates the wall) has no classification keys
    never = studies.bifurcation_point((point, [0.0] * 6))
    assert never.kind == "failed" and "Eq. 36" in never.message
    assert set(never.to_dict()) == POINT_KEYS - {"how", "residual"}
    for rec in (ran, never):
        assert studies.BifurcationPoint.from_dict(_through_json(rec.to_dict())) == rec
    cells = [studies.basin_cell(studies.CellTask(scenario=sc, x0=x, settings=studies.BasinSettings(
        max_periods=80))) for x in (x0, (0.0,) * 6)]
    assert [c.status for c in cells] == ["ok", "infeasible"]
    assert set(cells[0].to_dict()) == CELL_KEYS
    assert set(cells[1].to_dict()) == {"feasible", "kind", "status"}
    for c in cells:
        assert studies.BasinCell.from_dict(_through_json(c.to_dict())) == c
    # non-finite exponents are written as strings and read back as numbers
    inf = studies.BifurcationPoint(value=0.1, branch="b", index=0, exponents=(float("-inf"), 0.0))
    back = studies.BifurcationPoint.from_dict(_through_json(inf.to_dict()))
    assert back == inf and back.exponents[0] == float("-inf")
