"""`mbxval calibrate` and `mbxval tolerances`: the calibration file a tolerance is derived from,
written by one command and read by every other."""
import json
import math

import numpy as np

from mbxval.comparisons.analysis.calibration import case_key, load_calibration
from mbxval.comparisons.analysis.derivation import FLOOR_SAFETY, SAFETY
from mbxval.comparisons.cli import main
from mbxval.engines import make_engine
from mbxval.reference import load_scenario

PROFILE = """
description = "one short case"

[[check]]
name = "free"
scenario = "smooth"
set = ["run.t_end=3"]
engines = ["pinocchio"]
lambda1 = "none"
"""


def test_calibrate_writes_the_laws_and_tolerances_reads_them(tmp_path, capsys, monkeypatch):
    prof = tmp_path / "one.toml"
    prof.write_text(PROFILE)
    out = tmp_path / "cal.json"
    assert main(["calibrate", "--profile", str(prof), "--out", str(out), "--workers", "1", "--json"]) == 0
    capsys.readouterr()
    cal = load_calibration(out)
    key = case_key("smooth", ["run.t_end=3"])
    case = cal.case(key)
    assert case["facts"]["impacts"] == 0 and set(case["engines"]) == {"reference", "pinocchio"}
    assert cal.data["generated"]["versions"]["numpy"] == np.__version__
    sc = load_scenario("smooth", ["run.t_end=3"])
    for engine in ("reference", "pinocchio"):
        law = make_engine(engine, sc).error_law()
        points = case["engines"][engine][law.line]["points"]
        # the ladder around the law's own setting, each point a run that reproduced the case
        assert sorted(p["value"] for p in points) == sorted(law.value_of(law.options_at(v))
                                                           for v in law.ladder_values())
        assert all(p["ok"] and p["errors"]["state"] > 0 for p in points)
        fit = cal.fit(key, engine, law.line, "state")
        assert fit.constant is not None
        assert all(fit.predict(v) >= e * (1 - 1e-12) for v, e in fit.points)   # the law bounds them
    curve = case["floor"]["state"]
    assert np.all(np.diff(curve["max"]) >= 0) and curve["max"][-1] >= 0.0   # a running maximum
    # `mbxval tolerances` reads the file: nothing is calibrated anew, and its state tolerance is the
    # law's (SAFETY × the two laws at their settings + FLOOR_SAFETY × the floor)
    monkeypatch.setenv("MBXVAL_CALIBRATION", str(out))
    assert main(["tolerances", "smooth", "--set", "run.t_end=3", "--engine", "pinocchio", "--profile", str(prof),
                 "--json"]) == 0
    got = capsys.readouterr()
    assert "calibrating" not in got.err
    d = json.loads(got.out)
    terms = d["derivations"]["state_tol"]["terms"]
    floor = d["derivations"]["state_tol"]["floor"]["value"]
    expected = SAFETY * sum(t["contribution"] for t in terms) + FLOOR_SAFETY * floor
    assert math.isclose(d["tolerances"]["state_tol"], expected, rel_tol=1e-12)
    assert {t["engine"] for t in terms} == {"reference", "pinocchio"}
    assert main(["tolerances", "smooth", "--set", "run.t_end=3", "--engine", "pinocchio", "--profile", str(prof)]) == 0
    text = capsys.readouterr().out
    assert "state_tol" in text and "[law]" in text and "C = " in text and "fitted order" in text
