"""`mbxval audit`: its JSON, the compliant walls against their stiffness, exit codes, and a
property test of its inputs (Hypothesis): any command line exits 0, 1 or 2, and a 2 is one
line on stderr, printed before any work (nothing on stdout)."""
from __future__ import annotations

import json
import math

import pytest
from cli_runner import run_cli
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st


def test_json_has_the_measures_of_the_issue():
    code, out, err = run_cli(["audit", "paper-q07885-blue", "--t-end", "20", "--json", "--quiet"])
    assert code == 0, err
    d = json.loads(out)
    assert d["engine"] == "reference" and d["scenario"] == "paper-q07885-blue"
    for section, key in (("penetration", "max"), ("tension", "max"), ("complementarity", "max"),
                         ("restitution", "worst_abs_error"), ("energy", "impact_loss_error_max"),
                         ("energy", "balance_residual_max")):
        assert isinstance(d[section][key], float), (section, key)
    imps = d["restitution"]["impacts"]
    assert len(imps) >= 6 and {"t", "constraint", "e_eff"} <= set(imps[0])
    # e = 1 and the reference's rule: e_eff = 1 to its rounding (tests/analysis/test_audit.py)
    assert all(abs(i["e_eff"] - 1.0) <= 1e-12 for i in imps)
    # a rigid wall sampled at the engine's step: the grid step is 2π/1000
    assert d["sampling_plan"]["grid_step"] == pytest.approx(2 * math.pi / 1000, rel=1e-9)


def test_a_stopped_run_is_exit_1_with_its_audit_printed():
    code, out, err = run_cli(["audit", "two-point-contact", "--option", "persistent_contact=false", "--quiet"])
    assert code == 1 and "IMPACT_ACCUMULATION" in err and len(err.strip().splitlines()) == 1
    assert "penetration" in out and "IMPACT_ACCUMULATION" in out


@pytest.mark.exudyn
def test_penalty_wall_restitution_and_depth_converge_as_k_to_the_minus_half():
    """The penalty wall's law (restitution-matched loading and unloading) gives e exactly in the
    limit of a short contact; what gravity and the forcing do during it, and the depth
    v sqrt(m*/k) of a linear spring, fall as k^(-1/2) (README: order -0.501): a hundredfold
    stiffer wall, a tenfold smaller error and depth (within a factor 1.5 for the next order)."""
    code, out, err = run_cli(["audit", "unequal-rods", "--engine", "exudyn-penalty", "--t-end", "1",
                           "--sweep", "stiffness=1e4,1e6,1e8", "--json", "--quiet"])
    assert code == 0, err
    rows = json.loads(out)["audits"]
    assert [r["sweep"]["value"] for r in rows] == ["1e4", "1e6", "1e8"]
    errs = [r["restitution"]["worst_abs_error"] for r in rows]
    depth = [r["penetration"]["max"] for r in rows]
    for a, b in zip(errs, errs[1:]):
        assert 10 / 1.5 <= a / b <= 10 * 1.5
    for a, b in zip(depth, depth[1:]):
        assert 10 / 1.5 <= a / b <= 10 * 1.5
    # each contact sampled densely enough to bound the depth within 1 % (runs.audit)
    assert all(r["penetration"]["sampling"]["underestimate_bound"] < 0.01 for r in rows)


@pytest.mark.drake
def test_drake_discrete_loses_restitution_as_a_number():
    """drake-discrete at its default step (2π/1000) and k = 1e6: Δt sqrt(k) ~ 7, far beyond
    the ~0.3 where its numerical loss 1 − e_eff/e ≈ 3 Δt sqrt(k) saturates
    (engines/drake/engine.py): its impacts come out nearly plastic, e_eff well below e."""
    code, out, err = run_cli(["audit", "unequal-rods", "--engine", "drake-discrete", "--t-end", "1", "--json",
                           "--quiet"])
    assert code == 0, err
    d = json.loads(out)
    assert d["e"] == 0.8 and d["restitution"]["e_eff_median"] < 0.75 * d["e"]


