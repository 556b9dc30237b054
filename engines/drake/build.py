"""The triple pendulum as a Drake ``MultibodyPlant`` in a ``Diagram``, built from physical parameters.

Everything is in Drake's own modelling terms and SI units (the chain's plane is x-y, y up,
O1 at the origin):

* three rigid bodies ``rod1..3`` whose frames sit at the upper joints O_i, each with its
  ``SpatialInertia`` about O_i (mass m_i, centre of mass at (0, -e_yi, 0), central
  rotational inertia diag(J_x, J_y, J_z) = J_zi (1, 0.05, 1), the transverse moments the
  Pinocchio engine chooses; they do not enter the planar motion);
* three ``RevoluteJoint`` s about z (relative angles θ1 = ψ1, θ_i = ψ_i - ψ_{i-1}), each
  with Drake's joint damping c̄_i, a torque -c̄_i θ̇_i on the relative rate -- the damper
  convention of :mod:`mbxval.reference.params`;
* gravity -g e_y (``UniformGravityFieldElement``);
* the forcing q̄1 cos(ω̄1 τ) as the actuation input of a ``JointActuator`` on joint 1, fed
  by a ``Sine`` source (q̄1 sin(ω̄1 τ + π/2), evaluated in C++) on the context's clock τ,
  the physical time (a run from t0 starts the clock at τ0 = t0 / α1);
* with a wall: a ``HalfSpace`` registered on the world body and a small ``Sphere`` at each
  of O2, O3, O4 (constraints 1, 2, 3 of Eq. 36).  The sphere radius r = 0.01 l1 plays no
  part in point contact (the force depends on the penetration only), so the half-space's
  surface is put at y = -(h + r): a sphere touches it exactly when its centre reaches the
  wall y = -h of the paper, and the sphere/half-space signed distance is the gap h_i l1.
  Collisions among the spheres are filtered out (``CollisionFilterDeclaration``), so only
  the spheres touch the wall; there is no friction (μ = 0, the paper's wall is smooth).

Contact material (point contact, :data:`ContactModel.kPoint`): every sphere and the wall get
the point stiffness 2k and the wall dissipation 0, the spheres 2d, so Drake's combination
rules (k = k_A k_B / (k_A + k_B), d = (k_B d_A + k_A d_B) / (k_A + k_B)) give each contact
exactly the stiffness k and the Hunt–Crossley dissipation d the engine asks for.  The
sphere's dissipation is replaced in the context (``SceneGraph.AssignRole(context, ...,
RoleAssign.kReplace)``) when the engine matches d to an impact (see :mod:`.contact`).
"""
from __future__ import annotations

import contextlib
import logging
import math
from dataclasses import dataclass

import numpy as np

from mbxval.reference.params import PhysicalParams

try:  # the engine modules must import (for `mbxval engines`) without the library
    from pydrake.geometry import (
        AddContactMaterial,
        CollisionFilterDeclaration,
        GeometrySet,
        HalfSpace,
        ProximityProperties,
        RoleAssign,
        Sphere,
    )
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import (
        AddMultibodyPlantSceneGraph,
        ContactModel,
        CoulombFriction,
        DiscreteContactApproximation,
        MultibodyPlant,
    )
    from pydrake.multibody.tree import FixedOffsetFrame, RevoluteJoint, RotationalInertia, SpatialInertia
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import Sine
except ImportError as exc:  # pragma: no cover - exercised only without drake
    LeafSystem = object
    DRAKE_IMPORT_ERROR: str | None = f"{type(exc).__name__}: {exc}"
else:
    DRAKE_IMPORT_ERROR = None

__all__ = ["TRANSVERSE_INERTIA", "SPHERE_RADIUS", "DrakeChain", "add_chain",
           "build_chain", "free_plant", "contact_properties", "quiet_drake"]

#: (J_x, J_y) of each rod as multiples of J_z, as in the Pinocchio engine (slender rods along y)
TRANSVERSE_INERTIA = (1.0, 0.05)
#: sphere radius in units of l1 (irrelevant to point contact: the wall is offset by it)
SPHERE_RADIUS = 0.01


