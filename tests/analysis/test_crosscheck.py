"""`mbxval crosscheck`: Pinocchio vs the reference model on identical and unequal rods."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mbxval.comparisons import cli
from mbxval.comparisons.analysis.crosscheck import (TOLERANCES, _external, parameter_sets,
                                           pinocchio_checks, run_crosscheck)

KEYS = {"name", "max_abs_error", "max_rel_error", "tolerance", "passed", "states", "rods"}


@pytest.fixture(scope="module")
def result():
    return run_crosscheck(n_states=40, seed=1)


def test_crosscheck_passes_on_both_rod_sets(result):
    checks = result["checks"]
    assert result["passed"], [c for c in checks if not c["passed"]]
    pin = [c for c in checks if c["name"].startswith("pinocchio:")]
    assert {c["rods"] for c in pin} == {"identical", "unequal"}
    assert len(pin) == 3 * len(TOLERANCES)
    for c in checks:
        assert KEYS <= set(c)
        assert c["rods"] in ("identical", "unequal")
    for c in pin:
        assert c["states"] == 40
        assert 0.0 <= c["max_rel_error"] <= c["tolerance"] <= 1e-12
    # the generic-Lagrangian checks are part of the run when that module exists
    assert any(c["name"].startswith("lagrangian") for c in checks) or result["notes"]


def test_unequal_sets_really_differ():
    """The unequal sets break every identity of identical rods (so misprints show)."""
    sets = {name: ph for name, _, ph in parameter_sets()}
    for name in ("unequal-rods", "lopsided"):
        ph = sets[name]
        assert len(set(ph.mass)) == 3 and len(set(ph.length)) == 3
        assert all(abs(e - l / 2) > 1e-3 for e, l in zip(ph.com, ph.length))


@pytest.mark.parametrize("change", ["swap masses", "gravity", "com"])
def test_a_wrong_model_fails(change):
    name, rods, ph = parameter_sets()[1]
    if change == "swap masses":
        wrong = ph.replace(mass=(ph.mass[1], ph.mass[0], ph.mass[2]))
        failing = "CRBA mass matrix"
    elif change == "gravity":
        wrong = ph.replace(gravity=ph.gravity * (1 + 1e-9))
        failing = "generalized gravity"
    else:
        wrong = ph.replace(com=(ph.com[0], ph.com[1], ph.com[2] * 1.01))
        failing = "CRBA mass matrix"
    checks = pinocchio_checks(ph, name, rods, np.random.default_rng(0), 10, build_from=wrong)
    bad = {c["name"] for c in checks if not c["passed"]}
    assert any(failing in n for n in bad), bad
    good = pinocchio_checks(ph, name, rods, np.random.default_rng(0), 10)
    assert all(c["passed"] for c in good)


def test_missing_module_is_a_note_but_a_broken_one_fails(tmp_path, monkeypatch):
    notes = []
    rng = np.random.default_rng(0)
    assert _external("mbxval.engines.not_written_yet", "future", rng, 5, notes) == []
    assert notes and "does not exist yet" in notes[0]
    (tmp_path / "broken_checks_mod.py").write_text("import no_such_library_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = _external("broken_checks_mod", "exudyn", rng, 5, [])
    assert len(out) == 1 and not out[0]["passed"]
    assert out[0]["name"].startswith("exudyn: unavailable (") and "no_such_library_xyz" in out[0]["name"]
    (tmp_path / "raising_checks_mod.py").write_text(
        "def crosscheck_checks(rng, n_states):\n    raise RuntimeError('boom')\n")
    out = _external("raising_checks_mod", "exudyn", rng, 5, [])
    assert not out[0]["passed"] and "boom" in out[0]["name"]


def test_cli_json(capsys, monkeypatch):
    import mbxval.comparisons.analysis.crosscheck as cc
    monkeypatch.setattr(cc, "_external", lambda *a, **k: [])  # keep the CLI test fast
    code = cli.main(["crosscheck", "--json", "--states", "5", "--seed", "3"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["passed"] is True
    assert all(KEYS <= set(c) for c in out["checks"]) and out["checks"]


def test_cli_table_and_failure_exit(capsys, monkeypatch):
    import mbxval.comparisons.analysis.crosscheck as cc
    failing = {"name": "fake: always fails", "max_abs_error": 1.0, "max_rel_error": 1.0,
               "tolerance": 1e-12, "passed": False, "states": 1, "rods": "unequal"}
    monkeypatch.setattr(cc, "_external", lambda *a, **k: [failing])
    code = cli.main(["crosscheck", "--states", "3"])
    text = capsys.readouterr().out
    assert code == 1
    assert "fake: always fails" in text and "FAILED" in text


def test_bad_states(capsys):
    assert cli.main(["crosscheck", "--states", "0"]) == 2
    assert "--states" in capsys.readouterr().err
    with pytest.raises(ValueError, match="states"):
        run_crosscheck(n_states=0)
