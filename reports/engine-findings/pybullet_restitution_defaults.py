"""PyBullet's restitution at its default contact settings: a stand-alone reproducer.

Needs only ``pybullet`` (3.2.7 measured):  python pybullet_restitution_defaults.py [--json]

A pendulum (one rod on a revolute joint about y, a small sphere at its tip, a URDF loaded
as a fixed-base multibody) is released from the horizontal and strikes a static plane below
its pivot with restitution e = 1 (both bodies 1: Bullet multiplies them), no friction, no
damping.  With one degree of freedom the tip's normal velocity is J(θ) θ̇ (J = L sin θ), so
the restitution PyBullet achieved is the joint rates' e_eff = -θ̇⁺/θ̇⁻: θ̇⁻ at the start of the
first step in which PyBullet applies a contact impulse, θ̇⁺ after the first run of impulse
steps after which the tip moves away (0 if it has not 0.2 s after its first impulse).
Newton's law asks for e_eff = e; a first-order step gives e θ̇*/θ̇⁻ = e (1 + Δτ θ̈/θ̇⁻).

PyBullet's velocity target for a contact of distance d (at the step's start, plus the contact
slop) and approach speed u (after the step's forces: θ̇* = θ̇⁻ + Δτ θ̈) is e u - d/Δτ for
d > 0 (a predictive contact: the solver acts on points within the contact breaking threshold
before they touch) and e u + ERP |d|/Δτ for d <= 0 (an error reduction pushing the
penetration out).  The script compares e_eff with that rule applied once (the *one-step
rule*; when it leaves the tip still approaching, the next steps apply it again and a rebound
only comes from one step's gain of approach speed: e_eff <= e Δτ |θ̈|/|θ̇⁻|, the *plastic bound*).
Three settings, three time steps:

* ``defaults``: PyBullet's own.  A contact first processed at 0 < d < e v Δτ rebounds at
  e - d/(v Δτ) (the step's phase decides); when steps are short enough that the breaking
  threshold exceeds (1 + e) v Δτ, the predictive rule repeats and the wall is plastic:
  e_eff → 0 as Δτ → 0 (the tip stays on the plane).
* ``no-predictive``: ``contactProcessingThreshold=0`` on both bodies (the solver acts on
  touching points only), PyBullet's other defaults: a penetration p (0 to v Δτ: the step's
  phase) is pushed out at ERP p/Δτ on top of the restitution (the default ERP acts as 0.08 on
  a multibody): e_eff = e + 0.08 p/(v Δτ) ∈ [1, 1.08) whatever Δτ.
* ``corrected``: also ``contactERP=0``, ``restitutionVelocityThreshold=0``, ``contactSlop=0``:
  e_eff = e (1 + Δτ θ̈/θ̇⁻), first order in Δτ.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import tempfile

L, MASS, RADIUS, DEPTH, G = 1.0, 1.0, 0.01, 0.9, 9.81  # rod length, mass, tip sphere, plane depth, gravity
#: PyBullet's default contact error reduction on a multibody and its contact slop [m]: measured,
#: setting contactERP=0.08 reproduces the defaults' push-out exactly (0.2 gives 2.5 times it)
ERP_DEFAULT, SLOP_DEFAULT = 0.08, 1e-5
TIME_STEPS = (1.0 / 240.0, 1.0 / 960.0, 1.0 / 3840.0)
STUCK = 0.2  # [s] a tip that has not moved away this long after its first impulse stays on the plane
SETTINGS = {
    "defaults": ({}, {}),
    "no-predictive": ({}, {"contactProcessingThreshold": 0.0}),
    "corrected": ({"contactERP": 0.0, "restitutionVelocityThreshold": 0.0, "contactSlop": 0.0},
                  {"contactProcessingThreshold": 0.0}),
}

URDF = f"""<?xml version="1.0"?>
<robot name="pendulum">
  <link name="pivot"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="rod">
    <inertial><origin xyz="0 0 {-L / 2}"/><mass value="{MASS}"/>
      <inertia ixx="{MASS * L * L / 12}" iyy="{MASS * L * L / 12}" izz="{MASS * L * L / 240}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 {-L}"/><geometry><sphere radius="{RADIUS}"/></geometry></collision>
  </link>
  <joint name="hinge" type="continuous"><parent link="pivot"/><child link="rod"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/><dynamics damping="0" friction="0"/></joint>
</robot>
"""


@contextlib.contextmanager
def _quiet(fds=(1,)):
    """PyBullet prints from C to the process's stdout (and its build time to stderr): keep it
    off ours (for --json)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved, null = [os.dup(fd) for fd in fds], os.open(os.devnull, os.O_WRONLY)
    for fd in fds:
        os.dup2(null, fd)
    try:
        yield
    finally:
        import ctypes
        import ctypes.util
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").fflush(None)
        for fd, s in zip(fds, saved):
            os.dup2(s, fd)
            os.close(s)
        os.close(null)


with _quiet((1, 2)):
    import pybullet as p


