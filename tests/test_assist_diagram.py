"""Explicit assistance in the whole diagram: point at a block, hold assist, grasp and lift it."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.diagram import build_teleop, workspace_view_rotation
from teleop_drake.operators.scripted import ScriptedSource, Waypoint, waypoint_script


@pytest.fixture
def exp_scenario(scenario):
    return scenario.with_assist(condition="exp", device="cpu")


@pytest.mark.slow
@pytest.mark.integration
def test_point_hold_assist_grasp_and_lift(exp_scenario, settled_blocks_config1):
    blocks = settled_blocks_config1
    target = next(i for i, b in enumerate(blocks) if b.name == "blue_1")
    p_top = blocks[target].X_WB.translation() + [0.0, 0.0, blocks[target].size.min() / 2]
    # Hover 25 cm above the block, pointing a little off its centre and at a yaw: the assistance,
    # not the operator, has to find a collision-free grasp.
    R_WG = RotationMatrix.MakeZRotation(0.3) @ RotationMatrix(np.diag([1.0, -1.0, -1.0]))
    hover = RigidTransform(R_WG, p_top + [0.006, -0.004, 0.25])
    lifted = RigidTransform(R_WG, p_top + [0.0, 0.0, 0.25])
    script = waypoint_script([
        Waypoint(0.0, hover),
        Waypoint(5.0, None, assist=True),
        Waypoint(10.0, None, closed=True),
        Waypoint(11.0, lifted, closed=True),
    ], workspace_view_rotation(exp_scenario))
    teleop = build_teleop(exp_scenario, blocks,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True))
    simulator = teleop.create_simulator()
    root = simulator.get_context()
    plant = teleop.plant
    context = plant.GetMyContextFromRoot(root)
    suggestion_port = teleop.assistance.GetOutputPort("suggestion")

    simulator.AdvanceTo(5.0)
    suggestion = suggestion_port.Eval(teleop.assistance.GetMyContextFromRoot(root))
    assert suggestion.kind == "grasp" and suggestion.target_id == target
    assert suggestion.diagnostics.n_free > 0

    others_before = [plant.EvalBodyPoseInWorld(context, b).translation()
                     for i, b in enumerate(teleop.scene.block_bodies) if i != target]
    simulator.AdvanceTo(10.0)  # assist held: standoff, then straight in
    X_WG = teleop.X_WG(root)
    assert np.linalg.norm(X_WG.translation() - suggestion.p_WG) < 0.01
    # The arm arrives in the configuration the reachability check found (the IK's nominal
    # posture while assisting), not merely at the same gripper pose with another elbow.
    q_arm = plant.GetPositions(context, teleop.scene.panda)[:7]
    assert suggestion.q is not None
    assert np.linalg.norm(q_arm - suggestion.q) < 0.05, np.round(q_arm - suggestion.q, 3)
    others_after = [plant.EvalBodyPoseInWorld(context, b).translation()
                    for i, b in enumerate(teleop.scene.block_bodies) if i != target]
    moved = max(np.linalg.norm(a - b) for a, b in zip(others_before, others_after))
    assert moved < 0.005, f"another block moved {moved * 1000:.1f} mm on the way in"

    simulator.AdvanceTo(14.0)  # closed and lifted
    p_block = plant.EvalBodyPoseInWorld(context, teleop.scene.block_bodies[target]).translation()
    assert p_block[2] > p_top[2] + 0.15, "the block did not come up"