@contextlib.contextmanager
def quiet_drake():
    """Drake's log at ERROR level for a while: a context of a diagram with a half space warns
    that half spaces take no *deformable* contact (irrelevant here: the rods are rigid)."""
    log = logging.getLogger("drake")  # pydrake routes Drake's C++ log to Python logging
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def contact_properties(stiffness: float, dissipation: float) -> ProximityProperties:
    """Frictionless point-contact material: ``point_contact_stiffness``, ``hunt_crossley_dissipation``."""
    props = ProximityProperties()
    AddContactMaterial(dissipation=float(dissipation), point_stiffness=float(stiffness),
                       friction=CoulombFriction(0.0, 0.0), properties=props)
    return props


def add_chain(plant, physical: PhysicalParams):
    """Add the three rods, revolute joints (with damping), gravity and the actuator to ``plant``.

    Returns (bodies, joints, point_offsets) with point_offsets[i] the position (3,) of
    O_{i+2} in the frame of rod i+1 (constraint i+1 of Eq. 36).
    """
    ph = physical
    kx, ky = TRANSVERSE_INERTIA
    bodies, joints, offsets = [], [], []
    parent_frame = plant.world_frame()
    parent_offset = np.zeros(3)
    for i in range(3):
        Jz = ph.inertia[i]
        inertia = SpatialInertia.MakeFromCentralInertia(
            ph.mass[i], np.array([0.0, -ph.com[i], 0.0]), RotationalInertia(kx * Jz, ky * Jz, Jz))
        body = plant.AddRigidBody(f"rod{i + 1}", inertia)
        if i == 0:
            frame_on_parent = parent_frame
        else:
            frame_on_parent = plant.AddFrame(_fixed_frame(f"O{i + 1}_on_rod{i}", parent_frame,
                                                          parent_offset))
        joint = plant.AddJoint(RevoluteJoint(f"theta{i + 1}", frame_on_parent, body.body_frame(),
                                             np.array([0.0, 0.0, 1.0]), ph.joint_damping[i]))
        bodies.append(body)
        joints.append(joint)
        offsets.append(np.array([0.0, -ph.length[i], 0.0]))
        parent_frame, parent_offset = body.body_frame(), offsets[-1]
    plant.AddJointActuator("forcing", joints[0])
    plant.mutable_gravity_field().set_gravity_vector(np.array([0.0, -ph.gravity, 0.0]))
    return bodies, joints, offsets


def _fixed_frame(name, parent, offset):
    return FixedOffsetFrame(name, parent, RigidTransform(np.asarray(offset, float)))


@dataclass
class DrakeChain:
    """The built diagram and the handles the engine needs.

    diagram: plant + scene graph + the forcing's ``Sine`` (+ the engine's watcher); plant,
    scene_graph, forcing: the systems; bodies, joints: of the rods; offsets: O2, O3, O4 in
    their rods' frames (3,) each; spheres: GeometryIds of the spheres at O2, O3, O4 (empty
    without a wall); wall: the half-space's GeometryId (None); source_id: the plant's
    geometry source; stiffness [N/m], dissipation [s/m]: the contact's k and d as built;
    time_step: 0 (continuous) or the discrete step [s]; wall_depth: h [m]; l1 [m].
    """

    diagram: object
    plant: object
    scene_graph: object
    forcing: object
    bodies: list
    joints: list
    offsets: list
    spheres: list
    wall: object
    source_id: object
    stiffness: float
    dissipation: float
    time_step: float
    wall_depth: float
    l1: float
    watcher: object = None
    sphere_d: list = None  # the spheres' current Hunt–Crossley d [s/m] (contact values)

    def __post_init__(self):
        self.sphere_d = [self.dissipation] * len(self.spheres)

    @property
    def has_wall(self) -> bool:
        return bool(self.spheres)

    def set_sphere_dissipation(self, root_context, i: int, dissipation: float) -> None:
        """Give the contacts of sphere i (0, 1, 2) the Hunt–Crossley dissipation ``dissipation``
        [s/m] in ``root_context`` (the sphere's property is 2d, see the module docstring)."""
        sg_context = self.scene_graph.GetMyMutableContextFromRoot(root_context)
        self.scene_graph.AssignRole(sg_context, self.source_id, self.spheres[i],
                                    contact_properties(2.0 * self.stiffness, 2.0 * dissipation),
                                    RoleAssign.kReplace)
        self.sphere_d[i] = float(dissipation)