def first_contact(dt: float, setting: str, e: float = 1.0) -> dict:
    """Drop the pendulum from the horizontal: the first contact's e_eff, the one-step rule, the plastic bound."""
    params, dynamics = SETTINGS[setting]
    with _quiet():
        client = p.connect(p.DIRECT)
    try:
        fd, path = tempfile.mkstemp(suffix=".urdf")
        with os.fdopen(fd, "w") as fh:
            fh.write(URDF)
        with _quiet():
            body = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        os.unlink(path)
        plane = p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client), -1,
                                  [0, 0, -(DEPTH + RADIUS)], physicsClientId=client)
        p.setGravity(0, 0, -G, physicsClientId=client)
        p.setPhysicsEngineParameter(fixedTimeStep=dt, numSubSteps=0, physicsClientId=client, **params)
        for b, link, r in ((body, 0, 1.0), (plane, -1, e)):
            p.changeDynamics(b, link, restitution=r, lateralFriction=0.0, linearDamping=0.0, angularDamping=0.0,
                             physicsClientId=client, **dynamics)
        p.setJointMotorControl2(body, 0, p.VELOCITY_CONTROL, force=0.0, physicsClientId=client)
        p.resetJointState(body, 0, math.pi / 2, 0.0, physicsClientId=client)  # horizontal, at rest

        def joint():
            return p.getJointState(body, 0, physicsClientId=client)[:2]

        states, dists = [joint()], []
        first = last = None
        for n in range(int(2.0 / dt)):
            p.stepSimulation(physicsClientId=client)
            cps = p.getContactPoints(body, plane, physicsClientId=client)
            dists.append(min((c[8] for c in cps), default=math.inf))  # at the step's start
            force = sum(c[9] for c in cps)
            states.append(joint())
            if first is None and force > 0.0:
                first = n
            # the first run of impulse steps after which the tip moves away (θ̇ > 0) ends the contact
            if first is not None and force == 0.0 and states[-1][1] > 0.0:
                last = n
                break
            if first is not None and (n - first) * dt > STUCK:
                break  # no rebound: the tip stays on the plane
        if first is None:
            raise RuntimeError(f"no contact within 2 s (dt = {dt}, {setting})")
        theta, w_minus = states[first]  # the first impulse step starts here (w < 0: swinging down)
        w_plus = states[last][1] if last is not None else 0.0
        accel = (states[first][1] - states[first - 1][1]) / dt  # θ̈, one step earlier (free motion)
        u = abs(w_minus + dt * accel)  # the approach rate after the step's forces
        J = L * math.sin(theta)  # the tip's normal velocity per unit θ̇
        erp = params.get("contactERP", ERP_DEFAULT)
        slop = params.get("contactSlop", SLOP_DEFAULT)
        d = dists[first] + slop  # the solver's distance
        target = e * J * u - d / dt if d > 0.0 else e * J * u + erp * (-d) / dt  # normal velocity [m/s]
        return {"setting": setting, "time_step": dt, "e": e, "e_eff": -w_plus / w_minus, "stuck": last is None,
                "approach_speed": abs(J * w_minus), "distance": dists[first], "phase": abs(dists[first]) / abs(J * w_minus * dt),
                "one_step_rule": target / (J * abs(w_minus)), "plastic_bound": e * dt * abs(accel) / abs(w_minus),
                "rule_error_bound": (3.0 * G / (2.0 * L)) * dt * dt}
    finally:
        p.disconnect(client)


def still_holds(rows) -> list[str]:
    """What of the finding a run no longer shows (empty: reproduced): (a) at PyBullet's defaults
    the two shorter steps are nearly plastic (e_eff < e/2, the one-step rule leaving the tip
    approaching); (b) without predictive contacts the default error reduction pushes out on
    top of the restitution (e_eff above the corrected settings' at every step)."""
    by = {(r["setting"], r["time_step"]): r for r in rows}
    steps = sorted({r["time_step"] for r in rows})
    gone = []
    for dt in steps[:2]:
        r = by["defaults", dt]
        if not (r["e_eff"] < 0.5 * r["e"] and r["one_step_rule"] <= 0.0):
            gone.append(f"defaults at dt = {dt:.3g} s restitute e_eff = {r['e_eff']:.4f}")
    for dt in steps:
        r, c = by["no-predictive", dt], by["corrected", dt]
        if not r["e_eff"] > c["e_eff"] + 1e-6:
            gone.append(f"no push-out of the default error reduction at dt = {dt:.3g} s "
                        f"(e_eff {r['e_eff']:.4f}, corrected {c['e_eff']:.4f})")
    return gone


def main(argv=None) -> int:
    """Exit 0 while the finding is reproduced, 10 when it is not (a fixed PyBullet)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    rows = [first_contact(dt, s) for s in SETTINGS for dt in TIME_STEPS]
    gone = still_holds(rows)
    if args.json:
        from importlib.metadata import version
        print(json.dumps({"pybullet": version("pybullet"), "rows": rows, "shown": not gone, "not_shown": gone}))
        return 10 if gone else 0
    print(f"{'setting':<15}{'dt [s]':>10}{'e_eff':>9}{'one-step rule':>15}{'plastic bound':>15}{'|v-| [m/s]':>12}"
          f"{'d [m]':>12}")
    for r in rows:
        print(f"{r['setting']:<15}{r['time_step']:>10.3g}{r['e_eff']:>9.4f}{r['one_step_rule']:>15.4f}"
              f"{r['plastic_bound']:>15.4f}{r['approach_speed']:>12.3f}{r['distance']:>12.3e}"
              f"{'  (stays on the plane)' if r['stuck'] else ''}")
    print("e = 1.  defaults: nearly plastic at short steps; no-predictive: the error reduction adds up to 0.08; "
          "corrected: e to first order")
    print("finding reproduced" if not gone else "finding NOT reproduced: " + "; ".join(gone))
    return 10 if gone else 0


if __name__ == "__main__":
    raise SystemExit(main())
