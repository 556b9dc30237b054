"""Exudyn models of the triple physical pendulum, built from :class:`PhysicalParams` (SI units).

Two formulations of the same chain (conventions of ``mbxval.reference.params``: world x
right, y up, O1 at the origin, rod i hangs from O_i along its local -y axis):

* :func:`build_tree` -- minimal coordinates: one ``ObjectKinematicTree`` with three
  ``RevoluteZ`` joints on a ``NodeGenericODE2`` holding the RELATIVE joint angles
  theta = (psi1, psi2 - psi1, psi3 - psi2) (``psi = RELATIVE @ theta``).  Gravity is the
  tree's own ``gravity``; the joint dampers c̄_i are the tree's ``jointDControlVector`` (a D
  controller on the relative joint velocity is exactly a viscous damper at that joint,
  torque -c̄_i theta_i' on link i and the reaction on its parent); the forcing
  q̄1 cos(ω̄1 τ) is a ``LoadCoordinate`` on joint 1 whose load function is an Exudyn
  *symbolic* user function (evaluated in C++, no Python call per stage).  Optionally a
  compliant wall (:func:`add_penalty_contacts`) as the tree's symbolic forceUserFunction.
* :func:`build_redundant` -- redundant coordinates: three ``ObjectRigidBody2D`` (node at the
  centre of mass, coordinates x, y, phi with phi_i = psi_i), three ``ObjectJointRevolute2D``
  (ground-rod 1, rod 1-rod 2, rod 2-rod 3), gravity as ``LoadMassProportional``, dampers as
  ``ObjectConnectorCoordinateSpringDamper`` between the rotation coordinates (rod 1 against a
  ground coordinate), the forcing as a symbolic ``LoadCoordinate`` on phi_1.

Both expose markers at the joint points O2, O3 and the tip O4, from which the engines read
the gaps of Eq. 36, their rates and Jacobians.

The rigid wall's resting contact (:func:`add_wall_joints`): one ``ObjectJointSpherical`` per
point, between a ground marker on the wall (y = -h) and the point's marker, with only the
normal axis constrained (``constrainedAxes = [0, 1, 0]``: y(O_k) = -h, sliding free, no
friction) and ``activeConnector = False`` until the point is held; Exudyn's implicit solver
enforces an active one (velocity level, index 2) and its Lagrange multiplier is the wall's
normal force (the joint's ``Force`` output).  Nothing here evaluates the reference model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import exudyn as exu
import numpy as np
from exudyn.advancedUtilities import CreateSymbolicUserFunction
from exudyn.itemInterface import (
    LoadCoordinate,
    LoadMassProportional,
    MarkerBodyMass,
    MarkerBodyPosition,
    MarkerKinematicTreeRigid,
    MarkerNodeCoordinate,
    NodeGenericODE2,
    NodePointGround,
    NodeRigidBody2D,
    ObjectConnectorCoordinateSpringDamper,
    ObjectGround,
    ObjectJointRevolute2D,
    ObjectJointSpherical,
    ObjectKinematicTree,
    ObjectRigidBody2D,
    SensorKinematicTree,
)

from mbxval.reference.params import PhysicalParams

from .chunks import Recorders, add_recorders, finish_recorders

__all__ = ["RELATIVE", "RELATIVE_INV", "TreeModel", "RedundantModel", "build_tree",
           "build_redundant", "simulation_settings", "chain_points", "add_wall_joints"]

#: psi = RELATIVE @ theta (absolute angles from relative joint angles), shape (3, 3)
RELATIVE = np.tril(np.ones((3, 3)))
#: theta = RELATIVE_INV @ psi
RELATIVE_INV = np.linalg.inv(RELATIVE)


def simulation_settings(solver: str, step: float, *, rtol: float = 1e-10, atol: float = 1e-12,
                        newton_rtol: float = 1e-10, newton_atol: float = 1e-10) -> exu.SimulationSettings:
    """Settings for stepping a solver by hand: no files, no console output.

    Args:
        solver: 'rk4' (RK44, fixed step), 'dopri5' (DOPRI5, automatic step size, absolute
            tolerance max(atol, rtol) on the physical coordinates and rates, see below) or
            'trapezoidal' (implicit trapezoidal rule = Newmark beta=1/4, gamma=1/2, with
            index-2 constraints: Exudyn's TrapezoidalIndex2).
        step: physical step [s] (the maximum step for DOPRI5).
    """
    ss = exu.SimulationSettings()
    ss.solution.file.write = False
    ss.solution.sensors.active = False  # switched on only while a chunk is recorded (.chunks)
    ss.solution.sensors.writePeriod = 0.0  # then: every step
    ss.solution.restart.write = False
    ss.show.computationTime = False
    ss.show.statistics = False
    ti = ss.timeIntegration
    ti.verboseMode = 0
    ti.stepInformation = 0
    ti.startTime = 0.0
    ti.endTime = step
    ti.numberOfSteps = 1
    # with adaptiveStep = False the explicit solver recomputes the time from the step index
    # (t = startTime + i h), i.e. it would restart the clock at every SolveSteps call
    ti.adaptiveStep = True
    if solver == "rk4":
        ti.solverType = exu.DynamicSolverType.RK44
        ti.automaticStepSize = False
    elif solver == "dopri5":
        ti.solverType = exu.DynamicSolverType.DOPRI5
        ti.automaticStepSize = True
        # Exudyn's DOPRI5 scales the error of coordinate i by atol + max(x_i, x0_i) rtol -- signed
        # (CSolverExplicit.cpp) -- which vanishes where a coordinate or rate passes -atol/rtol
        # (-0.01 rad or rad/s at the scenarios' tolerances): the error estimate is then huge,
        # the step drops to the minimum and, once the minimum is reached, is rejected forever
        # (a hang inside one SolveSteps call).  So the relative part is folded into a purely
        # absolute tolerance at the coordinates' unit scale, max(atol, rtol), with rtol 0
        ti.relativeTolerance = 0.0
        ti.absoluteTolerance = max(atol, rtol)
        # and the minimum step stays above the clock's round-off (a step below one ulp of
        # the time would not advance it): 1e-9 of the step, > ulp(τ) up to τ ~ 1e4 s
        ti.minimumStepSize = 1e-9 * step
    elif solver == "trapezoidal":
        ti.solverType = exu.DynamicSolverType.TrapezoidalIndex2
        ga = ti.generalizedAlpha
        # MainSolverImplicitSecondOrder reads these (only SolveDynamic maps the solver type)
        ga.useNewmark = True
        ga.useIndex2Constraints = True
        ga.newmarkBeta = 0.25
        ga.newmarkGamma = 0.5
        ga.spectralRadius = 1.0
        # the steppers set consistent accelerations and multipliers themselves (KKT, see
        # steppers.py); Exudyn's own initial solve would warn on a singular start
        ga.computeInitialAccelerations = False
        ti.newton.relativeTolerance = newton_rtol
        ti.newton.absoluteTolerance = newton_atol
    else:  # pragma: no cover - callers validate
        raise ValueError(f"solver {solver!r}")
    return ss


def _symbolic_load(mbs, load, amplitude: float, frequency: float):
    """Make ``load`` (a LoadCoordinate) q̄ cos(ω̄ τ) through an Exudyn symbolic user function."""
    amp, omega = float(amplitude), float(frequency)

    def forcing(mbs, t, load):  # recorded once by Exudyn's symbolic tracer, then C++ only
        return amp * exu.symbolic.cos(omega * t)

    fn = CreateSymbolicUserFunction(mbs, forcing, "loadUserFunction", itemTypeName="LoadCoordinate")
    mbs.SetLoadParameter(load, "loadUserFunction", fn)
    return fn  # must stay alive as long as the system


@dataclass
class TreeModel:
    """An assembled minimal-coordinate system.

    Attributes:
        points: markers at O2, O3, O4 (constraints 1, 2, 3 of Eq. 36).
        contacts: the item carrying the penalty wall (the tree), or empty.
        penalty_modes: the penalty law's branch of each point (Exudyn symbolic Reals, see
            :func:`add_penalty_contacts`), or empty.
        walls: the wall joints of O2, O3, O4 (:func:`add_wall_joints`), or empty.
        accelerations: ``SensorKinematicTree`` s of the points' accelerations (for the wall
            constraints' velocity-product terms), or empty.
        recorders: the sensors that record chunks of steps (:mod:`.chunks`), or None.
        keep: symbolic user functions that must outlive the system.
    """

    physical: PhysicalParams
    SC: object
    mbs: object
    node: object
    tree: object
    points: list
    contacts: list = field(default_factory=list)
    penalty_modes: list = field(default_factory=list)
    walls: list = field(default_factory=list)
    accelerations: list = field(default_factory=list)
    recorders: Recorders | None = None
    keep: list = field(default_factory=list)


def build_tree(ph: PhysicalParams, *, penalty: tuple[float, float] | None = None,
               wall_joints: bool = False, record: bool = False) -> TreeModel:
    """Minimal-coordinate chain (see the module docstring); ``penalty = (k [N/m], e)`` adds
    compliant wall contacts at O2, O3, O4 (:func:`add_penalty_contacts`); ``wall_joints`` the
    (inactive) rigid-wall joints of :func:`add_wall_joints` and acceleration sensors at the
    points (a system for Exudyn's implicit solver: the explicit solvers take no joints);
    ``record`` the sensors that record chunks of steps (:func:`.chunks.add_recorders`: the
    points' positions, the coordinates and rates)."""
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    node = mbs.AddNode(NodeGenericODE2(referenceCoordinates=[0.0] * 3, initialCoordinates=[0.0] * 3,
                                       initialCoordinates_t=[0.0] * 3, numberOfODE2Coordinates=3))
    lengths, e, m, J = ph.length, ph.com, ph.mass, ph.inertia
    eye = np.eye(3)
    tree = mbs.AddObject(ObjectKinematicTree(
        nodeNumber=node,
        jointTypes=[exu.JointType.RevoluteZ] * 3,
        linkParents=[-1, 0, 1],
        jointTransformations=exu.Matrix3DList([eye] * 3),
        # joint i sits at O_i: the origin, then l_{i-1} down the parent's local -y axis
        jointOffsets=exu.Vector3DList([[0.0, 0.0, 0.0], [0.0, -lengths[0], 0.0], [0.0, -lengths[1], 0.0]]),
        # only J_zz matters in the plane; the other two entries just keep the tensor regular
        linkInertiasCOM=exu.Matrix3DList([np.diag([J[i], J[i], J[i]]) for i in range(3)]),
        linkCOMs=exu.Vector3DList([[0.0, -e[i], 0.0] for i in range(3)]),
        linkMasses=list(m),
        gravity=[0.0, -ph.gravity, 0.0],
        jointDControlVector=list(ph.joint_damping),
        # Assemble wants all four control vectors once one of them is given
        jointPControlVector=[0.0] * 3,
        jointPositionOffsetVector=[0.0] * 3,
        jointVelocityOffsetVector=[0.0] * 3,
    ))
    points = [mbs.AddMarker(MarkerKinematicTreeRigid(objectNumber=tree, linkNumber=i,
                                                     localPosition=[0.0, -lengths[i], 0.0]))
              for i in range(3)]
    model = TreeModel(physical=ph, SC=SC, mbs=mbs, node=node, tree=tree, points=points)
    joint1 = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=node, coordinate=0))
    load = mbs.AddLoad(LoadCoordinate(markerNumber=joint1, load=0.0))
    model.keep.append(_symbolic_load(mbs, load, ph.forcing_amplitude, ph.forcing_frequency))
    if penalty is not None and math.isfinite(ph.wall_depth):
        add_penalty_contacts(model, *penalty)
    if wall_joints and math.isfinite(ph.wall_depth):
        model.walls = add_wall_joints(mbs, points, ph.wall_depth)
        acc = exu.OutputVariableType.Acceleration
        model.accelerations = [mbs.AddSensor(SensorKinematicTree(
            objectNumber=tree, linkNumber=i, localPosition=[0.0, -lengths[i], 0.0], outputVariableType=acc,
            writeToFile=False)) for i in range(3)]
    if record:
        model.recorders = add_recorders(mbs, points, [node], lengths, ph.wall_depth)
    mbs.Assemble()
    if record:
        model.recorders = finish_recorders(model.recorders, mbs)
    return model