def build_chain(physical: PhysicalParams, *, time_step: float = 0.0, stiffness: float = 1e6,
                dissipation: float = 0.0, discrete_approximation: str | None = None,
                watcher_factory=None) -> DrakeChain:
    """The chain of ``physical`` as a Drake diagram.

    time_step: 0 for a continuous plant, > 0 for a discrete one (Drake's default discrete
    contact approximation unless ``discrete_approximation`` names another); stiffness [N/m]
    and dissipation [s/m]: the point contact's k and Hunt–Crossley d (used with a wall);
    watcher_factory: ``f(plant) -> LeafSystem`` with one vector input port, connected to
    the plant's state output (the engine's contact watcher), or None.
    """
    ph = physical
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, float(time_step))
    bodies, joints, offsets = add_chain(plant, ph)
    has_wall = math.isfinite(ph.wall_depth)
    spheres, wall = [], None
    l1 = ph.length[0]
    if has_wall:
        r = SPHERE_RADIUS * l1
        wall_props = contact_properties(2.0 * stiffness, 0.0)
        wall = plant.RegisterCollisionGeometry(
            plant.world_body(),
            HalfSpace.MakePose(np.array([0.0, 1.0, 0.0]), np.array([0.0, -(ph.wall_depth + r), 0.0])),
            HalfSpace(), "wall", wall_props)
        for i in range(3):
            spheres.append(plant.RegisterCollisionGeometry(
                bodies[i], RigidTransform(offsets[i]), Sphere(r), f"O{i + 2}",
                contact_properties(2.0 * stiffness, 2.0 * dissipation)))
    plant.set_contact_model(ContactModel.kPoint)
    if time_step > 0:
        # live output ports: the contact results are those of the step from the current state
        plant.SetUseSampledOutputPorts(False)
        if discrete_approximation:
            plant.set_discrete_contact_approximation(
                getattr(DiscreteContactApproximation, "k" + discrete_approximation.capitalize()))
    plant.Finalize()
    if has_wall:
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(spheres)))
    # q̄1 cos(ω̄1 τ) = q̄1 sin(ω̄1 τ + π/2), on the context's clock τ
    forcing = builder.AddSystem(Sine(np.array([ph.forcing_amplitude]), np.array([ph.forcing_frequency]),
                                     np.array([0.5 * math.pi])))
    builder.Connect(forcing.get_output_port(0), plant.get_actuation_input_port())
    watcher = None
    if watcher_factory is not None:
        watcher = builder.AddSystem(watcher_factory(plant))
        builder.Connect(plant.get_state_output_port(), watcher.get_input_port(0))
    diagram = builder.Build()
    return DrakeChain(diagram=diagram, plant=plant, scene_graph=scene_graph, forcing=forcing,
                      bodies=bodies, joints=joints, offsets=offsets, spheres=spheres, wall=wall,
                      source_id=plant.get_source_id(), stiffness=float(stiffness),
                      dissipation=float(dissipation), time_step=float(time_step),
                      wall_depth=float(ph.wall_depth), l1=l1, watcher=watcher)


def free_plant(physical: PhysicalParams) -> MultibodyPlant:
    """The chain alone (continuous, no geometry, no scene graph), finalized: for model probes."""
    plant = MultibodyPlant(0.0)
    add_chain(plant, physical)
    plant.Finalize()
    return plant
