"""The PyBullet finding of reports/engine-findings-pybullet.md, re-run through its stand-alone
reproducer (reports/engine-findings/pybullet_restitution_defaults.py, plain pybullet + numpy).

The reproducer prints, per setting and time step, the restitution PyBullet achieved on a
pendulum striking a plane with e = 1, the prediction of PyBullet's velocity target applied
once (the one-step rule) and the plastic bound e Δτ |θ̈|/|θ̇⁻| (see its docstring).  Tolerances:

* the one-step rule's only approximation is θ̈ taken one step before the impulse step (a
  pendulum's normal velocity is J(θ) θ̇ with J a scalar, which cancels): its error is at most
  Δτ² |θ⃛|/|θ̇| <= (3 g / 2 L) Δτ² (θ⃛ = -(3g/2L) cos θ θ̇ for the uniform rod), the row's
  ``rule_error_bound``; asserted within twice that (the factor covers the O(Δτ³) remainder);
* where the rule leaves the tip approaching, the rebound comes from one step's gain of
  approach speed at most: e_eff <= plastic bound (twice it, for the change of θ̈ over the
  few steps of the contact), or the tip stays on the plane (e_eff = 0).

The finding holds while (a) at PyBullet's defaults the two shorter steps are nearly plastic
(e_eff < e/2, the one-step rule leaving the tip approaching) and (b) without predictive contacts
the default error reduction adds a push-out, e_eff > e + Δτ |θ̈|/|θ̇| (the corrected settings'
first-order term); when a PyBullet release fixes it, the test fails saying so.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.pybullet

SCRIPT = Path(__file__).resolve().parents[2] / "reports" / "engine-findings" / "pybullet_restitution_defaults.py"


@pytest.fixture(scope="module")
def reproduced():
    out = subprocess.run([sys.executable, str(SCRIPT), "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_reproducer_agrees_with_pybullets_velocity_target(reproduced):
    for r in reproduced["rows"]:
        where = f"{r['setting']} dt={r['time_step']:.3g}"
        if r["one_step_rule"] > 0.0:
            assert not r["stuck"], where
            assert abs(r["e_eff"] - r["one_step_rule"]) <= 2 * r["rule_error_bound"], (where, r)
        else:
            assert r["stuck"] or r["e_eff"] <= 2 * r["plastic_bound"], (where, r)


def test_the_finding_still_holds(reproduced):
    version = reproduced["pybullet"]
    rows = {(r["setting"], r["time_step"]): r for r in reproduced["rows"]}
    steps = sorted({r["time_step"] for r in reproduced["rows"]})
    fixed = []
    for dt in steps[:2]:
        r = rows["defaults", dt]
        if not (r["e_eff"] < 0.5 * r["e"] and r["one_step_rule"] <= 0.0):
            fixed.append(f"defaults at dt = {dt:.3g} s restitute e_eff = {r['e_eff']:.4f} (predictive contacts)")
    for dt in steps:
        r, c = rows["no-predictive", dt], rows["corrected", dt]
        if not r["e_eff"] > c["e_eff"] + 1e-6:
            fixed.append(f"no push-out from the default error reduction at dt = {dt:.3g} s "
                         f"(e_eff {r['e_eff']:.4f}, corrected {c['e_eff']:.4f})")
    assert not fixed, (f"PyBullet {version} no longer shows the finding of reports/engine-findings-pybullet.md: "
                       + "; ".join(fixed) + " -- update the finding (and the pybullet engine's docstring)")
    for dt in steps:  # the corrected settings converge: e_eff - e is the first-order term
        c = rows["corrected", dt]
        assert abs(c["e_eff"] - c["one_step_rule"]) <= 2 * c["rule_error_bound"]