def add_wall_joints(mbs, points, depth: float) -> list:
    """The rigid wall y = -depth for the markers ``points`` (O2, O3, O4) as Exudyn joints.

    One ``ObjectJointSpherical`` per point between a ground marker at (0, -depth) and the
    point, constraining only the global y axis (the relative x, z are free: the point slides
    on the wall without friction), inactive (``activeConnector = False``: its multipliers are
    zero and it constrains nothing) until the engine holds the point.  Exudyn writes the
    joint's equations as M q'' + C_qᵀ λ = f with C = p(point) - p(ground), so the wall's
    upward normal force on the point is -λ_y (the joint's ``Force`` output, y component).
    """
    ground = mbs.AddObject(ObjectGround())
    walls = []
    for marker in points:
        anchor = mbs.AddMarker(MarkerBodyPosition(bodyNumber=ground, localPosition=[0.0, -float(depth), 0.0]))
        walls.append(mbs.AddObject(ObjectJointSpherical(markerNumbers=[anchor, marker], constrainedAxes=[0, 1, 0],
                                                        activeConnector=False)))
    return walls


def _record_tree_force(mbs, tree, function, n: int):
    """Install ``function(mbs, t, itemNumber, q, q_t) -> list of n`` as the tree's symbolic
    ``forceUserFunction``.

    ``CreateSymbolicUserFunction`` records StdVector arguments as *empty* symbolic vectors,
    so a function that reads q[0] cannot be recorded through it; here the arguments are
    recorded as n-vectors with Exudyn's symbolic API and handed to
    ``symbolic.UserFunction.SetUserFunctionFromDict`` directly.
    """
    sym = exu.symbolic
    recording = sym.GetRecording()
    sym.SetRecording(True)
    try:
        args = [mbs, sym.Real("t", 0.0), sym.Real("itemNumber", 0), sym.Vector("q", [0.0] * n),
                sym.Vector("q_t", [0.0] * n)]
        result = sym.Vector(function(*args))
    finally:
        sym.SetRecording(recording)
    fn = sym.UserFunction()
    fn.SetUserFunctionFromDict(mbs, {"functionName": function.__name__, "argList": args,
                                     "argTypeList": ["MainSystem", "Real", "Index", "StdVector", "StdVector"],
                                     "returnValue": result, "returnType": "StdVector"},
                               "forceUserFunction", tree, "None")
    mbs.SetObjectParameter(tree, "forceUserFunction", fn)
    return fn


