"""The station: the plant with the Panda, the table and the blocks, the Panda's PD position
control and its gripper, as one Diagram with exported ports (as the `manipulation` package's
hardware station), so the teleop diagram composes it through ports alone.

 arm_desired_state (14) ──[q, v]──► PandaDesiredState ──► MultibodyPlant (PD)
 finger_desired_state (2) ────────────┘                      │
 outputs: panda_state (18), plant_state (the whole plant's q and v), arm_position_measured (7),
          X_WG (the gripper frame G), body_poses,
          block_poses (the blocks' alone, in the order of the scene's blocks),
          body_spatial_velocities, query_object (for Meshcat and cameras)

The plant is SAP with point contact. The Panda model (robot/) carries coarse avoidance spheres on
the hand and fingers, so we replace them with boxes fitted to the collision meshes and give each
finger pad a grid of small contact spheres (under point contact Drake reports one contact point
per geometry pair; a single pad shape would let a held block pivot).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    ProximityProperties,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import PdControllerGains, SpatialInertia, UnitInertia
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer

from teleop_drake.clutter import COLORS, BlockSpec
from teleop_drake.robot.geometry import FINGER_BOX_SIZE, HAND_BOX_SIZE, P_FINGER_BOX, P_HAND_BOX
from teleop_drake.robot.model import ARM_EFFORT_LIMITS, ARM_JOINTS, FINGER_JOINT, GRIPPER_FRAME
from teleop_drake.robot.panda import add_panda

if TYPE_CHECKING:
    from teleop_drake.scenario import Scenario


# The hand and finger contact boxes: see teleop_drake/robot/geometry.py.
# Finger pad contact spheres, in the finger frame (the pad's inner surface is the plane y = 0 when
# the finger joint is at its zero): a 3 x 3 grid over the pad near the fingertip.
PAD_SPHERE_RADIUS = 0.0022
PAD_GRID_X = (-0.0075, 0.0, 0.0075)
PAD_GRID_Z = (0.034, 0.042, 0.050)


@dataclass
class Scene:
    """Handles into the plant that the rest of the diagram needs."""

    plant: MultibodyPlant
    scene_graph: object
    panda: object  # ModelInstanceIndex
    blocks: list[BlockSpec]
    block_bodies: list  # RigidBody, in the order of `blocks`
    table_size: np.ndarray
    finger_open: float = 0.04  # m per finger, the open gripper
    block_geometries: list = field(default_factory=list)  # GeometryIds (proximity) per block
    block_joints: list = field(default_factory=list)  # the blocks' floating joints
    # The Panda model's own hand and finger shapes, replaced by fitted ones: they touch nothing.
    inert_shapes: list = field(default_factory=list)

    @property
    def gripper_frame(self):
        return self.plant.GetFrameByName(GRIPPER_FRAME, self.panda)

    def finger_body_indices(self) -> list:
        return [self.plant.GetBodyByName(name, self.panda).index()
                for name in ("panda_leftfinger", "panda_rightfinger")]

    def current_blocks(self, root_context) -> list[BlockSpec]:
        """The blocks at their poses in `root_context` now."""
        context = self.plant.GetMyContextFromRoot(root_context)
        return [BlockSpec(b.name, b.color, b.size, self.plant.EvalBodyPoseInWorld(context, body))
                for b, body in zip(self.blocks, self.block_bodies)]


def add_scene(builder, scenario: Scenario, blocks: list[BlockSpec]) -> Scene:
    """Adds the plant (SAP solver, "similar" approximation, point contact) to `builder`, with the
    Panda, the table and `blocks`.

    Why "similar" and not "sap": with "sap" and these contact properties a resting 3.2 cm cube sinks
    about 4 mm into the table (measured); "similar" and "lagged" hold it within 0.02 mm, and
    "similar" is the faster of the two here.
    """
    config = MultibodyPlantConfig(
        time_step=scenario.time_step,
        discrete_contact_approximation="similar",
        contact_model="point",
    )
    plant, scene_graph = AddMultibodyPlant(config, builder)
    panda = add_panda(plant)
    urdf_hand_shapes = _add_hand_contact_geometry(plant, scene_graph, panda,
                                                  scenario.robot.pad_friction)
    _add_actuators(plant, panda, scenario)
    # The real Panda compensates its own gravity; blocks it holds still weigh on the fingers.
    plant.set_gravity_enabled(panda, False)

    table_size = np.array(scenario.table.size)
    X_WT = RigidTransform([*scenario.table.center_xy, -table_size[2] / 2])
    table_shape = Box(*table_size)
    table, X_BT = plant.world_body(), X_WT
    if scenario.physics.sleep_resting_blocks:
        # Sleeping blocks are locked, and stepping a plant with a locked joint crashes on contacts
        # with world-body geometry (Drake issue 24773; see docs/drake_joint_lock_repro.md), so the
        # table is a body welded to the world; only then, so that runs without sleep stay bit for
        # bit what they were.
        table = plant.AddRigidBody("table", plant.AddModelInstance("table"),
                                   SpatialInertia.SolidBoxWithMass(1.0, *table_size))
        plant.WeldFrames(plant.world_frame(), table.body_frame(), X_WT)
        X_BT = RigidTransform()
    plant.RegisterCollisionGeometry(
        table, X_BT, table_shape, "table", _contact_properties(scenario.table.friction),
    )
    plant.RegisterVisualGeometry(table, X_BT, table_shape, "table", scenario.table.rgba)

    bodies = []
    for spec in blocks:
        mass = scenario.clutter.density * float(np.prod(spec.size))
        inertia = SpatialInertia(mass, np.zeros(3), UnitInertia.SolidBox(*spec.size))
        instance = plant.AddModelInstance(spec.name)
        body = plant.AddRigidBody(spec.name, instance, inertia)
        shape = Box(*spec.size)
        props = _contact_properties(scenario.clutter.friction)
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, spec.name, props)
        _add_support_spheres(plant, body, spec.size, props)
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, spec.name, COLORS[spec.color])
        plant.SetDefaultFloatingBaseBodyPose(body, spec.X_WB)
        bodies.append(body)

    plant.Finalize()
    _filter_robot_collisions(plant, scene_graph, panda, urdf_hand_shapes, table)
    q0 = np.array(scenario.robot.q0)
    plant.SetDefaultPositions(panda, np.concatenate([q0, [scenario.robot.finger_open] * 2]))
    inspector = scene_graph.model_inspector()
    block_geometries = [inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(b.index()), Role.kProximity)
                        for b in bodies]
    # Drake gives each free body a floating joint at Finalize, named after the body.
    block_joints = [plant.GetJointByName(b.name(), b.model_instance()) for b in bodies]
    return Scene(plant, scene_graph, panda, blocks, bodies, table_size, scenario.robot.finger_open,
                 block_geometries, block_joints, urdf_hand_shapes)


# Stiff enough that a 0.4 kg block sinks well under 0.1 mm into the table; SAP is implicit, so
# stiffness costs no stability. Dissipation is Hunt-Crossley's, in s/m.
POINT_STIFFNESS = 1.0e5
HUNT_CROSSLEY_DISSIPATION = 10.0


# Point contact gives one contact point per geometry pair, so a box resting on a face touches at a
# single point: it has no torsional friction and drifts and spins on the table. Small spheres at
# the corners, protruding a hair beyond the faces, make a resting block touch at its four corners.
# A sphere at the centre of each face too: a block turned on the one under it has its corners off
# that one's face (turned by 10 degrees, a 32 mm cube's corners already overhang), and rocked on
# the box pair's one point; with the "similar" approximation such towers sank into themselves, 5
# to 14 mm in 5 of 13 (tests/test_physics.py), and stacked blocks passed through each other in 16
# of 47 trials of the synthetic study.
# The face centres stand a hair less proud than the corners, so that on a flat support a block
# still rests on its four corners alone (five coplanar points let it rock, and it never settled).
CORNER_SPHERE_RADIUS = 0.001
CORNER_PROTRUSION = 0.0002
FACE_PROTRUSION = 0.0001


def _add_support_spheres(plant, body, size, props) -> None:
    """The corner and face-centre spheres (see above) of a block of `size`."""
    half = np.asarray(size) / 2 - CORNER_SPHERE_RADIUS
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
    faces = np.vstack([np.eye(3), -np.eye(3)])
    for name, points, protrusion in (("corner", corners, CORNER_PROTRUSION),
                                     ("face", faces, FACE_PROTRUSION)):
        for i, signs in enumerate(points):
            plant.RegisterCollisionGeometry(body, RigidTransform(signs * (half + protrusion)),
                                            Sphere(CORNER_SPHERE_RADIUS), f"{name}_{i}", props)


def _contact_properties(friction: float) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=HUNT_CROSSLEY_DISSIPATION,
        point_stiffness=POINT_STIFFNESS,
        friction=CoulombFriction(friction, friction),
        properties=props,
    )
    return props


def _add_hand_contact_geometry(plant, scene_graph, panda, pad_friction: float) -> list:
    """Adds boxes and finger-pad spheres to the hand and fingers; returns the URDF's collision
    shapes there, which `_filter_robot_collisions` then takes out of contact with everything."""
    inspector = scene_graph.model_inspector()
    hand = plant.GetBodyByName("panda_hand", panda)
    fingers = [(plant.GetBodyByName("panda_leftfinger", panda), 1.0),
               (plant.GetBodyByName("panda_rightfinger", panda), -1.0)]
    urdf_shapes = []
    for body in [hand] + [f for f, _ in fingers]:
        frame_id = plant.GetBodyFrameIdOrThrow(body.index())
        urdf_shapes += inspector.GetGeometries(frame_id, Role.kProximity)

    plant.RegisterCollisionGeometry(
        hand, RigidTransform(P_HAND_BOX), Box(*HAND_BOX_SIZE), "hand_box", _contact_properties(0.5)
    )
    pad_props = _contact_properties(pad_friction)
    for body, side in fingers:  # the right finger is the left one mirrored in y
        for i, x in enumerate(PAD_GRID_X):
            for j, z in enumerate(PAD_GRID_Z):
                p_FS = [x, side * PAD_SPHERE_RADIUS, z]
                plant.RegisterCollisionGeometry(
                    body, RigidTransform(p_FS), Sphere(PAD_SPHERE_RADIUS), f"pad_{i}{j}", pad_props
                )
        x, y, z = P_FINGER_BOX
        plant.RegisterCollisionGeometry(
            body, RigidTransform([x, side * y, z]), Box(*FINGER_BOX_SIZE), "finger_box",
            _contact_properties(0.5),
        )
    return urdf_shapes


def _filter_robot_collisions(plant, scene_graph, panda, urdf_hand_shapes, table) -> None:
    """The arm's links never touch each other in teleoperation (joint limits and differential IK
    keep them apart), and the URDF's avoidance spheres overlap between non-adjacent links and around
    the base; without this filter SAP would push them apart with kilonewtons. The URDF's hand and
    finger shapes, replaced by fitted boxes, touch nothing. Called once every geometry exists."""
    inspector = scene_graph.model_inspector()

    def geometries(bodies):
        ids = []
        for body in bodies:
            ids += inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(body.index()), Role.kProximity)
        return GeometrySet(ids)

    robot = geometries([plant.get_body(i) for i in plant.GetBodyIndices(panda)])
    base = geometries([plant.GetBodyByName(n, panda) for n in ("panda_link0", "panda_link1")])
    world = geometries([plant.world_body(), table])  # the table may be the world body itself
    everything = GeometrySet(inspector.GetAllGeometryIds())
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration()
        .ExcludeWithin(robot)
        .ExcludeBetween(base, world)
        .ExcludeBetween(GeometrySet(urdf_hand_shapes), everything)
    )


def _add_actuators(plant, panda, scenario: Scenario) -> None:
    r = scenario.robot
    for name, limit, kp, kd in zip(ARM_JOINTS, ARM_EFFORT_LIMITS, r.kp, r.kd):
        actuator = plant.AddJointActuator(name, plant.GetJointByName(name, panda), limit)
        actuator.set_controller_gains(PdControllerGains(p=kp, d=kd))
    finger = plant.AddJointActuator(
        FINGER_JOINT, plant.GetJointByName(FINGER_JOINT, panda), r.finger_effort_limit
    )
    finger.set_controller_gains(PdControllerGains(p=r.finger_kp, d=r.finger_kd))


@dataclass
class Station:
    """The station Diagram (see the module docstring for its ports) and handles into its plant."""

    diagram: Diagram
    scene: Scene

    @property
    def plant(self) -> MultibodyPlant:
        return self.scene.plant

    def set_arm_positions(self, root_context, q) -> None:
        """Puts the arm at `q` with the fingers open."""
        scene = self.scene
        open_width = scene.finger_open
        plant_context = self.plant.GetMyMutableContextFromRoot(root_context)
        self.plant.SetPositions(plant_context, scene.panda, [*q, open_width, open_width])


def add_station(builder: DiagramBuilder, scenario: Scenario, blocks: list[BlockSpec]) -> Station:
    """Builds the station Diagram of `scenario` with `blocks` and adds it to `builder` as
    "station"."""
    inner = DiagramBuilder()
    scene = add_scene(inner, scenario, blocks)
    plant = scene.plant
    desired = inner.AddNamedSystem("panda_desired_state", PandaDesiredState())
    sensor = inner.AddNamedSystem("gripper_pose_sensor", GripperPoseSensor(scene.gripper_frame))
    arm_state = inner.AddNamedSystem("arm_positions", Demultiplexer([7, 11]))  # q_arm | rest
    block_poses = inner.AddNamedSystem(
        "block_poses", BlockPoses([int(b.index()) for b in scene.block_bodies]))
    inner.Connect(desired.GetOutputPort("desired_state"),
                  plant.get_desired_state_input_port(scene.panda))
    inner.Connect(plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    inner.Connect(plant.get_state_output_port(scene.panda), arm_state.get_input_port())
    inner.Connect(plant.get_body_poses_output_port(), block_poses.get_input_port())

    inner.ExportInput(desired.GetInputPort("arm_desired_state"), "arm_desired_state")
    inner.ExportInput(desired.GetInputPort("finger_desired_state"), "finger_desired_state")
    inner.ExportOutput(plant.get_state_output_port(scene.panda), "panda_state")
    inner.ExportOutput(plant.get_state_output_port(), "plant_state")
    inner.ExportOutput(arm_state.get_output_port(0), "arm_position_measured")
    inner.ExportOutput(sensor.GetOutputPort("X_WG"), "X_WG")
    inner.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    inner.ExportOutput(block_poses.get_output_port(), "block_poses")
    inner.ExportOutput(plant.get_body_spatial_velocities_output_port(), "body_spatial_velocities")
    inner.ExportOutput(scene.scene_graph.get_query_output_port(), "query_object")
    diagram = inner.Build()
    diagram.set_name("station")
    builder.AddSystem(diagram)
    return Station(diagram, scene)


class PandaDesiredState(LeafSystem):
    """Orders the arm's and the finger's desired states as the plant's PD controllers expect.

    Input ports: arm_desired_state (14): [q (7), v (7)];
        finger_desired_state (2): [q, v] of panda_finger_joint1.
    Output ports: desired_state (16): [q_arm, q_finger, v_arm, v_finger] (actuator order).
    """

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("arm_desired_state", 14)
        self.DeclareVectorInputPort("finger_desired_state", 2)
        self.DeclareVectorOutputPort("desired_state", 16, self._calc)

    def _calc(self, context, output):
        arm = self.get_input_port(0).Eval(context)
        finger = self.get_input_port(1).Eval(context)
        output.SetFromVector(np.concatenate([arm[:7], finger[:1], arm[7:], finger[1:]]))


class GripperPoseSensor(LeafSystem):
    """The measured pose of the gripper frame G, read from the plant's body poses.

    Input ports: body_poses (AbstractValue[list[RigidTransform]]), from the plant.
    Output ports: X_WG (AbstractValue[RigidTransform]).
    """

    def __init__(self, gripper_frame):
        super().__init__()
        self._body_index = int(gripper_frame.body().index())
        self._X_BG = gripper_frame.GetFixedPoseInBodyFrame()
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort(
            "X_WG", lambda: AbstractValue.Make(RigidTransform()), self._calc
        )

    def _calc(self, context, output):
        X_WB = self.get_input_port(0).Eval(context)[self._body_index]
        output.set_value(X_WB @ self._X_BG)


class BlockPoses(LeafSystem):
    """The blocks' poses alone, in the scene's block order, picked from the plant's body poses.

    Input ports: body_poses (AbstractValue[list[RigidTransform]]), from the plant.
    Output ports: block_poses (AbstractValue[list[RigidTransform]]).
    """

    def __init__(self, block_body_indices):
        super().__init__()
        self._bodies = tuple(block_body_indices)
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort(
            "block_poses", lambda: AbstractValue.Make([RigidTransform()]), self._calc
        )

    def _calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        output.set_value([poses[i] for i in self._bodies])
