"""The gripper holds a block while the arm lifts it: a physical grasp, no welding."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.clutter import BlockSpec
from teleop_drake.diagram import build_teleop, workspace_view_rotation
from teleop_drake.operators.scripted import ScriptedSource, Waypoint, waypoint_script

# Gripper pointing straight down, fingers closing along world y.
R_WG_DOWN = RotationMatrix(np.diag([1.0, -1.0, -1.0]))


def pick_script(p_top, R_WD, lift=0.2):
    """Above the block, down until the fingertips are 1.5 cm below its top face, close, lift."""
    above = RigidTransform(R_WG_DOWN, p_top + [0, 0, 0.15])
    grasp = RigidTransform(R_WG_DOWN, p_top - [0, 0, 0.015])
    lifted = RigidTransform(R_WG_DOWN, p_top + [0, 0, lift])
    return waypoint_script([
        Waypoint(0.0, above), Waypoint(2.0, grasp), Waypoint(4.0, grasp, closed=True),
        Waypoint(5.0, lifted, closed=True),
    ], R_WD)


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.parametrize(
    "units", [(1, 1, 1), (1, 2, 2), (1, 1, 4)], ids=["cube", "slab_on_edge", "tall_stick"]
)
def test_gripper_lifts_block_without_slipping(scenario, units):
    size = np.array(units, dtype=float) * scenario.clutter.unit
    p_WB = np.array([0.5, 0.0, size[2] / 2])
    blocks = [BlockSpec("blue_0", "blue", size, RigidTransform(p_WB))]
    teleop = build_teleop(
        scenario, blocks,
        lambda s, m: ScriptedSource(
            pick_script(p_WB * [1, 1, 2], workspace_view_rotation(s)), s.control.period,
            closed_loop=True,
        ),
    )
    simulator = teleop.create_simulator()
    plant, body = teleop.plant, teleop.scene.block_bodies[0]
    context = plant.GetMyContextFromRoot(simulator.get_context())

    simulator.AdvanceTo(5.0)  # closed on the block, lift starting
    X_GB_grasped = teleop.X_WG(simulator.get_context()).inverse() @ plant.EvalBodyPoseInWorld(
        context, body
    )
    simulator.AdvanceTo(8.0)  # lifted and held for ~1.5 s
    X_WB = plant.EvalBodyPoseInWorld(context, body)
    X_GB = teleop.X_WG(simulator.get_context()).inverse() @ X_WB

    assert X_WB.translation()[2] > size[2] / 2 + 0.12, "the block did not come up with the gripper"
    slip = np.linalg.norm(X_GB.translation() - X_GB_grasped.translation())
    assert slip < 0.003, f"the block slipped {slip * 1000:.1f} mm in the fingers"
    tilt = RotationMatrix(X_GB.rotation().matrix().T @ X_GB_grasped.rotation().matrix())
    assert np.linalg.norm(tilt.ToAngleAxis().angle()) < np.deg2rad(3)
    fingers = plant.GetPositions(context, teleop.scene.panda)[7:]
    np.testing.assert_allclose(fingers.sum(), size[1], atol=0.003)  # pads on the block's faces
