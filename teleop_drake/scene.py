"""The physical scene: a Panda welded at the origin, a table, and a clutter of wooden blocks.

`generate_blocks` turns a clutter configuration into block specs (sizes, colours, start poses), and
`add_scene` adds everything to a `MultibodyPlant` (SAP, point contact). The Panda model comes from the
PyPI package example-robot-data; its hand and finger collision shapes are coarse avoidance spheres,
so we replace them with boxes fitted to the collision meshes and give each finger pad a grid of small
contact spheres (under point contact Drake reports one contact point per geometry pair; a single pad
shape would let a held block pivot).
"""

from __future__ import annotations

import importlib.metadata
import logging
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    ProximityProperties,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import PdControllerGains, SpatialInertia, UnitInertia

from teleop_drake.panda_geometry import FINGER_BOX_SIZE, HAND_BOX_SIZE, P_FINGER_BOX, P_HAND_BOX

if TYPE_CHECKING:  # scenario.py imports the assist config, which needs this module's geometry
    from teleop_drake.scenario import ClutterConfig, Scenario

ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINT = "panda_finger_joint1"  # panda_finger_joint2 mimics it (a SAP coupler constraint)
ARM_EFFORT_LIMITS = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
GRIPPER_FRAME = "panda_hand_tcp"  # G: between the fingertips; z approach, y closing axis
COLORS = {
    "blue": [0.15, 0.35, 0.95, 1.0],
    "pink": [1.0, 0.35, 0.7, 1.0],
    "grey": [0.6, 0.6, 0.6, 1.0],
}

# The hand and finger contact boxes: see teleop_drake/panda_geometry.py.
# Finger pad contact spheres, in the finger frame (the pad's inner surface is the plane y = 0 when
# the finger joint is at its zero): a 3 x 3 grid over the pad near the fingertip.
PAD_SPHERE_RADIUS = 0.0022
PAD_GRID_X = (-0.0075, 0.0, 0.0075)
PAD_GRID_Z = (0.034, 0.042, 0.050)


def example_robot_data_share() -> Path:
    """The folder that example-robot-data installs its package (package.xml, robots/) into."""
    dist = importlib.metadata.distribution("example-robot-data")
    return Path(dist.locate_file("cmeel.prefix/share/example-robot-data"))


def panda_urdf() -> Path:
    return example_robot_data_share() / "robots/panda_description/urdf/panda_collision.urdf"


@contextmanager
def _quiet_drake_parser():
    """The URDF's <safety_controller> tags are ignored by Drake with one warning each; hide them."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def add_panda(plant: MultibodyPlant):
    """Parses the Panda into `plant` and welds its base to the world origin. Returns the instance."""
    parser = Parser(plant)
    parser.package_map().Add("example-robot-data", str(example_robot_data_share()))
    with _quiet_drake_parser():
        (panda,) = parser.AddModels(str(panda_urdf()))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", panda))
    return panda


@dataclass
class BlockSpec:
    name: str
    color: str  # "blue", "pink" or "grey"
    size: np.ndarray  # metres, along the block's own x, y, z
    X_WB: RigidTransform  # start pose (resting on the table, before settling)

    @property
    def is_task_block(self) -> bool:
        return self.color != "grey"


def clutter_seed(clutter: ClutterConfig, config: str, random_seed: int | None = None) -> int:
    if config == "random":
        return int(np.random.SeedSequence(random_seed).entropy % (2**31))
    return clutter.seeds[config]


def generate_blocks(clutter: ClutterConfig, seed: int) -> list[BlockSpec]:
    """Samples non-overlapping block footprints on the table; the same seed gives the same blocks.

    Each block rests on a random face with a random yaw. Footprints (oriented rectangles) keep at
    least `min_gap` apart, so the blocks start still and settle in a fraction of a second.
    """
    rng = np.random.default_rng(seed)
    unit = clutter.unit
    kinds = [("blue", clutter.task_block_size)] * clutter.num_task_blocks_per_color
    kinds += [("pink", clutter.task_block_size)] * clutter.num_task_blocks_per_color
    kinds += [
        ("grey", clutter.sizes[rng.integers(len(clutter.sizes))])
        for _ in range(clutter.num_distractors)
    ]
    # Place large blocks first: they are the hardest to fit.
    order = sorted(range(len(kinds)), key=lambda i: -np.prod(kinds[i][1]))
    lo, hi = np.array(clutter.region_min), np.array(clutter.region_max)
    placed: list[tuple[np.ndarray, np.ndarray, float]] = []  # (centre_xy, half_extents_xy, yaw)
    specs: dict[int, BlockSpec] = {}
    for index in order:
        color, units = kinds[index]
        size = np.array(units, dtype=float) * unit
        for _ in range(2000):
            up_axis = int(rng.integers(3))
            R_down = _face_down_rotation(up_axis)
            yaw = rng.uniform(-np.pi, np.pi)
            R_WB = RotationMatrix.MakeZRotation(yaw) @ R_down
            extents = np.abs(R_down.matrix()) @ size  # world-aligned extents before the yaw
            centre = rng.uniform(lo, hi)
            candidate = (centre, extents[:2] / 2, yaw)
            if all(not _rectangles_overlap(candidate, other, clutter.min_gap) for other in placed):
                break
        else:
            raise RuntimeError(
                f"Could not fit {len(kinds)} blocks in the clutter region; enlarge "
                "clutter.region_min/region_max or lower clutter.num_distractors."
            )
        placed.append(candidate)
        p_WB = [centre[0], centre[1], extents[2] / 2 + 0.0005]
        specs[index] = BlockSpec("", color, size, RigidTransform(R_WB, p_WB))
    counts = {"blue": 0, "pink": 0, "grey": 0}
    blocks = []
    for index in range(len(kinds)):
        spec = specs[index]
        spec.name = f"{spec.color}_{counts[spec.color]}"
        counts[spec.color] += 1
        blocks.append(spec)
    return blocks


def _face_down_rotation(up_axis: int) -> RotationMatrix:
    """A rotation that makes the block's `up_axis` point along world z."""
    if up_axis == 2:
        return RotationMatrix()
    if up_axis == 0:
        return RotationMatrix(RollPitchYaw(0, -np.pi / 2, 0))
    return RotationMatrix(RollPitchYaw(np.pi / 2, 0, 0))


