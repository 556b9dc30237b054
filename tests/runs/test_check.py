"""`mbxval check`: profiles validate, the gate passes on agreeing engines and fails on a perturbed one."""
import json
import xml.etree.ElementTree as ET

import pytest

from mbxval.comparisons.cli import main
from mbxval.comparisons.runs.profiles import PROFILE_DIR, load_profile, select_engines
from mbxval.engines import ENGINES

# two quick checks on real engines: a physical inelastic-wall case and a smooth non-dimensional one
PROFILE = """
description = "test profile"
timeout = 120

[tolerances]
alpha = 0.01

[[check]]
name = "walls"
scenario = "unequal-rods"
set = ["run.t_end=3"]
engines = ["pinocchio"]

[[check]]
name = "free"
scenario = "smooth"
set = ["run.t_end=6"]
engines = ["pinocchio"]
lambda1 = "none"
"""


@pytest.fixture
def profile(tmp_path):
    p = tmp_path / "quick.toml"
    p.write_text(PROFILE)
    return p


def junit(path):
    root = ET.parse(path).getroot()
    cases = {f"{c.get('classname')}/{c.get('name')}": c for c in root.iter("testcase")}
    return root, cases


def test_gate_passes_and_writes_junit(tmp_path, profile, capsys):
    xml = tmp_path / "out.xml"
    rc = main(["check", "--profile", str(profile), "--junit", str(xml), "--out", str(tmp_path / "res"),
               "--workers", "2"])
    out = capsys.readouterr().out.splitlines()
    assert rc == 0
    assert out[0].startswith("PASS  walls/pinocchio") and out[1].startswith("PASS  free/pinocchio")
    assert out[-1].startswith("PASSED")
    root, cases = junit(xml)
    assert root.get("tests") == "2" and root.get("failures") == "0"
    assert set(cases) == {"mbxval.check.walls/pinocchio", "mbxval.check.free/pinocchio"}
    assert all(c.find("failure") is None for c in cases.values())
    data = json.loads((tmp_path / "res" / "check.json").read_text())
    assert data["passed"] and [c["check"] for c in data["checks"]] == ["walls", "free"]
    assert (tmp_path / "res" / "walls" / "pinocchio.npz").is_file()
    assert (tmp_path / "res" / "walls" / "scenario.toml").is_file()


def test_gate_fails_on_a_perturbed_engine(tmp_path, profile, capsys):
    xml = tmp_path / "out.xml"
    rc = main(["check", "--profile", str(profile), "--junit", str(xml), "--out", str(tmp_path / "res"),
               "--perturb", "pinocchio:wall.restitution=0.9", "--workers", "2"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "FAIL  walls/pinocchio" in out and "[perturbed: wall.restitution=0.9]" in out
    assert "PASS  free/pinocchio" in out          # a non-dimensional scenario has no wall.* key
    root, cases = junit(xml)
    assert root.get("failures") == "1"
    failure = cases["mbxval.check.walls/pinocchio"].find("failure")
    assert failure is not None and "error" in failure.get("message")
    assert cases["mbxval.check.free/pinocchio"].find("failure") is None
    props = {p.get("name"): p.get("value") for p in root.iter("property")}
    assert props["perturbed"] == "pinocchio:wall.restitution=0.9"


def test_a_perturbation_that_applies_nowhere_is_an_error(profile, capsys):
    assert main(["check", "--profile", str(profile), "--perturb", "exudyn-penalty:wall.restitution=0.9"]) == 2
    assert "applies to no check" in capsys.readouterr().err


@pytest.mark.parametrize("edit,match", [
    (lambda s: s.replace('description = "test profile"', 'colour = "red"'), r"profile.colour: unknown key"),
    (lambda s: s.replace('engines = ["pinocchio"]\nlambda1', 'engines = ["pinochio"]\nlambda1'),
     r"check\[1\].engines: unknown engine 'pinochio'"),
    (lambda s: s.replace("alpha = 0.01", "alpha = -1"), r"tolerances.alpha: must be positive"),
    (lambda s: s.replace("alpha = 0.01", "state_tol = 1e-5"), r"tolerances.state_tol: derived from the engines' error laws"),
    (lambda s: s + 'by_hand = { state_tol = { value = 1e-5 } }\n', r"check\[1\].by_hand.state_tol.why: state why"),
    (lambda s: s.replace('scenario = "smooth"', 'scenario = "smoth"'), r"check\[1\].scenario: 'smoth' is not"),
    (lambda s: s.replace('name = "free"', 'name = "walls"'), r"check\[1\].name: 'walls' is repeated"),
    (lambda s: s.replace('lambda1 = "none"', 'lambda1 = "big"'), r"check\[1\].lambda1: expected a number"),
    (lambda s: s + '\n[[override]]\nwhen = {colour = "red"}\n', r"profile.override: unknown key"),
])
def test_profile_errors_name_the_key(tmp_path, edit, match):
    p = tmp_path / "bad.toml"
    p.write_text(edit(PROFILE))
    with pytest.raises(ValueError, match=match):
        load_profile(str(p))


def test_builtin_profiles_are_valid_and_documented():
    for name in ("ci", "full", "paper"):
        prof = load_profile(name)
        assert prof.description and prof.checks
        for c in prof.checks:
            assert c.engines, f"{name}/{c.name}: no engine left"
            assert set(c.engines) <= set(ENGINES)
        text = (PROFILE_DIR / f"{name}.toml").read_text()
        assert text.lstrip().startswith("#"), f"{name}.toml starts with its documentation"
        # tolerances are derived, never set in a built-in profile (a by_hand entry needs its reason)
        assert not any(c.by_hand for c in prof.checks), f"{name}: a tolerance set by hand"
    with pytest.raises(ValueError, match="not a built-in profile"):
        load_profile("nightly")


def test_engines_are_selected_by_capability():
    assert select_engines(list(ENGINES), {"contact": "penalty"}) == ["exudyn-penalty"]
    both = select_engines(list(ENGINES), {"persistent_contact": True})
    assert "pinocchio" in both and "exudyn-penalty" not in both
    assert select_engines(["pinocchio"], {"coordinates": "redundant"}) == []


def test_check_json_output(tmp_path, profile, capsys):
    rc = main(["check", "--profile", str(profile), "--only", "free", "--json", "--out", str(tmp_path / "r"),
               "--workers", "1"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["passed"] and d["profile"] == "quick"
    assert [c["check"] for c in d["checks"]] == ["free"]
    assert d["comparisons"][0]["pairs"][0]["horizon"] == pytest.approx(d["comparisons"][0]["t_end"])
    assert main(["check", "--profile", str(profile), "--only", "nope"]) == 2
