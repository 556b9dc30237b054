"""The engine findings of reports/engine-findings.md, re-run through their stand-alone reproducers.

Every script in ``reports/engine-findings/`` is run in a subprocess with ``--json`` (each needs
only its engine's library and NumPy, not mbxval): Siconos' under the system Python that imports
Debian's python3-siconos (``MBXVAL_SICONOS_PYTHON``, default /usr/bin/python3; skipped, with
the install command, where it cannot), the others under this interpreter.  A reproducer prints
one JSON line whose ``shown`` says whether the finding still holds (it decides that itself,
from the criteria in its docstring) and exits 0 while it does, 10 when it does not.  A test
fails, saying so, when an engine's new version no longer shows its finding: then update the
finding in reports/engine-findings.md (and the adapter's workaround or declared finding).

Beyond ``shown``, the numbers are checked against the laws the findings state:

* PyBullet P1/P2: e_eff against PyBullet's velocity target applied once (the one-step rule),
  within twice its error bound (3 g / 2 L) Δτ² (θ̈ taken one step early; the factor covers the
  O(Δτ³) remainder); where the rule leaves the tip approaching, e_eff within twice the plastic
  bound e Δτ |θ̈|/|θ̇⁻| or the tip stays on the plane;
* Drake D1: while ω h <= 0.01, the loss 1 - e_eff within 10 % of the backward-Euler spring's,
  1 - exp(-π ω h / 2) (the finding's law; measured within 0.3 % at ω h = 0.01 and 4e-6 at 0.001,
  3 % at 0.1: the deviation shrinks with ω h), and the continuous plant's e_eff within 1e-4 of 1
  (measured 2e-10: RK3 at accuracy 1e-10);
* MuJoCo M1: the resting depth ∝ g T h, its factor within [0.03, 0.12] (measured 0.062 to
  0.070 over e, T and h; the band is a factor 2 either side).
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mbxval.engines.siconos.connection import system_python

FINDINGS = Path(__file__).resolve().parents[2] / "reports" / "engine-findings"
DOC = "reports/engine-findings.md"

#: reproducer -> (findings, engine library's marker, the JSON key of its version, python, timeout [s])
REPRODUCERS = {
    "siconos_stale_inverse_mass.py": ("S1", "siconos", "siconos", "system", 120),
    "siconos_single_step.py": ("S4", "siconos", "siconos", "system", 120),
    "pybullet_restitution_defaults.py": ("P1 and P2", "pybullet", "pybullet", "this", 120),
    "pybullet_api_pitfalls.py": ("P4", "pybullet", "pybullet", "this", 120),
    "drake_discrete_restitution.py": ("D1", "drake", "drake", "this", 180),
    "mujoco_resting_chatter.py": ("M1", "mujoco", "mujoco", "this", 180),
}


def test_every_reproducer_is_run_here():
    """A new reproducer in reports/engine-findings/ must be added to REPRODUCERS."""
    assert sorted(p.name for p in FINDINGS.glob("*.py")) == sorted(REPRODUCERS)


@pytest.fixture(scope="module")
def outputs():
    """Each reproducer's JSON, run once per module (on first use)."""
    cache = {}

    def get(script):
        if script not in cache:
            _, _, _, python, timeout = REPRODUCERS[script]
            if python == "system":
                if shutil.which("gcc") is None and shutil.which("cc") is None:
                    pytest.skip("the Siconos reproducer compiles its plugin: no C compiler (apt-get install gcc)")
                python = system_python()
            else:
                python = sys.executable
            proc = subprocess.run([python, str(FINDINGS / script), "--json"], capture_output=True, text=True,
                                  timeout=timeout, cwd=FINDINGS)
            assert proc.returncode in (0, 10), f"{script} failed (exit {proc.returncode}): {proc.stderr[-1500:]}"
            lines = proc.stdout.strip().splitlines()
            assert lines, f"{script} printed nothing: {proc.stderr[-800:]}"
            out = json.loads(lines[-1])
            assert (proc.returncode == 0) == out["shown"], (script, proc.returncode, out.get("not_shown"))
            cache[script] = out
        return cache[script]

    return get


def _params():
    return [pytest.param(script, marks=getattr(pytest.mark, marker), id=script.removesuffix(".py"))
            for script, (_, marker, _, _, _) in REPRODUCERS.items()]


@pytest.mark.parametrize("script", _params())
def test_the_finding_still_holds(outputs, script):
    findings, _, key, _, _ = REPRODUCERS[script]
    out = outputs(script)
    assert out["shown"], (
        f"{key} {out[key]} no longer shows finding {findings} of {DOC} "
        f"({'; '.join(out.get('not_shown') or []) or out.get('parts') or out.get('runs')}): the engine's new "
        f"version may have fixed it -- update the finding in {DOC} (and the engine adapter's workaround or "
        f"declared finding), then this reproducer's criteria")


@pytest.mark.pybullet
def test_pybullet_restitution_agrees_with_its_velocity_target(outputs):
    """P1/P2: every row of the pendulum against PyBullet's velocity target applied once (module
    docstring); the corrected settings: e_eff - e is the first-order term only."""
    for r in outputs("pybullet_restitution_defaults.py")["rows"]:
        where = f"{r['setting']} dt={r['time_step']:.3g}"
        if r["one_step_rule"] > 0.0:
            assert not r["stuck"], where
            assert abs(r["e_eff"] - r["one_step_rule"]) <= 2 * r["rule_error_bound"], (where, r)
        else:
            assert r["setting"] != "corrected", (where, r)
            assert r["stuck"] or r["e_eff"] <= 2 * r["plastic_bound"], (where, r)


@pytest.mark.drake
def test_drake_discrete_loss_is_the_implicit_springs(outputs):
    """D1: at small ω h the loss is the backward-Euler spring's, e_eff ≈ exp(-π ω h / 2) (to 10 %
    of the loss); the continuous plant restitutes 1 (the wall is conservative)."""
    out = outputs("drake_discrete_restitution.py")
    for r in out["rows"]:
        if r["omega_h"] <= 0.01:
            loss, law = 1.0 - r["e_eff_mean"], 1.0 - r["implicit_spring"]
            assert abs(loss - law) <= 0.1 * law, r
    assert all(abs(e - 1.0) <= 1e-4 for e in out["continuous_e_eff"].values()), out["continuous_e_eff"]


@pytest.mark.mujoco
def test_mujoco_resting_depth_scales_with_g_t_h(outputs):
    """M1: the cycle's mean depth is c g T h with c in [0.03, 0.12] (module docstring)."""
    for r in outputs("mujoco_resting_chatter.py")["rows"]:
        assert 0.03 <= r["depth_over_gTh"] <= 0.12, r
        assert math.isfinite(r["depth_over_rest"]) and r["depth_over_rest"] > 10, r
