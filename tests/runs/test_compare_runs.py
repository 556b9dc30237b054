"""`mbxval compare` end to end: jobs in worker processes, perturbations, capability-matched
tolerances, the results store, the command's JSON and exit codes."""
import json

import numpy as np
import pytest
from constructed_results import impact, result  # tests/, on pytest's pythonpath

from mbxval.comparisons.cli import main
from mbxval.comparisons.cli._common import parse_perturbations
from mbxval.comparisons.runs.compare import perturb_scenario, run_scenario
from mbxval.comparisons.runs.jobs import Job, run_jobs
from mbxval.comparisons.runs.results_folder import load_result, load_run, save_result
from mbxval.reference import load_scenario
from mbxval.reference.results import ContactPhase, Status

# ------------------------------------------------------------- perturbation --

def test_perturbation_parsing_and_application():
    assert parse_perturbations(["pinocchio:wall.restitution=0.9"]) == {"pinocchio": ["wall.restitution=0.9"]}
    with pytest.raises(ValueError, match="expected ENGINE:KEY=VALUE"):
        parse_perturbations(["pinocchio"])
    with pytest.raises(ValueError, match="unknown engine 'pinochio'"):
        parse_perturbations(["pinochio:wall.restitution=0.9"])
    phys = load_scenario("unequal-rods")
    new = perturb_scenario(phys, ["wall.restitution=0.9"])
    assert new.params.e == 0.9 and phys.params.e == 0.8
    nd = load_scenario("impacting-periodic")
    assert perturb_scenario(nd, ["nondimensional.e=0.9"]).params.e == 0.9
    with pytest.raises(ValueError, match="does not apply to scenario 'impacting-periodic'"):
        perturb_scenario(nd, ["wall.restitution=0.9"])
    assert perturb_scenario(nd, ["wall.restitution=0.9"], strict=False) is None
    with pytest.raises(ValueError, match="changes nothing"):
        perturb_scenario(nd, ["nondimensional.e=1.0"])


# ------------------------------------------------------- store round trip --

def test_result_round_trip_through_json_and_npz(tmp_path):
    t = np.linspace(0, 1, 11)
    r = result(t, np.random.default_rng(1).normal(size=(11, 6)), impacts=[impact(0.5, 2)],
               contacts=[ContactPhase(0.6, 0.7, 3)], engine="x")
    save_result(tmp_path, r)
    back = load_result(tmp_path, "x")
    assert np.array_equal(back.t, r.t) and np.array_equal(back.x, r.x)
    assert back.impacts[0].constraint == 2 and np.array_equal(back.impacts[0].dpsi_minus, r.impacts[0].dpsi_minus)
    assert back.contacts == r.contacts and back.status is Status.SUCCESS


# ---------------------------------------------------------------- end to end --

def test_real_engines_agree_and_a_perturbed_one_is_caught():
    sc = load_scenario("unequal-rods", ["run.t_end=4"])              # 4 s: a few impacts, e = 0.8
    sets = ["run.t_end=4"]
    good = run_scenario(sc, ["pinocchio"], sets=sets, workers=1, progress=False)
    d = good.to_dict()
    pair = d["pairs"][0]
    assert d["passed"] and pair["passed"], pair["reasons"]
    assert pair["impacts_matched"] == pair["impacts_reference"] == pair["impacts_reference_in_horizon"] > 0
    der = pair["derivation"]["derivations"]
    assert der["state_tol"]["kind"] == der["impact_time_tol"]["kind"] == "law"   # derived, not set
    bad = run_scenario(sc, ["pinocchio"], sets=sets, workers=1, progress=False,
                       perturb={"pinocchio": ["wall.restitution=0.9"]})
    pair = bad.to_dict()["pairs"][0]
    assert not pair["passed"] and pair["max_state_error"] > 1e-2
    assert pair["first_divergence"] is not None
    assert bad.to_dict()["runs"]["pinocchio"]["perturbed"] == ["wall.restitution=0.9"]


def test_compare_command_json_and_results_folder(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["compare", "smooth", "--set", "run.t_end=8", "--engines", "pinocchio", "--json",
               "--out", str(out), "--workers", "1"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["passed"]
    assert d["scenario"] == "smooth" and d["engines"] == ["reference", "pinocchio"]
    keys = {"engine", "reference", "max_state_error", "horizon", "impacts_matched", "impacts_missed",
            "impacts_spurious", "max_impact_time_error", "spectrum_max_sigma", "passed"}
    assert keys <= set(d["pairs"][0]) and d["pairs"][0]["reference"] == "reference"
    assert d["pairs"][0]["spectrum_max_sigma"] is None
    summary, results = load_run(out)
    assert set(results) == {"reference", "pinocchio"}
    assert summary["provenance"]["versions"]["numpy"] == np.__version__
    assert (out / "scenario.toml").read_text().count("t_end = 8") == 1
    assert results["pinocchio"].t.size == 81


def test_compare_command_rejects_bad_input(capsys):
    assert main(["compare", "smooth", "--engines", "nope"]) == 2
    assert "unknown engine 'nope'" in capsys.readouterr().err
    assert main(["compare", "smooth", "--tol", "state_tol=x"]) == 2
    assert "--tol state_tol: expected a number" in capsys.readouterr().err


def test_parallel_workers_and_timeouts():
    sc = load_scenario("smooth", ["run.t_end=5"])
    jobs = [Job("a|simulate|reference", "reference", sc.data),
            Job("b|simulate|pinocchio", "pinocchio", load_scenario("smooth", ["run.t_end=5000"]).data,
                timeout=3.0),
            Job("c|simulate|nope", "reference", {"name": "broken"})]
    out = run_jobs(jobs, workers=2)
    assert out["a|simulate|reference"]["ok"] and out["a|simulate|reference"]["value"].t_final == 5.0
    assert not out["b|simulate|pinocchio"]["ok"] and "timed out after 3 s" in out["b|simulate|pinocchio"]["error"]
    assert not out["c|simulate|nope"]["ok"] and "ScenarioError" in out["c|simulate|nope"]["error"]