def _rectangles_overlap(a, b, gap: float) -> bool:
    """Separating-axis test for two oriented rectangles (centre, half extents, yaw), grown by gap/2."""
    axes = []
    corners = []
    for centre, half, yaw in (a, b):
        c, s = np.cos(yaw), np.sin(yaw)
        ux, uy = np.array([c, s]), np.array([-s, c])
        axes += [ux, uy]
        h = half + gap / 2
        corners.append(
            np.array([centre + sx * h[0] * ux + sy * h[1] * uy for sx in (-1, 1) for sy in (-1, 1)])
        )
    for axis in axes:
        pa, pb = corners[0] @ axis, corners[1] @ axis
        if pa.max() < pb.min() or pb.max() < pa.min():
            return False
    return True


@dataclass
class Scene:
    """Handles into the plant that the rest of the diagram needs."""

    plant: MultibodyPlant
    scene_graph: object
    panda: object  # ModelInstanceIndex
    blocks: list[BlockSpec]
    block_bodies: list  # RigidBody, in the order of `blocks`
    table_size: np.ndarray

    @property
    def gripper_frame(self):
        return self.plant.GetFrameByName(GRIPPER_FRAME, self.panda)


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
    plant.RegisterCollisionGeometry(
        plant.world_body(), X_WT, table_shape, "table",
        _contact_properties(scenario.table.friction),
    )
    plant.RegisterVisualGeometry(plant.world_body(), X_WT, table_shape, "table", scenario.table.rgba)

    bodies = []
    for spec in blocks:
        mass = scenario.clutter.density * float(np.prod(spec.size))
        inertia = SpatialInertia(mass, np.zeros(3), UnitInertia.SolidBox(*spec.size))
        instance = plant.AddModelInstance(spec.name)
        body = plant.AddRigidBody(spec.name, instance, inertia)
        shape = Box(*spec.size)
        props = _contact_properties(scenario.clutter.friction)
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, spec.name, props)
        _add_corner_spheres(plant, body, spec.size, props)
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, spec.name, COLORS[spec.color])
        plant.SetDefaultFloatingBaseBodyPose(body, spec.X_WB)
        bodies.append(body)

    plant.Finalize()
    _filter_robot_collisions(plant, scene_graph, panda, urdf_hand_shapes)
    q0 = np.array(scenario.robot.q0)
    plant.SetDefaultPositions(panda, np.concatenate([q0, [scenario.robot.finger_open] * 2]))
    return Scene(plant, scene_graph, panda, blocks, bodies, table_size)


# Stiff enough that a 0.4 kg block sinks well under 0.1 mm into the table; SAP is implicit, so
# stiffness costs no stability. Dissipation is Hunt-Crossley's, in s/m.
POINT_STIFFNESS = 1.0e5
HUNT_CROSSLEY_DISSIPATION = 10.0


# Point contact gives one contact point per geometry pair, so a box resting on a face touches at a
# single point: it has no torsional friction and drifts and spins on the table. Small spheres at
# the corners, protruding a hair beyond the faces, make a resting block touch at its four corners.
CORNER_SPHERE_RADIUS = 0.001
CORNER_PROTRUSION = 0.0002


def _add_corner_spheres(plant, body, size, props) -> None:
    half = np.asarray(size) / 2 - CORNER_SPHERE_RADIUS + CORNER_PROTRUSION
    for i, signs in enumerate(np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)):
        plant.RegisterCollisionGeometry(
            body, RigidTransform(signs * half), Sphere(CORNER_SPHERE_RADIUS), f"corner_{i}", props
        )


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


def _filter_robot_collisions(plant, scene_graph, panda, urdf_hand_shapes) -> None:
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
    world = geometries([plant.world_body()])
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





def settle_blocks(scenario: Scenario, blocks: list[BlockSpec]) -> list[BlockSpec]:
    """Lets the blocks come to rest under gravity (the robot holds its start posture) and returns
    them with their rested poses, so the operator starts on a still table. Deterministic."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    builder = DiagramBuilder()
    scene = add_scene(builder, scenario, blocks)
    r = scenario.robot
    desired = np.concatenate([r.q0, [r.finger_open], np.zeros(8)])
    source = builder.AddSystem(ConstantVectorSource(desired))
    builder.Connect(source.get_output_port(), scene.plant.get_desired_state_input_port(scene.panda))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(scenario.clutter.settle_time)
    plant_context = scene.plant.GetMyContextFromRoot(simulator.get_context())
    return [
        BlockSpec(b.name, b.color, b.size, scene.plant.EvalBodyPoseInWorld(plant_context, body))
        for b, body in zip(blocks, scene.block_bodies)
    ]
