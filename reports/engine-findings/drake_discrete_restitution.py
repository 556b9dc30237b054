"""Drake's discrete contact takes restitution from a conservative wall: a stand-alone reproducer.

Needs only ``drake`` (pydrake; 1.51.1 measured) and NumPy:
python drake_discrete_restitution.py [--json]

A body of mass m = 1 kg on a prismatic joint (one degree of freedom, normal to the wall)
carries a sphere (radius 1 cm) and moves at v0 = 1 m/s towards a ``HalfSpace``; point
contact (``ContactModel.kPoint``), stiffness k, Hunt–Crossley dissipation 0 on both
geometries (each gets 2k: Drake combines k_A k_B / (k_A + k_B) = k), no friction, no gravity
(so the approach and rebound speeds are those of the free flights, exact; the contact is a
linear spring k x, conservative, and its restitution is exactly 1).  This is the wall of
mbxval's ``drake-discrete`` engine (``engines/drake/build.py``) on a single point: the
plant is a discrete ``MultibodyPlant(time_step=h)`` with Drake's default discrete contact
approximation (``kLagged``), stepped by its periodic discrete update.  Measured:
e_eff = -v⁺/v0 after the body has left the wall.

The plant's step treats the contact force implicitly (the force of the penetration at the
end of the step), and an implicit step of a spring damps it: e_eff depends on ω h alone
(ω = sqrt(k/m), the contact's angular frequency), is about exp(-π ω h / 2) (the backward-
Euler spring's damping over the contact's half period, π/(ω h) steps) while ω h is small,
and so converges to 1 as h → 0, at first order -- but it needs ω h <= 0.006 to keep e within
1 %.  Around ω h ~ 1 it restitutes 0.28 to 0.48; for ω h >> 1 (a near-rigid wall) the
contact lasts one step and the rebound is only the step's push-out of the penetration p it
starts from: e_eff ≈ p/(v0 h), anything from 0 to 1 whatever e, decided by where within a step
the sphere reaches the wall (its phase s: p = (1 - s) v0 h).  s is varied over 0.1 ... 0.9.

A continuous plant (time_step = 0, Drake's error-controlled RK3 at accuracy 1e-10) on the
same wall restitutes 1 to 1e-6: the loss is the discrete step's, not the model's.

Exit 0 while the finding is shown, 10 when it is not (a Drake whose discrete contact keeps
the energy); ``--json`` prints one JSON line with the numbers and ``shown``.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys

import numpy as np
from pydrake.geometry import AddContactMaterial, HalfSpace, ProximityProperties, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction
from pydrake.multibody.tree import PrismaticJoint, SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

MASS, RADIUS, SPEED = 1.0, 0.01, 1.0  # [kg], [m], approach speed [m/s]
STIFFNESSES = (1e4, 1e6)  # [N/m]: omega = 100 and 1000 rad/s
OMEGA_H = (10.0, 1.0, 0.1, 0.01, 0.001)  # the step h as omega h
PHASES = (0.1, 0.3, 0.5, 0.7, 0.9)  # where within a step the sphere reaches the wall


def _material(stiffness: float) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=0.0, point_stiffness=2.0 * stiffness,
                       friction=CoulombFriction(0.0, 0.0), properties=props)
    return props


def build(stiffness: float, time_step: float):
    """The body, its sphere and the wall as a diagram; (diagram, plant, approximation name)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step)
    body = plant.AddRigidBody("body", SpatialInertia(MASS, np.zeros(3), UnitInertia.SolidSphere(RADIUS)))
    plant.AddJoint(PrismaticJoint("z", plant.world_frame(), body.body_frame(), [0.0, 0.0, 1.0]))
    plant.RegisterCollisionGeometry(plant.world_body(), HalfSpace.MakePose([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]),
                                    HalfSpace(), "wall", _material(stiffness))
    plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(RADIUS), "sphere", _material(stiffness))
    plant.set_contact_model(ContactModel.kPoint)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    if time_step > 0:
        # the discrete update evaluated directly (EvalUniquePeriodicDiscreteUpdate) needs live ports
        plant.SetUseSampledOutputPorts(False)
    plant.Finalize()
    approximation = plant.get_discrete_contact_approximation().name if time_step > 0 else "continuous"
    return builder.Build(), plant, approximation