def add_penalty_contacts(model: TreeModel, stiffness: float, restitution: float):
    """Compliant wall at y = -h for O2, O3, O4, as the tree's symbolic ``forceUserFunction``
    (generalised joint forces, evaluated in C++ at every stage; explicit solvers honour it).

    Contact law (penetration δ_k = -(y_k + h) > 0 of point k, normal force N_k >= 0 up):
    N_k = k δ_k while the point moves into the wall (y_k' < 0) and N_k = e² k δ_k while it
    moves out; the generalised force is Q = Σ_k N_k ∂y_k/∂θ.  For a contact short against
    the motion (the rigid limit) the configuration is frozen and the normal motion is a
    1-DOF oscillator of effective mass m* = 1/(nᵀM⁻¹n): the work k δ_max²/2 stored on the
    way in equals m* v₋²/2, the way out returns e² of it, so the exit velocity is v₊ = e v₋
    for every m* and every impact speed -- the generalised Newton rule (Eq. 22) in the limit
    k -> inf.  (A linear dashpot gives an e that depends on m*, which changes along the chain
    and with the configuration; Hunt-Crossley one that depends on v₋; both would need m* or
    v₋ as extra state.)  With e -> 0 the unloading force vanishes: a plastic, sticky wall.

    The point kinematics inside the force law are the chain's (y_k = -Σ_{i<=k} l_i cos ψ_i,
    ψ = cumulative sums of θ), written in Exudyn symbolics; a test checks Q against
    Exudyn's own marker positions and Jacobians.  (Three ObjectConnectorCartesianSpringDamper
    on the tree markers give the same forces but make a step 3.5x dearer.)

    Branch of the law per point (``model.penalty_modes[k]``, an Exudyn symbolic Real the
    engine sets between solver calls, read by the C++ function): 0 -- by the sign of the
    point's velocity (the law above, what every impact uses); 1 -- k (loading) and 2 -- e² k
    (unloading) frozen over a call.  A point resting on the wall sits where the law is
    discontinuous (zero normal velocity: its force may lie anywhere in [e² k δ, k δ], a
    sliding mode on which error-controlled steps collapse and Newton iterations cycle), so
    the engine freezes its branch there (:mod:`.penalty`).
    """
    ph = model.physical
    k, e2, depth = float(stiffness), float(restitution) ** 2, float(ph.wall_depth)
    lengths = [float(v) for v in ph.length]
    sym = exu.symbolic
    modes = [sym.Real(f"penalty_branch_{id(model)}_{i}", 0.0) for i in range(3)]

    def penalty_wall(mbs, t, itemNumber, q, q_t):
        psi = [q[0], q[0] + q[1], q[0] + q[1] + q[2]]
        rate = [q_t[0], q_t[0] + q_t[1], q_t[0] + q_t[1] + q_t[2]]
        sin = [sym.sin(a) for a in psi]
        zero = 0.0 * psi[0]
        force = [zero, zero, zero]
        y, vy = zero, zero
        for kk in range(3):  # point O_{kk+2}
            y = y - lengths[kk] * sym.cos(psi[kk])
            vy = vy + lengths[kk] * sin[kk] * rate[kk]
            gap = y + depth
            mode = modes[kk]
            k_in, k_out = sym.Real(k), sym.Real(e2 * k)
            stiff = sym.IfThenElse(mode > 1.5, k_out, sym.IfThenElse(mode > 0.5, k_in, sym.IfThenElse(
                vy < 0.0, k_in, k_out)))
            normal = sym.IfThenElse(gap < 0.0, -stiff * gap, zero)
            for i in range(kk + 1):          # ∂y/∂ψ_i = l_i sin ψ_i, ∂ψ_i/∂θ_j = 1 for j <= i
                lever = normal * (lengths[i] * sin[i])
                for j in range(i + 1):
                    force[j] = force[j] + lever
        return force

    model.keep.append(_record_tree_force(model.mbs, model.tree, penalty_wall, 3))
    model.keep.extend(modes)
    model.penalty_modes = modes
    model.contacts.append(model.tree)


