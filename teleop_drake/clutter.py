"""The clutter: block specs (sizes, colours, start poses) for a clutter configuration, sampled
without overlaps, and settled under gravity in the station before the operator takes over."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from teleop_drake.errors import UsageError

if TYPE_CHECKING:
    from teleop_drake.scenario import ClutterConfig, Scenario

COLORS = {
    "blue": [0.15, 0.35, 0.95, 1.0],
    "pink": [1.0, 0.35, 0.7, 1.0],
    "grey": [0.6, 0.6, 0.6, 1.0],
}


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
            raise UsageError(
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


def settle_blocks(scenario: Scenario, blocks: list[BlockSpec]) -> list[BlockSpec]:
    """Lets the blocks come to rest under gravity (the robot holds its start posture) and returns
    them with their rested poses, so the operator starts on a still table. Deterministic."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from teleop_drake.station import add_scene  # the station imports this module's BlockSpec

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
