"""Every command gets the same tolerances for the same engine, options and case: `compare`,
`check`, `report` and `tolerances` all derive them through one function from the same laws."""
import json

from mbxval.comparisons.analysis.derivation import ACCURACY_FIELDS
from mbxval.comparisons.cli import main

PROFILE = """
description = "one case, one engine at a setting of its own"

[options]
pinocchio = { rtol = 1e-9, atol = 1e-11 }

[[check]]
name = "free"
scenario = "smooth"
set = ["run.t_end=6"]
engines = ["pinocchio"]
lambda1 = "none"
"""
FIELDS = (*ACCURACY_FIELDS, "match_window", "impact_exclusion", "impact_speed_floor")


def _tolerances(pair):
    return {k: pair["tolerances"][k] for k in FIELDS}


def test_compare_check_report_and_tolerances_agree(tmp_path, capsys):
    prof = tmp_path / "one.toml"
    prof.write_text(PROFILE)
    assert main(["check", "--profile", str(prof), "--json", "--out", str(tmp_path / "c"), "--workers", "1"]) == 0
    check = json.loads(capsys.readouterr().out)["comparisons"][0]["pairs"][0]
    assert main(["compare", "smooth", "--set", "run.t_end=6", "--engines", "pinocchio", "--lambda1", "none",
                 "--profile", str(prof), "--json", "--out", str(tmp_path / "m"), "--workers", "1"]) == 0
    compare = json.loads(capsys.readouterr().out)["pairs"][0]
    assert main(["report", "smooth", "--profile", str(prof), "--no-crosscheck", "--no-spectra", "--json",
                 "--out", str(tmp_path / "r"), "--workers", "1"]) == 0
    report = json.loads(capsys.readouterr().out)["scenarios"][0]["pairs"][0]
    assert main(["tolerances", "smooth", "--set", "run.t_end=6", "--engine", "pinocchio", "--profile", str(prof),
                 "--json"]) == 0
    tolerances = json.loads(capsys.readouterr().out)
    expected = _tolerances(check)
    assert _tolerances(compare) == expected
    assert _tolerances(report) == expected
    assert {k: tolerances["tolerances"][k] for k in FIELDS} == expected
    # and they are the law's, at the profile's rtol = 1e-9
    law = tolerances["derivations"]["state_tol"]
    assert law["kind"] == "law" and law["terms"][0]["value"] == 1e-9
