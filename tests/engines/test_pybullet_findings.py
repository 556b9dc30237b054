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
the default error reduction adds a push-out (e_eff above the corrected settings' at every step);
the reproducer decides that (``still_holds``, exit 0 / 10) and the test fails, saying so, when a
PyBullet release no longer shows it.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.pybullet

SCRIPT = Path(__file__).resolve().parents[2] / "reports" / "engine-findings" / "pybullet_restitution_defaults.py"


@pytest.fixture(scope="module")
def reproduced():
    out = subprocess.run([sys.executable, str(SCRIPT), "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode in (0, 10), out.stderr
    d = json.loads(out.stdout)
    assert (out.returncode == 0) == d["reproduced"]
    return d


def test_reproducer_agrees_with_pybullets_velocity_target(reproduced):
    for r in reproduced["rows"]:
        where = f"{r['setting']} dt={r['time_step']:.3g}"
        if r["one_step_rule"] > 0.0:
            assert not r["stuck"], where
            assert abs(r["e_eff"] - r["one_step_rule"]) <= 2 * r["rule_error_bound"], (where, r)
        else:
            assert r["stuck"] or r["e_eff"] <= 2 * r["plastic_bound"], (where, r)


def test_the_finding_still_holds(reproduced):
    assert reproduced["reproduced"], (
        f"PyBullet {reproduced['pybullet']} no longer shows the finding P1/P2 of "
        f"reports/engine-findings-pybullet.md: {'; '.join(reproduced['not_shown'])} -- update the finding "
        "(and the pybullet engine's docstring)")
    for r in reproduced["rows"]:  # the corrected settings: e_eff - e is the first-order term only
        if r["setting"] == "corrected":
            assert abs(r["e_eff"] - r["one_step_rule"]) <= 2 * r["rule_error_bound"], r


def test_api_pitfalls_still_hold():
    """P4: changeDynamics drops a link's arguments given with a body-level one; calculateJacobian
    measures localPosition from the link frame, not the centre of mass (the adapter relies on
    both workarounds: engines/pybullet/build.py)."""
    script = SCRIPT.parent / "pybullet_api_pitfalls.py"
    out = subprocess.run([sys.executable, str(script), "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode in (0, 10), out.stderr
    d = json.loads(out.stdout)
    assert out.returncode == 0 and all(d["shown"].values()), (
        f"PyBullet {d['pybullet']} no longer shows P4 of reports/engine-findings-pybullet.md: {d['shown']} -- "
        "update the finding and engines/pybullet/build.py (its workaround may now be unnecessary)")


def test_contact_slop_takes_restitution_on_shallow_penetrations():
    """P3: PyBullet adds its contact slop (1e-5 m) to the contact distance, so a penetration shallower
    than the slop gets the predictive target e v - (slop - p)/Δτ.  unequal-rods-collapse (e = 0.9),
    Δt = 2.5e-4 (τ step 7.2e-5 s), the first 4.2 time units: with the slop an impact whose
    penetration p falls below it loses (slop - p)/(v Δτ) of its rebound, up to slop/(v Δτ) ~ 0.05
    to 0.5 at these impacts' v Δτ (2e-5 to 2e-4 m); without it every impact restitutes
    e (1 + Δt a/ḣ) (the first-order term: the impulse acts on v* = v + Δτ a), 2e-3 at most here.
    The threshold 0.01 on |e_eff - e| (and 0.05 below e for the slop's loss) lies between the two."""
    from mbxval.engines import make_engine
    from mbxval.reference import load_scenario
    sc = load_scenario("unequal-rods-collapse")
    t_end = sc.t0 + 4.2
    runs = {slop: make_engine("pybullet-corrected", sc, time_step=2.5e-4, **kw).run(sc.x0, sc.t0, [t_end], t_end)
            for slop, kw in (("none", {}), ("pybullet", {"contact_slop": 1e-5 / sc.physical.length[0]}))}
    clean = [e for e in runs["none"].stats["restitution"] if math.isfinite(e)]
    assert all(abs(e - 0.9) < 0.01 for e in clean), clean
    slopped = [e for e in runs["pybullet"].stats["restitution"] if math.isfinite(e)]
    assert min(slopped) < 0.9 - 0.05, (
        f"contact slop no longer takes restitution ({slopped}): update P3 of reports/engine-findings-pybullet.md")
