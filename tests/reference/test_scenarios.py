"""Scenario files: validation errors name the field; overrides; built-ins load."""
import math

import numpy as np
import pytest

from mbxval.reference import ScenarioError, builtin_scenarios, load_scenario
from mbxval.reference.scenario import parse_scenario


def base():
    return {
        "nondimensional": {"beta2": 4 / 7, "beta3": 1 / 7, "mu2": 0.6, "mu3": 0.2, "nu12": 9 / 14,
                           "nu13": 3 / 14, "nu23": 3 / 14, "q1": 0.75, "eta": 2.5},
        "initial": {"psi": [0.0, 0.5, 1.0]},
        "run": {"t_end": 10.0},
    }


def test_builtins_load():
    names = builtin_scenarios()
    assert "smooth" in names and "unequal-rods" in names
    for name in names:
        sc = load_scenario(name)
        assert sc.x0.shape == (6,)
        assert sc.run.t_end > sc.t0


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d["run"].update(t_ned=3), r"run.t_ned: unknown key"),
    (lambda d: d.update(colour="red"), r"colour: unknown key"),
    (lambda d: d["nondimensional"].pop("beta2"), r"nondimensional.beta2: missing"),
    (lambda d: d["nondimensional"].update(e=1.2), r"e: restitution coefficient must lie in \[0, 1\]"),
    (lambda d: d["nondimensional"].update(q1="big"), r"nondimensional.q1: expected a number"),
    (lambda d: d["initial"].update(psi=[0, 0]), r"initial.psi: expected a list of 3 numbers"),
    (lambda d: d["initial"].update(psi=[0.0, 0.0, 0.0]), r"initial.psi: the initial state penetrates the wall: h3"),
    (lambda d: d["run"].update(integrator="euler"), r"run.integrator: expected one of"),
    (lambda d: d["run"].update(t_end=-1.0), r"run.t_end: must exceed"),
    (lambda d: d.pop("initial"), r"initial.psi: missing"),
    (lambda d: d.update(rods=[]), r"model: give exactly one"),
])
def test_bad_scenarios(mutate, match):
    d = base()
    mutate(d)
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(d)


def test_physical_rods_validation():
    d = {"rods": [{"mass": 1.0, "length": 1.0, "com": 0.5, "inertia": 0.08}] * 2 +
         [{"mass": -1.0, "length": 1.0, "com": 0.5, "inertia": 0.08}],
         "initial": {"psi": [0.1, 0.2, 0.3]}}
    with pytest.raises(ScenarioError, match=r"rods\[2\]\.mass: must be positive"):
        parse_scenario(d)


@pytest.mark.tight
def test_physical_units_convert_to_nondimensional_clock():
    # one multiplication or division each: to an ulp or two (4 EPS relative)
    few = 4 * np.finfo(float).eps
    sc = load_scenario("unequal-rods")
    a = sc.scaling.alpha1
    assert sc.run.t_end == pytest.approx(15.0 * a, rel=few)          # seconds -> t = alpha1 tau
    sc2 = load_scenario("unequal-rods", ["initial.dpsi=[0.0, 0.0, 2.0]"])
    assert sc2.x0[5] == pytest.approx(2.0 / a, rel=few)               # rad/s -> d psi / dt


def test_overrides():
    sc = load_scenario("smooth", ["nondimensional.q1=0.7885", "run.t_end=5"])
    assert sc.params.q1 == 0.7885 and sc.run.t_end == 5.0
    assert not math.isfinite(sc.params.eta)
    with pytest.raises(ScenarioError, match="unknown key"):
        load_scenario("smooth", ["run.tend=5"])
    with pytest.raises(ScenarioError, match="not a built-in"):
        load_scenario("no-such-scenario")


def test_toml_round_trip():
    import tomllib
    sc = load_scenario("unequal-rods")
    again = parse_scenario(tomllib.loads(sc.to_toml()))
    assert again.params == sc.params
    np.testing.assert_array_equal(again.x0, sc.x0)
