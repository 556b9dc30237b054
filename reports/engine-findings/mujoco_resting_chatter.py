"""MuJoCo's soft wall does not let a body rest on it: a stand-alone reproducer.

Needs only ``mujoco`` (4.2.0 measured) and NumPy:  python mujoco_resting_chatter.py [--json]

A body of mass 1 kg on a vertical slide joint carries a sphere (radius 1 cm) resting on a
``plane`` under gravity g = 9.81 m/s²: released at rest exactly touching (contact distance
0), the state a body has when it is put on the wall or when its bounces have died out.  The
wall is mbxval's ``mujoco`` engine's (``engines/mujoco/build.py``, ``contact.py``): one
frictionless contact row (``condim="1"``), flat impedance d = 0.9999 (``solimp="d d 0.001
0.5 2"``), the direct ``solref="-k -b"`` of a no-tension spring-damper that restitutes e and
lasts T (k = ω_n², b = 2 ζ ω_n, ζ from e, ω_n T = (π - 2γ + sin 2γ)/cos γ, γ = asin ζ),
``diagexact`` on, Newton solver to 1e-12, RK4, timestep h = T/N.

MuJoCo's own rest state for this wall is the depth (1 - d) g/k (the soft constraint's leak of
the load; 1e-8 m at T = 1e-2 s), and a body started *there* stays there (the control row
``from rest depth``).  Started touching, it never gets there: it bounces on the wall for good,
a self-sustained cycle of period about T (half a contact, then a flight shorter than a step
or two), whose amplitude does not decay (the late window's equals the early one's; a linear
contact with this damping would have decayed by exp(-ζ ω_n 50 T): 1e-18 at e = 0.5, 5e-3 at
e = 0.9) and whose mean depth is 0.062 to 0.070 g T h, i.e. ∝ g T² at fixed steps per contact:
at the engine's T/20, 320 times MuJoCo's rest depth, the contact force's standard deviation
22 % of the weight.  The cycle shrinks with h (first order): the rest is reached only in the
limit h → 0.  MuJoCo's
default contact (``solref="0.02 1"``: critically damped, ``solimp="0.9 0.95 0.001 0.5 2"``)
does rest (the control row ``MuJoCo defaults``): the cycle belongs to an underdamped wall,
i.e. to one that restitutes.

Measured over 150 T: 50 T to settle, then two windows of 50 T; per window the mean and
half-range of the contact distance, the number of top reversals of the velocity (the cycle's
bounces) and the contact force's mean and standard deviation (from ``efc_force``) over m g.
Exit 0 while the finding is shown, 10 when it is not; ``--json`` prints one JSON line with the
numbers and ``shown``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import mujoco
import numpy as np

G, MASS, RADIUS, D = 9.81, 1.0, 0.01, 0.9999
SETTLE, WINDOW = 50, 50  # contact times T
CASES = [(e, T, n) for e in (0.5, 0.9) for T in (1e-2, 1e-3) for n in (20, 100)] + [(0.5, 1e-2, 400), (0.9, 1e-2, 400)]


def damping_ratio(e: float) -> float:
    """ζ of the no-tension spring-damper that restitutes e: e = exp(-tan γ (π - 2γ)), γ = asin ζ."""
    lo, hi = 0.0, 1.0 - 1e-15
    for _ in range(200):
        z = 0.5 * (lo + hi)
        g = math.asin(z)
        lo, hi = (z, hi) if math.exp(-math.tan(g) * (math.pi - 2.0 * g)) > e else (lo, z)
    return 0.5 * (lo + hi)


def wall(e: float, T: float):
    """(solref, solimp, ω_n, ζ) of the wall that restitutes e in a contact lasting T [s]."""
    z = damping_ratio(e)
    g = math.asin(z)
    wn = (math.pi - 2.0 * g + math.sin(2.0 * g)) / math.cos(g) / T
    return f"{-wn * wn!r} {-2.0 * z * wn!r}", f"{D} {D} 0.001 0.5 2", wn, z


def mjcf(solref: str, solimp: str, h: float) -> str:
    return f"""<mujoco>
  <option timestep="{h!r}" integrator="RK4" gravity="0 0 {-G}" solver="Newton" iterations="100"
          tolerance="1e-12" ls_tolerance="1e-12"><flag diagexact="enable"/></option>
  <worldbody>
    <geom name="wall" type="plane" size="0 0 1" condim="1" priority="1" solref="{solref}" solimp="{solimp}"/>
    <body name="body" pos="0 0 {RADIUS}">
      <joint name="z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{MASS}" diaginertia="1e-4 1e-4 1e-4"/>
      <geom name="sphere" type="sphere" size="{RADIUS}" condim="1" contype="1" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>"""


def run(solref: str, solimp: str, h: float, T: float, start: float = 0.0) -> dict:
    """The body released at rest at contact distance ``start`` [m], stepped 150 T; the windows' numbers."""
    model = mujoco.MjModel.from_xml_string(mjcf(solref, solimp, h))
    data = mujoco.MjData(model)
    data.qpos[0] = start
    n = int(round(T / h))
    for _ in range(SETTLE * n):
        mujoco.mj_step(model, data)
    windows = []
    for _ in range(2):
        gap, vel, force = np.empty(WINDOW * n), np.empty(WINDOW * n), np.empty(WINDOW * n)
        for i in range(WINDOW * n):
            mujoco.mj_step(model, data)
            gap[i], vel[i] = data.qpos[0], data.qvel[0]
            force[i] = data.efc_force[:data.nefc].sum()
        floor = 1e-3 * G * h  # velocities below it are at rest
        reversals = int(np.sum((vel[:-1] > floor) & (vel[1:] < -floor)))
        windows.append({"mean_gap": float(gap.mean()), "half_range": float(0.5 * np.ptp(gap)),
                        "max_gap": float(gap.max()), "bounces_per_T": reversals / WINDOW,
                        "force_mean": float(force.mean() / (MASS * G)), "force_std": float(force.std() / (MASS * G))})
    return {"windows": windows}