@dataclass
class RedundantModel:
    """An assembled redundant-coordinate system.

    Attributes:
        nodes, bodies: per rod; node i holds (x_ci, y_ci, phi_i) at ODE2 indices ``ltg[i]``.
        tops, points: markers at O_i (upper joint) and O_{i+1} (lower end) of rod i; the
            points are the contact points of constraints 1, 2, 3.
        joint_pairs: (body_a, local_a, body_b, local_b) of each revolute joint (body_a None:
            ground), for the constraints' velocity-product terms.
        joints: the three revolute joints.
        walls: the wall joints of O2, O3, O4 (:func:`add_wall_joints`; empty without a wall
            or without ``wall_joints``).
        point_locals: the contact points' positions in their bodies (for their accelerations).
        recorders: the sensors that record chunks of steps (:mod:`.chunks`), or None.
    """

    physical: PhysicalParams
    SC: object
    mbs: object
    nodes: list
    bodies: list
    tops: list
    points: list
    joint_pairs: list
    ltg: np.ndarray  # (3, 3) ODE2 indices of (x, y, phi) per rod
    joints: list = field(default_factory=list)
    walls: list = field(default_factory=list)
    point_locals: list = field(default_factory=list)
    recorders: Recorders | None = None
    keep: list = field(default_factory=list)