def discrete_restitution(stiffness: float, omega_h: float) -> dict:
    """e_eff over the phases of one (k, h): the discrete plant stepped until the body has left."""
    omega = math.sqrt(stiffness / MASS)
    h = omega_h / omega
    diagram, plant, approximation = build(stiffness, h)
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    n_steps = int(2 + 1 + 3.0 * math.pi / omega_h) + 10  # 2-3 steps of flight, the contact three times over
    e_eff = []
    for s in PHASES:
        context.SetTime(0.0)
        plant.SetPositions(plant_context, [RADIUS + (2.0 + s) * SPEED * h])
        plant.SetVelocities(plant_context, [-SPEED])
        for _ in range(n_steps):
            state = diagram.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).CopyToVector()
            context.SetDiscreteState(0, state)
        z, v = state
        if not (z > RADIUS and v > 0.0):
            raise RuntimeError(f"k = {stiffness:g}, omega h = {omega_h:g}, phase {s}: the body has not left "
                               f"the wall (z - r = {z - RADIUS:.3g} m, v = {v:.3g} m/s)")
        e_eff.append(v / SPEED)
    return {"stiffness": stiffness, "omega": omega, "time_step": h, "omega_h": omega_h,
            "approximation": approximation, "e_eff": e_eff, "e_eff_mean": float(np.mean(e_eff)),
            "implicit_spring": math.exp(-0.5 * math.pi * omega_h)}


def continuous_restitution(stiffness: float) -> float:
    """The same wall on a continuous plant (RK3 at accuracy 1e-10): the model's own restitution."""
    diagram, plant, _ = build(stiffness, 0.0)
    sim = Simulator(diagram)
    context = sim.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, [RADIUS + 1e-3])
    plant.SetVelocities(plant_context, [-SPEED])
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    sim.AdvanceTo(2e-3 + 3.0 * math.pi * math.sqrt(MASS / stiffness))
    return float(plant.GetVelocities(plant_context)[0]) / SPEED


def judge(rows, continuous) -> list[str]:
    """What of the finding a run no longer shows (empty: shown)."""
    gone = []
    for k, e in continuous.items():
        if abs(e - 1.0) > 1e-4:
            gone.append(f"the continuous plant restitutes {e:.6f} at k = {k:g} (the wall is not conservative)")
    for r in rows:
        loss = 1.0 - r["e_eff_mean"]
        if r["omega_h"] in (0.1, 1.0) and not loss > 0.1:
            gone.append(f"k = {r['stiffness']:g}, omega h = {r['omega_h']:g}: e_eff {r['e_eff_mean']:.4f} "
                        "(a loss of more than 0.1 expected)")
        if r["omega_h"] <= 0.01 and not 0.25 * math.pi * r["omega_h"] < loss < math.pi * r["omega_h"]:
            gone.append(f"k = {r['stiffness']:g}, omega h = {r['omega_h']:g}: loss {loss:.3g}, not about "
                        f"(pi/2) omega h = {0.5 * math.pi * r['omega_h']:.3g}")
    by_oh = {}
    for r in rows:
        by_oh.setdefault(r["omega_h"], []).append(r["e_eff"])
    for oh, es in by_oh.items():  # the loss is a function of omega h alone
        if np.max(np.ptp(np.array(es), axis=0)) > 0.02:
            gone.append(f"omega h = {oh:g}: e_eff differs between the stiffnesses ({es})")
    return gone


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON line with the numbers and 'shown'")
    args = ap.parse_args(argv)
    logging.getLogger("drake").setLevel(logging.ERROR)
    rows = [discrete_restitution(k, oh) for k in STIFFNESSES for oh in OMEGA_H]
    continuous = {k: continuous_restitution(k) for k in STIFFNESSES}
    gone = judge(rows, continuous)
    from importlib.metadata import version
    out = {"drake": version("drake"), "approximation": rows[0]["approximation"], "rows": rows,
           "continuous_e_eff": {f"{k:g}": e for k, e in continuous.items()}, "shown": not gone, "not_shown": gone}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"Drake {out['drake']}, discrete contact approximation {out['approximation']}: "
              f"a conservative point-contact wall (e = 1), approach {SPEED} m/s")
        print(f"{'k [N/m]':>9}{'h [s]':>10}{'omega h':>9}  {'e_eff at phases ' + str(PHASES):<44}"
              f"{'mean':>7}{'exp(-pi omega h/2)':>20}")
        for r in rows:
            es = " ".join(f"{e:.4f}" for e in r["e_eff"])
            print(f"{r['stiffness']:>9.0e}{r['time_step']:>10.1e}{r['omega_h']:>9g}  {es:<44}"
                  f"{r['e_eff_mean']:>7.4f}{r['implicit_spring']:>20.4f}")
        for k, e in continuous.items():
            print(f"continuous plant (RK3, accuracy 1e-10), k = {k:g}: e_eff = {e:.7f}")
        print("finding shown" if not gone else "finding NOT shown: " + "; ".join(gone))
    return 0 if not gone else 10


if __name__ == "__main__":
    sys.exit(main())
