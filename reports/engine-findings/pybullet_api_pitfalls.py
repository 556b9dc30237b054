"""Two PyBullet API pitfalls the mbxval adapter works around: a stand-alone reproducer.

Needs only ``pybullet`` (3.2.7 measured):  python pybullet_api_pitfalls.py [--json]

1. ``changeDynamics`` on a link with a body-level argument (``maxJointVelocity`` or
   ``activationState``) among others silently drops the others: the link keeps its
   restitution and friction (PyBullet's 0 and 0.5) instead of the values given.
2. ``calculateJacobian``'s ``localPosition`` is documented as "in link local coordinates
   around its center of mass", but PyBullet measures it from the URDF link frame's origin:
   for a rod whose centre of mass sits 0.3 m from its joint, the Jacobian of its tip (1 m from
   the joint) is right with localPosition = tip - joint and wrong with tip - centre of mass
   (bullet3 issue 4668).  The check compares both with the tip's velocity from
   ``getLinkState(computeLinkVelocity)``: v_com + ω × (p_tip - p_com).

Exit 0 while both are reproduced, 10 when either is not.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import tempfile


@contextlib.contextmanager
def _quiet(fds=(1,)):
    """PyBullet prints from C to stdout (its build time to stderr): keep it off ours."""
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

COM, TIP = 0.3, 1.0  # [m] from the joint
URDF = f"""<?xml version="1.0"?>
<robot name="rod">
  <link name="pivot"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="rod">
    <inertial><origin xyz="0 0 {-COM}"/><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 {-TIP}"/><geometry><sphere radius="0.01"/></geometry></collision>
  </link>
  <joint name="hinge" type="continuous"><parent link="pivot"/><child link="rod"/><axis xyz="0 1 0"/></joint>
</robot>
"""


def _load(client):
    fd, path = tempfile.mkstemp(suffix=".urdf")
    with os.fdopen(fd, "w") as fh:
        fh.write(URDF)
    with _quiet():
        body = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    os.unlink(path)
    return body


def change_dynamics_drops_arguments(client) -> dict:
    out = {}
    for extra in ({}, {"maxJointVelocity": 1e3}, {"activationState": p.ACTIVATION_STATE_DISABLE_SLEEPING}):
        body = _load(client)
        p.changeDynamics(body, 0, restitution=0.7, lateralFriction=0.0, physicsClientId=client, **extra)
        info = p.getDynamicsInfo(body, 0, physicsClientId=client)
        out[", ".join(extra) or "alone"] = {"restitution": info[5], "lateral_friction": info[1]}
    return out


def jacobian_local_position(client) -> dict:
    body = _load(client)
    theta, omega = 0.7, 1.3
    p.resetJointState(body, 0, theta, omega, physicsClientId=client)
    st = p.getLinkState(body, 0, computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=client)
    v_com, w = st[6], st[7]
    R = p.getMatrixFromQuaternion(st[1])
    r = [R[3 * i + 2] * -(TIP - COM) for i in range(3)]  # tip - com, world (the rod's -z axis)
    v_tip = [v_com[i] + (w[(i + 1) % 3] * r[(i + 2) % 3] - w[(i + 2) % 3] * r[(i + 1) % 3]) for i in range(3)]
    out = {"tip_velocity": v_tip}
    for name, local in (("from the link frame (joint)", [0, 0, -TIP]), ("from the centre of mass (documented)",
                                                                         [0, 0, -(TIP - COM)])):
        J = p.calculateJacobian(body, 0, local, [theta], [omega], [0.0], physicsClientId=client)[0]
        v = [J[i][0] * omega for i in range(3)]
        out[name] = {"velocity": v, "error": math.dist(v, v_tip)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    with _quiet():
        client = p.connect(p.DIRECT)
    try:
        drops = change_dynamics_drops_arguments(client)
        jac = jacobian_local_position(client)
    finally:
        p.disconnect(client)
    speed = math.hypot(*jac["tip_velocity"])
    parts = {"change_dynamics": drops["alone"]["restitution"] == 0.7
             and all(v["restitution"] != 0.7 for k, v in drops.items() if k != "alone"),
             "jacobian_frame": jac["from the link frame (joint)"]["error"] < 1e-12 * speed
             and jac["from the centre of mass (documented)"]["error"] > 1e-3 * speed}
    if args.json:
        from importlib.metadata import version
        print(json.dumps({"pybullet": version("pybullet"), "change_dynamics": drops, "jacobian": jac, "parts": parts,
                          "shown": all(parts.values())}))
    else:
        for k, v in drops.items():
            print(f"changeDynamics(link, restitution=0.7, lateralFriction=0{', ' + k if k != 'alone' else ''}): "
                  f"restitution {v['restitution']}, friction {v['lateral_friction']}")
        for k in ("from the link frame (joint)", "from the centre of mass (documented)"):
            print(f"calculateJacobian localPosition {k}: tip velocity error {jac[k]['error']:.3g} m/s "
                  f"(tip speed {speed:.3g} m/s)")
        print("both reproduced" if all(parts.values()) else f"not reproduced: {[k for k, v in parts.items() if not v]}")
    return 0 if all(parts.values()) else 10


if __name__ == "__main__":
    raise SystemExit(main())
