"""Bad input across every command: exit code 2 (or 1 for a run that stops with a named status),
a one-line message naming the flag or field, never a traceback; checked before any work.

The cases are what a new user types wrong: values out of range, wrong types, unknown names,
missing or unreadable files, output locations that cannot be written, plans too large to run.
"""
from __future__ import annotations

import contextlib
import io

import pytest

from mbxval.comparisons.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "nonutf8.toml").write_bytes(b'name = "x"\n\xff\xfe bad\n')
    (d / "invalid.toml").write_text('name = "x\n[[[')
    (d / "adir").mkdir()
    (d / "afile").write_text("hi")
    (d / "prevrun").mkdir()
    (d / "prevrun" / "summary.json").write_text("{}")
    (d / "noengines.toml").write_text('[[check]]\nname = "a"\nscenario = "smooth"\nengines = []\n')
    (d / "onlyref.toml").write_text('[[check]]\nname = "a"\nscenario = "smooth"\nengines = ["reference"]\n')
    (d / "badoption.toml").write_text('[[check]]\nname = "a"\nscenario = "smooth"\nengines = ["mujoco"]\n'
                                      'options = { mujoco = { timestep = -1 } }\n')
    (d / "plastic.toml").write_text('[[check]]\nname = "p"\nscenario = "impacting-periodic"\n'
                                    'set = ["nondimensional.e=0"]\nengines = ["mujoco"]\n')
    return d