BAD = [
    (["audit"], "scenario"), (["audit", "nope"], "nope"),
    (["audit", "smooth", "--engine", "nope"], "--engine"), (["audit", "smooth", "--t-end", "-1"], "--t-end"),
    (["audit", "smooth", "--t-end", "1e300"], "--t-end"), (["audit", "smooth", "--dt-out", "x"], "--dt-out"),
    (["audit", "smooth", "--option", "rtol=-1"], "rtol"), (["audit", "smooth", "--option", "bad"], "--option"),
    (["audit", "smooth", "--sweep", "rtol="], "--sweep"), (["audit", "smooth", "--sweep", "foo=1,2"], "foo"),
    (["audit", "smooth", "--sweep", "rtol=1e-8", "--option", "rtol=1e-9"], "--sweep"),
    (["audit", "smooth", "--sweep", "stiffness=1e4"], "stiffness=1e4"),
    (["audit", "smooth", "--set", "nondimensional.e=2"], "e:"),
]


@pytest.mark.parametrize("argv,needle", BAD)
def test_bad_input_is_one_line_naming_it(argv, needle):
    code, out, err = run_cli(argv)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1 and not out


# ---------------------------------------------------------------- property test --

#: each flag's values: valid ones repeated, so that about half of the command lines run
_T = st.one_of(st.floats(min_value=0.05, max_value=3.0).map(repr), st.floats(min_value=0.05, max_value=3.0).map(repr),
               st.floats(min_value=-5.0, max_value=3.0).map(repr),
               st.sampled_from(["0", "nan", "inf", "-inf", "1e400", "abc", "", "1e300", "1e-300"]))
_OPTIONS = st.sampled_from(["integrator=dopri5", "rtol=1e-8", "steps_per_period=400", "persistent_contact=false"] * 3
                           + ["rtol=-1", "foo=1", "steps_per_period=2", "bad", "integrator=euler", "event_tol=0", "=1"])
_SETS = st.sampled_from(["run.t_end=1.5", "nondimensional.q1=0.7", "nondimensional.eta=1.7"] * 3
                        + ["run.t_end=-1", "nondimensional.e=2", "run.dt_out=-1", "x", "initial.psi=[0,0]"])
_SWEEPS = st.sampled_from(["rtol=1e-8,1e-9", "steps_per_period=200,400"] * 3
                          + ["=", "rtol=", "foo=1,2", "rtol=-1", "rtol=abc", ",", "stiffness=1e4,1e6"])


@st.composite
def command_lines(draw):
    argv = ["audit", draw(st.sampled_from(["smooth", "two-point-contact"] * 3 + ["nope", "missing.toml"])), "--quiet"]
    argv += ["--engine", draw(st.sampled_from(["reference"] * 4 + ["pinocchio"] * 2 + ["nope"]))]
    argv += ["--t-end", draw(_T)] if draw(st.booleans()) else ["--t-end", "1.5"]
    if draw(st.integers(0, 3)) == 0:
        argv += ["--dt-out", draw(_T)]
    for o in draw(st.lists(_OPTIONS, max_size=2)):
        argv += ["--option", o]
    for s in draw(st.lists(_SETS, max_size=1)):
        argv += ["--set", s]
    if draw(st.integers(0, 3)) == 0:
        argv += ["--sweep", draw(_SWEEPS)]
    if draw(st.booleans()):
        argv.append("--json")
    return argv


@pytest.mark.pinocchio
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(command_lines())
def test_any_command_line_exits_0_1_or_2_and_a_2_is_one_line_before_work(argv):
    code, out, err = run_cli(argv)
    event(f"exit {code}")
    assert code in (0, 1, 2), (argv, code, err)
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.strip(), (argv, err)
        assert not out, (argv, out)
    if code == 0 and "--json" in argv:
        d = json.loads(out)
        assert "audits" in d if "--sweep" in argv else "penetration" in d