def chain_points(ph: PhysicalParams, psi, dpsi_dtau):
    """Centres of mass and their velocities from absolute angles (physical rates).

    Returns (c, v), shape (3, 2) each: c_i = O_i + e_i u_i, u_i = (sin psi_i, -cos psi_i),
    O_{i+1} = O_i + l_i u_i (the conventions of ``mbxval.reference.params``).
    """
    o = np.zeros(2)
    vo = np.zeros(2)
    c, v = np.zeros((3, 2)), np.zeros((3, 2))
    for i in range(3):
        u = np.array([math.sin(psi[i]), -math.cos(psi[i])])
        du = np.array([math.cos(psi[i]), math.sin(psi[i])]) * dpsi_dtau[i]
        c[i] = o + ph.com[i] * u
        v[i] = vo + ph.com[i] * du
        o = o + ph.length[i] * u
        vo = vo + ph.length[i] * du
    return c, v


def build_redundant(ph: PhysicalParams, psi0=(0.0, 0.0, 0.0), *, wall_joints: bool = True,
                    record: bool = False) -> RedundantModel:
    """Redundant-coordinate chain (see the module docstring), assembled at angles ``psi0``;
    ``wall_joints``: with the (inactive) joints of the wall (:func:`add_wall_joints`);
    ``record``: with the sensors that record chunks of steps (:func:`.chunks.add_recorders`:
    the points' positions, the coordinates, rates and accelerations)."""
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(ObjectGround())
    ground_node = mbs.AddNode(NodePointGround())
    origin = mbs.AddMarker(MarkerBodyPosition(bodyNumber=ground, localPosition=[0.0, 0.0, 0.0]))
    ground_rotation = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground_node, coordinate=0))
    c, _ = chain_points(ph, psi0, (0.0, 0.0, 0.0))
    nodes, bodies, tops, points, rotations = [], [], [], [], []
    for i in range(3):
        # reference coordinates zero: the ODE2 coordinates are the absolute x, y, phi
        n = mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[0.0, 0.0, 0.0],
                                        initialCoordinates=[c[i, 0], c[i, 1], float(psi0[i])]))
        b = mbs.AddObject(ObjectRigidBody2D(nodeNumber=n, mass=ph.mass[i], inertia=ph.inertia[i]))
        nodes.append(n)
        bodies.append(b)
        # the node is the centre of mass; O_i is e_i up the rod, O_{i+1} is l_i - e_i down
        tops.append(mbs.AddMarker(MarkerBodyPosition(bodyNumber=b, localPosition=[0.0, ph.com[i], 0.0])))
        points.append(mbs.AddMarker(MarkerBodyPosition(bodyNumber=b,
                                                       localPosition=[0.0, ph.com[i] - ph.length[i], 0.0])))
        rotations.append(mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=n, coordinate=2)))
        mass = mbs.AddMarker(MarkerBodyMass(bodyNumber=b))
        mbs.AddLoad(LoadMassProportional(markerNumber=mass, loadVector=[0.0, -ph.gravity, 0.0]))
    pairs = [(None, None, bodies[0], [0.0, ph.com[0], 0.0])]
    joints = [mbs.AddObject(ObjectJointRevolute2D(markerNumbers=[origin, tops[0]]))]
    for i in (1, 2):
        joints.append(mbs.AddObject(ObjectJointRevolute2D(markerNumbers=[points[i - 1], tops[i]])))
        pairs.append((bodies[i - 1], [0.0, ph.com[i - 1] - ph.length[i - 1], 0.0],
                      bodies[i], [0.0, ph.com[i], 0.0]))
    # viscous dampers on the relative rotations: force d (phi_i' - phi_{i-1}') against it
    previous = ground_rotation
    for i in range(3):
        mbs.AddObject(ObjectConnectorCoordinateSpringDamper(markerNumbers=[previous, rotations[i]],
                                                            stiffness=0.0, damping=ph.joint_damping[i]))
        previous = rotations[i]
    load = mbs.AddLoad(LoadCoordinate(markerNumber=rotations[0], load=0.0))
    keep = [_symbolic_load(mbs, load, ph.forcing_amplitude, ph.forcing_frequency)]
    walls = add_wall_joints(mbs, points, ph.wall_depth) if wall_joints and math.isfinite(ph.wall_depth) else []
    recorders = add_recorders(mbs, points, nodes, ph.length, ph.wall_depth, accelerations=True) if record else None
    mbs.Assemble()
    if record:
        recorders = finish_recorders(recorders, mbs)
    ltg = np.array([[mbs.GetNodeODE2Index(n) + k for k in range(3)] for n in nodes])
    return RedundantModel(physical=ph, SC=SC, mbs=mbs, nodes=nodes, bodies=bodies, tops=tops,
                          points=points, joint_pairs=pairs, ltg=ltg, joints=joints, walls=walls,
                          point_locals=[[0.0, ph.com[i] - ph.length[i], 0.0] for i in range(3)],
                          recorders=recorders, keep=keep)