CASES = [
 (["nonsense"], 2, "invalid choice"), (["--bogus"], 2, "--bogus"),
 (["scenarios","show"], 2, "NAME"), (["scenarios","show","nope"], 2, "nope"), (["scenarios","frob"], 2, "invalid choice"),
 (["simulate"], 2, "scenario"), (["simulate","nope"], 2, "nope"), (["simulate","{B}/adir"], 2, "directory"),
 (["simulate","{B}/nonutf8.toml"], 2, "UTF-8"), (["simulate","{B}/invalid.toml"], 2, "invalid TOML"),
 (["simulate","smooth","--t-end","-5"], 2, "--t-end"), (["simulate","smooth","--t-end","inf"], 2, "--t-end"),
 (["simulate","smooth","--t-end","nan"], 2, "--t-end"), (["simulate","smooth","--t-end","0"], 2, "--t-end"),
 (["simulate","smooth","--t-end","abc"], 2, "--t-end"), (["simulate","smooth","--dt-out","-1"], 2, "--dt-out"),
 (["simulate","smooth","--dt-out","x"], 2, "--dt-out"), (["simulate","smooth","--engine","nope"], 2, "--engine"),
 (["simulate","smooth","--option","foo=1"], 2, "foo"), (["simulate","smooth","--option","integrator=euler"], 2, "integrator"),
 (["simulate","smooth","--option","steps_per_period=3"], 2, "steps_per_period"), (["simulate","smooth","--option","rtol=-1"], 2, "rtol"),
 (["simulate","smooth","--option","h0=-1"], 2, "h0"), (["simulate","smooth","--option","hmax=-1"], 2, "hmax"),
 (["simulate","smooth","--option","bad"], 2, "--option"), (["simulate","smooth","--set","run.t_end=-1"], 2, "run.t_end"),
 (["simulate","smooth","--set","nondimensional.omega1=-1"], 2, "omega1"), (["simulate","smooth","--set","nondimensional.omega1=0"], 2, "omega1"),
 (["simulate","smooth","--set","nondimensional.q1=nan"], 2, "q1"), (["simulate","smooth","--set","nondimensional.e=1.5"], 2, "e:"),
 (["simulate","smooth","--set","nondimensional.e=-0.1"], 2, "e:"), (["simulate","smooth","--set","nondimensional.beta2=-1"], 2, "beta2"),
 (["simulate","smooth","--set","nondimensional.nu12=5"], 2, "nu12"), (["simulate","smooth","--set","nondimensional.colour=1"], 2, "colour"),
 (["simulate","smooth","--set","run.integrator=euler"], 2, "run.integrator"), (["simulate","smooth","--set","run.steps_per_period=2"], 2, "run.steps_per_period"),
 (["simulate","smooth","--set","run.dt_out=-1"], 2, "run.dt_out"), (["simulate","smooth","--set","initial.psi=[0,0]"], 2, "initial.psi"),
 (["simulate","impacting-periodic","--set","initial.psi=[0,0,0]"], 2, "initial.psi"), (["simulate","smooth","--set","badformat"], 2, "--set"),
 (["simulate","unequal-rods","--set","rods[5].mass=1"], 2, "rod"), (["simulate","unequal-rods","--set","rods[0].com=2"], 2, "rods[0].com"),
 (["simulate","unequal-rods","--set","rods[0].mass=-1"], 2, "rods[0].mass"), (["simulate","unequal-rods","--set","forcing.frequency=-3"], 2, "forcing.frequency"),
 (["simulate","unequal-rods","--set","forcing.frequency=0"], 2, "forcing.frequency"), (["simulate","unequal-rods","--set","wall.restitution=2"], 2, "wall.restitution"),
 (["simulate","unequal-rods","--set","gravity=0"], 2, "gravity"), (["simulate","unequal-rods","--set","joint_damping=[1,2]"], 2, "joint_damping"),
 (["simulate","unequal-rods","--t-end","0.0"], 2, "--t-end"), (["simulate","smooth","--set","lyapunov.t_end=1"], 2, "lyapunov.t_end"),
 (["simulate","smooth","--set","nondimensional.eta=-1"], 2, "eta"),
 (["simulate","two-point-contact","--option","persistent_contact=false"], 1, "IMPACT_ACCUMULATION"),
 (["lyapunov","smooth","--blocks","0"], 2, "--blocks"), (["lyapunov","smooth","--blocks","1"], 2, "--blocks"),
 (["lyapunov","smooth","--stop-stderr","-1"], 2, "--stop-stderr"), (["lyapunov","smooth","--t-end","5"], 2, "--t-end"),
 (["lyapunov","smooth","--t-transient","-5"], 2, "--t-transient"), (["lyapunov","smooth","--method","variational","--engine","pinocchio"], 2, "--method"),
 (["lyapunov","smooth","--method","magic"], 2, "--method"), (["lyapunov","smooth","--engine","nope"], 2, "--engine"),
 (["compare","smooth","--engines",""], 2, "--engines"), (["compare","smooth","--engines","nope"], 2, "--engines"),
 (["compare","smooth","--reference","nope"], 2, "--reference"), (["compare","smooth","--workers","0"], 2, "--workers"),
 (["compare","smooth","--timeout","-1"], 2, "--timeout"), (["compare","smooth","--timeout","0"], 2, "--timeout"),
 (["compare","smooth","--lambda1","abc"], 2, "--lambda1"), (["compare","smooth","--tol","state_tol=-1"], 2, "state_tol"),
 (["compare","smooth","--tol","bogus=1"], 2, "bogus"), (["compare","smooth","--tol","state_tol"], 2, "--tol"),
 (["compare","smooth","--tol","state_tol=abc"], 2, "--tol"), (["compare","smooth","--perturb","pinocchio"], 2, "--perturb"),
 (["compare","smooth","--perturb","nope:wall.restitution=0.9"], 2, "--perturb"), (["compare","unequal-rods","--perturb","pinocchio:nondimensional.e=0.9"], 2, "does not apply"),
 (["compare","smooth","--profile","nope"], 2, "--profile"), (["compare","smooth","--profile","{B}/adir"], 2, "directory"),
 (["compare","smooth","--out","{B}/afile"], 2, "--out"), (["compare","smooth","--out","{B}/afile/sub"], 2, "--out"),
 (["compare","smooth","--out","{B}/prevrun"], 2, "already holds"),
 (["check","--profile","nope"], 2, "--profile"), (["check","--only","nope"], 2, "--only"),
 (["check","--junit","{B}/adir"], 2, "--junit"), (["check","--junit","{B}/afile/x.xml"], 2, "--junit"),
 (["check","--out","{B}/afile"], 2, "--out"), (["check","--workers","0"], 2, "--workers"), (["check","--perturb","x"], 2, "--perturb"),
 (["check","--profile","{B}/nonutf8.toml"], 2, "UTF-8"), (["check","--profile","{B}/invalid.toml"], 2, "invalid TOML"),
 (["report","--out","{B}/afile"], 2, "--out"), (["report","--engines","nope"], 2, "--engines"),
 (["report","--crosscheck-states","0"], 2, "--crosscheck-states"), (["report","--workers","0"], 2, "--workers"),
 (["report","nope-scenario"], 2, "nope-scenario"), (["report","--profile","nope"], 2, "--profile"),
 (["crosscheck","--states","0"], 2, "--states"), (["crosscheck","--states","x"], 2, "--states"), (["crosscheck","--seed","x"], 2, "--seed"),
 (["bench","--engines","nope"], 2, "--engines"), (["bench","--studies","nope"], 2, "--studies"), (["bench","--t-run","-1"], 2, "--t-run"),
 (["bifurcation","paper-q07885-green","--range","1"], 2, "--range"), (["bifurcation","paper-q07885-green","--range","0.79:0.78"], 2, "--range"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--points","1"], 2, "--points"), (["bifurcation","paper-q07885-green","--range","0.78:0.79","--points","0"], 2, "--points"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--param","nope"], 2, "--param"),
 (["bifurcation","paper-q07885-green","--range","0:1","--param","omega1"], 2, "omega1"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--branches","0"], 2, "--branches"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--directions","sideways"], 2, "--directions"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--transient","-5"], 2, "--transient"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--periods","0"], 2, "--periods"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--tol","-1"], 2, "--tol"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--exponents","-1"], 2, "--exponents"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--refine","-1"], 2, "--refine"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--workers","0"], 2, "--workers"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--engine","nope"], 2, "--engine"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--observable","nope"], 2, "--observable"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--seed-scenario","nope"], 2, "nope"),
 (["bifurcation","unequal-rods","--range","0.78:0.79"], 2, "physical"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--store","{B}/adir"], 2, "--store"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--figure","{B}/afile/x"], 2, "--figure"),
 (["basins","paper-q07885-green","--grid","psi2"], 2, "--grid"), (["basins","paper-q07885-green","--grid","psi2,psi2"], 2, "--grid"),
 (["basins","paper-q07885-green","--grid","nope,psi3"], 2, "--grid"), (["basins","paper-q07885-green","--resolution","0"], 2, "--resolution"),
 (["basins","paper-q07885-green","--resolution","x"], 2, "--resolution"), (["basins","paper-q07885-green","--resolution","100000"], 2, "--resolution"),
 (["basins","paper-q07885-green","--range=1:0"], 2, "--range"), (["basins","paper-q07885-green","--base","1,2"], 2, "--base"),
 (["basins","paper-q07885-green","--min-periods","0"], 2, "--min-periods"), (["basins","paper-q07885-green","--max-periods","10"], 2, "--max-periods"),
 (["basins","paper-q07885-green","--chunk","0"], 2, "--chunk"), (["basins","paper-q07885-green","--window","3"], 2, "--window"),
 (["basins","paper-q07885-green","--tol","-1"], 2, "--tol"), (["basins","paper-q07885-green","--exponent-periods","-1"], 2, "--exponent-periods"),
 (["basins","paper-q07885-green","--workers","0"], 2, "--workers"), (["basins","paper-q07885-green","--engine","nope"], 2, "--engine"),
 (["basins","paper-q07885-green","--store","{B}/adir"], 2, "--store"),
 (["poincare","paper-q07885-green","--t-end","100","--t-transient","200"], 2, "--t-end"), (["poincare","paper-q07885-green","--trajectory","5"], 2, "--trajectory"),
 (["poincare","paper-q07885-green","--fig8","--steps","0"], 2, "--steps"), (["poincare","paper-q07885-green","--fig8","--steps","x"], 2, "--steps"),
 (["poincare","paper-q07885-green","--engine","nope"], 2, "--engine"), (["poincare","paper-q07885-green","--exponents","-1"], 2, "--exponents"),
 (["poincare","paper-q07885-green","--fig8","--engine","pinocchio"], 2, "--engine"),
 (["workprecision","--scenarios","nope"], 2, "--scenarios"), (["workprecision","--engines","nope"], 2, "--engines"),
 (["workprecision","--quick","--scenarios","paper-q0750-hyperchaotic"], 2, "--scenarios"),
 (["workprecision","--run-limit","-1"], 2, "--run-limit"), (["workprecision","--run-limit","x"], 2, "--run-limit"),
 (["workprecision","--workers","0"], 2, "--workers"), (["workprecision","--out","{B}/afile"], 2, "--out"),
 (["workprecision","--store","{B}/adir"], 2, "--store"), (["workprecision","--resume","--overwrite"], 2, "--resume"),
 (["engines","--bogus"], 2, "--bogus"),
 (["compare","smooth","--engines","reference"], 2, "nothing to compare"),
 (["compare","smooth","--engines","pinocchio","--perturb","mujoco:nondimensional.e=0.5"], 2, "--perturb mujoco"),
 (["compare","impacting-periodic","--engines","mujoco","--set","nondimensional.e=0"], 2, "e = 0"),
 (["check","--profile","{B}/noengines.toml"], 2, "nothing to compare"),
 (["check","--profile","{B}/onlyref.toml"], 2, "nothing to compare"),
 (["check","--profile","{B}/badoption.toml"], 2, "timestep"),
 (["check","--profile","{B}/plastic.toml"], 2, "e = 0"),
 (["report","--profile","{B}/onlyref.toml","--no-crosscheck"], 2, "nothing to compare"),
 (["report","--profile","{B}/badoption.toml","--no-crosscheck"], 2, "timestep"),
 (["basins","paper-q07885-green","--resume","--overwrite"], 2, "--resume"),
 (["crosscheck","--seed=-5"], 2, "--seed"),
 (["poincare","paper-q07885-green","--trajectory","0:1e300"], 2, "--trajectory"), (["compare","smooth","--lambda1","nan"], 2, "--lambda1"),
 (["simulate","unequal-rods","--engine","pinocchio","--set","forcing.amplitude=1e40","--t-end","1"], 2, "pinocchio"),
 (["simulate","unequal-rods","--engine","drake","--option","stiffness=1e300"], 2, "stiffness"),
 (["simulate","unequal-rods","--engine","exudyn-penalty","--option","stiffness_physical=1e300"], 2, "stiffness_physical"),
 (["simulate","unequal-rods","--engine","mujoco","--option","contact_time=1e-300"], 2, "contact_time"),
 (["simulate","smooth","--option","max_events_per_step=1000000000000000000000"], 2, "max_events_per_step"), (["compare","smooth","--timeout","1e300"], 2, "--timeout"),
 (["basins","paper-q07885-green","--workers","100000"], 2, "--workers"),
 (["compare","smooth","--workers","100000"], 2, "--workers"), (["check","--workers","100000"], 2, "--workers"),
 (["simulate","unequal-rods","--set","rods[0].length=1e200"], 2, "rods[0].length"),
 (["simulate","unequal-rods","--set","rods[1].mass=1e-200"], 2, "rods[1].mass"),
 (["simulate","smooth","--set","nondimensional.q1=1e300"], 2, "q1"),
 (["simulate","smooth","--t-end","1e308"], 2, "--t-end"), (["simulate","unequal-rods","--set","initial.t0=1e300"], 2, "initial.t0"),
 (["simulate","smooth","--set","initial.psi=[1e300,0,0]"], 2, "initial.psi[0]"),
 (["simulate","smooth","--set","initial.dpsi=[0,0,1e300]"], 2, "initial.dpsi[2]"),
 (["simulate","smooth","--set","nondimensional.omega1=1e-9"], 2, "steps_per_period"),
 (["simulate","smooth","--option","steps_per_period=7"], 2, "steps_per_period"),
 (["simulate","smooth","--engine","exudyn-minimal","--option","steps_per_period=5"], 2, "steps_per_period"),
 (["simulate","smooth","--set","run.rtol=1e-300"], 2, "run.rtol"), (["simulate","smooth","--option","rtol=1e-20"], 2, "rtol"),
 (["lyapunov","smooth","--t-end","1e12"], 2, "--t-end"),
 (["basins","paper-q07885-green","--range=-1e300:1e300"], 2, "--range"),
 (["basins","paper-q07885-green","--base","1e300,0,0,0,0,0"], 2, "--base"),
 (["basins","paper-q07885-green","--tol","1e-300"], 2, "--tol"), (["basins","paper-q07885-green","--tol","inf"], 2, "--tol"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--refine","1e-300"], 2, "--refine"),
 (["bifurcation","paper-q07885-green","--range","0.78:1e300"], 2, "--range"),
 (["continuation","paper-q07885-green","--range","0.78:0.79","--rtol","1e-300"], 2, "--rtol"),
 (["continuation","paper-q07885-green","--range","0.78:0.79","--tol","1e-300"], 2, "--tol"),
 (["bifurcation","paper-q07885-green","--range","0.78:0.79","--resume","--overwrite"], 2, "--resume"),
]


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue()


@pytest.mark.parametrize("argv,code,names", CASES, ids=[" ".join(c[0])[:60] for c in CASES])
def test_bad_input_is_one_line_naming_the_flag(files, argv, code, names):
    argv = [a.replace("{B}", str(files)) for a in argv]
    rc, err = _run(argv)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == code, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert names in lines[0], lines[0]


def test_at_least_a_hundred_cases():
    assert len(CASES) >= 100
