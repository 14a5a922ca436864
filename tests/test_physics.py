"""The plant's contact holds what the task builds: a block rests on the table, and a tower of three
blocks turned against each other stands, without the blocks sinking into one another.

Before each block had a sphere at the centre of each face (teleop_drake/station.py), these towers
sank into themselves (the middle block 6 to 10 mm into the bottom one); in the synthetic study
stacked blocks passed through each other in 16 of 47 trials."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.clutter import BlockSpec
from teleop_drake.station import CORNER_PROTRUSION, add_scene


def simulate_blocks(scenario, blocks, duration, step=0.05):
    """The blocks' centres (steps, blocks, 3) every `step` s for `duration` s, the Panda holding
    still far from them (its gravity is compensated and it gets no torque)."""
    builder = DiagramBuilder()
    scene = add_scene(builder, scenario, blocks)
    simulator = Simulator(builder.Build())
    plant_context = scene.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    scene.plant.get_actuation_input_port(scene.panda).FixValue(
        plant_context, np.zeros(scene.plant.num_actuated_dofs(scene.panda)))
    centres = []
    for t in np.arange(step, duration + 1e-9, step):
        simulator.AdvanceTo(t)
        centres.append([scene.plant.EvalBodyPoseInWorld(plant_context, body).translation()
                        for body in scene.block_bodies])
    return np.array(centres)


def tower(size, yaws, offsets, p_W=(0.5, 0.2)):
    """Blocks of edge `size` stacked face on face, each turned by its yaw and shifted by its
    offset (x, y) from the first, starting just clear of what is under them."""
    return [BlockSpec(f"blue_{k}", "blue", np.full(3, size), RigidTransform(
        RotationMatrix.MakeZRotation(yaw),
        [p_W[0] + dx, p_W[1] + dy, size / 2 + k * size + (k + 1) * CORNER_PROTRUSION]))
        for k, (yaw, (dx, dy)) in enumerate(zip(yaws, offsets))]


def test_a_block_rests_on_the_table_without_sinking(scenario):
    size = scenario.clutter.unit
    z = simulate_blocks(scenario, tower(size, [0.3], [(0, 0)]), 2.0)[:, 0, 2]
    # It rests on its support spheres, which stand CORNER_PROTRUSION proud of its faces.
    assert np.abs(z[-20:] - (size / 2 + CORNER_PROTRUSION)).max() < 5e-5


# Towers whose middle block sank 6 to 10 mm into the bottom one on corner spheres alone.
TURNED_TOWERS = {
    "turned_10_20_deg": ([0.0, 0.17, 0.35], [(0, 0), (0, 0), (0, 0)]),
    "turned_45_deg": ([0.0, 0.78, 0.0], [(0, 0), (0, 0), (0, 0)]),
    "turned_and_shifted": ([-0.07, -0.59, -0.16], [(0, 0), (-0.0047, -0.0038), (0, 0)]),
    "turned_35_deg_and_shifted": ([0.03, -0.61, 0.2], [(0, 0), (0.0044, 0.0018), (0, 0)]),
}


@pytest.mark.slow
@pytest.mark.parametrize("yaws, offsets", TURNED_TOWERS.values(), ids=TURNED_TOWERS.keys())
def test_a_tower_of_turned_blocks_stands_without_sinking_into_itself(scenario, yaws, offsets):
    size = scenario.clutter.unit
    centres = simulate_blocks(scenario, tower(size, yaws, offsets), 6.0)
    resting_z = size / 2 + np.arange(3) * size + np.arange(1, 4) * CORNER_PROTRUSION
    sink = np.abs(centres[:, :, 2] - resting_z).max(axis=0)
    assert sink.max() < 1e-3, f"the blocks moved up to {np.round(sink * 1000, 2)} mm in height"
    # and none slid off the one below
    drift = np.linalg.norm(centres[-1, :, :2] - centres[0, :, :2], axis=1)
    assert drift.max() < 1e-3
