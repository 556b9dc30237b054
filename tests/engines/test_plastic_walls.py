"""e = 0, a valid plastic impact, on the compliant walls: exudyn-penalty runs it (a resting point
is put on the loading branch's quasi-static penetration, the rigid limit of a plastic impact),
MuJoCo refuses it before any run with the reason (its contact never pulls, so no damping gives
e = 0).  (Drake runs it at its smallest mapped restitution, E_MIN; slowly, so not here.)"""
from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

from mbxval.comparisons.cli import main
from mbxval.engines import make_engine, unavailable_reason
from mbxval.reference import load_scenario

PLASTIC = ["nondimensional.e=0", "run.t_end=25"]


def _impacts(res):
    return np.array([(i.t, i.constraint) for i in res.impacts]).reshape(-1, 2)


@pytest.fixture(scope="module")
def reference():
    return make_engine("reference", load_scenario("impacting-periodic", PLASTIC)).simulate()


@pytest.mark.parametrize("engine,state_tol", [("exudyn-penalty", 5e-3)])
def test_a_compliant_wall_runs_a_plastic_impact_near_the_rigid_limit(reference, engine, state_tol):
    if unavailable_reason(engine):
        pytest.skip(unavailable_reason(engine))
    res = make_engine(engine, load_scenario("impacting-periodic", PLASTIC)).simulate()
    assert res.status.ok, res.message
    assert np.all(np.isfinite(res.x))
    ref_imp, imp = _impacts(reference), _impacts(res)
    assert len(ref_imp) >= 7 and imp.shape == ref_imp.shape  # no spurious or missed impact
    assert np.all(imp[:, 1] == ref_imp[:, 1]) and np.abs(imp[:, 0] - ref_imp[:, 0]).max() < 5e-3
    n = min(len(res.t), len(reference.t))
    assert np.allclose(res.t[:n], reference.t[:n])
    assert np.abs(res.x[:n] - reference.x[:n]).max() < state_tol


def test_mujoco_refuses_a_plastic_wall_before_any_work_saying_why():
    if unavailable_reason("mujoco"):
        pytest.skip(unavailable_reason("mujoco"))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["simulate", "impacting-periodic", "--engine", "mujoco", "--set", "nondimensional.e=0"])
    lines = err.getvalue().strip().splitlines()
    assert code == 2 and len(lines) == 1, err.getvalue()
    assert "e = 0" in lines[0] and "never pulls" in lines[0]