def measure() -> dict:
    rows = []
    for e, T, n in CASES:
        solref, solimp, wn, z = wall(e, T)
        r = run(solref, solimp, T / n, T)
        rest = (1.0 - D) * G / wn**2
        late = r["windows"][1]
        rows.append({"e": e, "T": T, "steps_per_contact": n, "h": T / n, "damping_ratio": z,
                     "rest_depth": rest, **r, "depth_over_rest": -late["mean_gap"] / rest,
                     "depth_over_gTh": -late["mean_gap"] / (G * T * T / n),
                     "decay": late["half_range"] / r["windows"][0]["half_range"],
                     "linear_decay": math.exp(-z * wn * WINDOW * T)})
    controls = {}
    solref, solimp, wn, _ = wall(0.5, 1e-2)
    controls["from rest depth"] = run(solref, solimp, 1e-4, 1e-2, start=-(1.0 - D) * G / wn**2)
    controls["MuJoCo defaults"] = run("0.02 1", "0.9 0.95 0.001 0.5 2", 1e-3, 2e-2)
    return {"rows": rows, "controls": controls}


def judge(m: dict) -> list[str]:
    """What of the finding a run no longer shows (empty: shown)."""
    gone = []
    for r in m["rows"]:
        late, where = r["windows"][1], f"e = {r['e']}, T = {r['T']:g}, h = T/{r['steps_per_contact']}"
        if not late["half_range"] > 10.0 * r["rest_depth"]:
            gone.append(f"{where}: the body rests (half-range {late['half_range']:.3g} m)")
        if not r["decay"] > 0.5:
            gone.append(f"{where}: the motion decays ({r['decay']:.3g} from one window to the next)")
        if not late["bounces_per_T"] > 0.5:
            gone.append(f"{where}: {late['bounces_per_T']:.3g} bounces per contact time")
    by = {(r["e"], r["T"], r["steps_per_contact"]): r for r in m["rows"]}
    for e in (0.5, 0.9):  # depth ∝ h at fixed T: T/20 -> T/100 -> T/400
        d = [-by[e, 1e-2, n]["windows"][1]["mean_gap"] for n in (20, 100, 400)]
        if not d[0] > d[1] > d[2]:
            gone.append(f"e = {e}: the depth does not shrink with h ({d})")
    for name, c in m["controls"].items():
        w = c["windows"][1]
        if not w["half_range"] < 1e-6 * abs(w["mean_gap"]):
            gone.append(f"control '{name}' does not rest (half-range {w['half_range']:.3g} m)")
    return gone


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON line with the numbers and 'shown'")
    args = ap.parse_args(argv)
    m = measure()
    gone = judge(m)
    out = {"mujoco": mujoco.__version__, **m, "shown": not gone, "not_shown": gone}
    if args.json:
        print(json.dumps(out))
        return 0 if not gone else 10
    print(f"MuJoCo {out['mujoco']}: a 1 kg body released at rest touching the wall (d = {D}, RK4), windows "
          f"[{SETTLE}, {SETTLE + WINDOW}] T and [{SETTLE + WINDOW}, {SETTLE + 2 * WINDOW}] T")
    print(f"{'e':>4}{'T [s]':>7}{'h':>7}{'depth [m]':>11}{'half-range':>12}{'late/early':>11}{'linear':>9}"
          f"{'bounces/T':>10}{'force std/mg':>13}{'depth/rest':>11}{'depth/gTh':>10}")
    for r in m["rows"]:
        w = r["windows"][1]
        print(f"{r['e']:>4}{r['T']:>7g}{'T/' + str(r['steps_per_contact']):>7}{-w['mean_gap']:>11.3g}"
              f"{w['half_range']:>12.3g}{r['decay']:>11.3f}{r['linear_decay']:>9.1e}{w['bounces_per_T']:>10.2f}"
              f"{w['force_std']:>13.3g}{r['depth_over_rest']:>11.0f}{r['depth_over_gTh']:>10.3f}")
    for name, c in m["controls"].items():
        w = c["windows"][1]
        print(f"control {name}: depth {-w['mean_gap']:.3g} m, half-range {w['half_range']:.2g} m, "
              f"force std/mg {w['force_std']:.2g}")
    print("finding shown" if not gone else "finding NOT shown: " + "; ".join(gone))
    return 0 if not gone else 10


if __name__ == "__main__":
    sys.exit(main())
