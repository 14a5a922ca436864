"""Explicit placement: the anchor's properties, the support check, and a scripted pick and place."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake import se3
from teleop_drake.assist.collision.types import Boxes
from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
from teleop_drake.assist.place import PlacementPlanner, facet_frame, support_facet
from teleop_drake.diagram import build_teleop, workspace_view_rotation
from teleop_drake.messages import Held
from teleop_drake.operators.scripted import ScriptedSource, Waypoint, waypoint_script

unit = st.floats(-1.0, 1.0, allow_nan=False)
vec3 = st.tuples(unit, unit, unit).map(np.array)
CUBE = np.array([0.016, 0.016, 0.016])
SLAB = np.array([0.016, 0.032, 0.032])


def two_block_scene(support_half=SLAB, support_yaw=0.3):
    """A held block (index 0, far up in the air) and a support block (1) on the table (-1)."""
    R_S = se3.rotation_exp([0, 0, support_yaw]).matrix()
    return Boxes(np.array([[0.5, 0.0, 0.5], [0.5, 0.0, support_half[2]], [0.4, 0.0, -0.025]]),
                 np.array([np.eye(3), R_S, np.eye(3)]),
                 np.array([CUBE, support_half, [0.65, 0.7, 0.025]]), np.array([0, 1, -1]))


@settings(max_examples=100, deadline=None)
@given(vec3, st.integers(0, 2), st.sampled_from([1.0, -1.0]))
def test_support_facet_is_the_lowest_face(w, axis, sign):
    R = se3.rotation_exp(3 * w).matrix()
    a, s = support_facet(R)
    n_W = s * R[:, a]
    assert all(n_W[2] <= sign * R[2, axis] + 1e-12 for axis in range(3) for sign in (1, -1))


@settings(max_examples=40, deadline=None)
@given(vec3, st.floats(-0.01, 0.01), st.floats(-0.01, 0.01))
def test_placement_anchor_puts_the_facet_on_the_target_against_the_normal(w, dx, dy):
    """Facet centre on the target point (plus clearance), facet normal opposite the surface normal,
    and among rotations about that normal the one nearest the object's current orientation."""
    scene = two_block_scene()
    R_GO = se3.rotation_exp(2 * w).matrix()
    axis, sign = support_facet(np.diag([1.0, -1.0, -1.0]) @ R_GO)
    held = Held(0, R_GO, np.array([0.0, 0.0, 0.01]), axis, sign)
    planner = PlacementPlanner(WarpCollisionFilter("cpu"))
    R_WG = np.diag([1.0, -1.0, -1.0])
    p_WG = scene.centers[1] + [dx, dy, 0.25]
    suggestion = planner.suggest(held, R_WG, p_WG, scene)
    assume(suggestion.diagnostics.hit is not None and suggestion.diagnostics.hit.box_id == 1)
    R_WF, p_WF = suggestion.diagnostics.R_WA, suggestion.diagnostics.p_WA  # the anchor (facet frame)
    n_t, p_t = suggestion.diagnostics.hit.n_W, suggestion.diagnostics.hit.p_WT
    np.testing.assert_allclose(R_WF[:, 2], -n_t, atol=1e-12)
    np.testing.assert_allclose(p_WF, p_t + planner.config.clearance * n_t, atol=1e-12)
    R_OF, _ = facet_frame(held, CUBE)
    current = RotationMatrix(R_WG @ R_GO @ R_OF)
    best = se3.angle_between(RotationMatrix(R_WF), current)
    for a in np.linspace(-np.pi, np.pi, 361):
        other = RotationMatrix(R_WF @ RotationMatrix.MakeZRotation(a).matrix())
        assert se3.angle_between(other, current) >= best - 1e-9
    if suggestion.valid:  # the offered placement keeps the object's centre over the support
        p_S = scene.rotations[1].T @ (suggestion.p_WO - scene.centers[1])
        assert np.all(np.abs(p_S[:2]) <= scene.half_extents[1, :2])
        # and the gripper goal carries the object there: X_WG X_GO = X_WO
        np.testing.assert_allclose(suggestion.R_WG @ R_GO, suggestion.R_WO, atol=1e-9)
        np.testing.assert_allclose(suggestion.R_WG @ held.p_GO + suggestion.p_WG, suggestion.p_WO,
                                   atol=1e-9)


def test_no_placement_offered_off_the_edge_of_a_tower():
    """A narrow support (a 3.2 cm cube) pointed at near its edge: every offered placement still has
    the object's centre over the cube; with the support check off, edge placements would appear."""
    scene = two_block_scene(support_half=CUBE, support_yaw=0.0)
    held = Held(0, np.eye(3), np.array([0.0, 0.0, 0.02]), 2, 1.0)
    planner = PlacementPlanner(WarpCollisionFilter("cpu"))
    R_WG = np.diag([1.0, -1.0, -1.0])
    suggestion = planner.suggest(held, R_WG, scene.centers[1] + [0.014, 0.0, 0.25], scene)
    assert suggestion.diagnostics.hit.box_id == 1
    if suggestion.valid:
        p_S = suggestion.p_WO - scene.centers[1]
        assert np.all(np.abs(p_S[:2]) <= CUBE[:2] - planner.config.support_margin + 1e-9)


@pytest.mark.slow
@pytest.mark.integration
def test_pick_and_place_a_block_on_another(scenario, settled_blocks_config1):
    scenario = scenario.with_assist(device="cpu")
    blocks = settled_blocks_config1
    names = [b.name for b in blocks]
    A, B = names.index("blue_1"), names.index("blue_0")

    def top(k):
        return blocks[k].X_WB.translation() + [0, 0, blocks[k].size.min() / 2]

    R = RotationMatrix.MakeZRotation(0.3) @ RotationMatrix(np.diag([1.0, -1.0, -1.0]))
    script = waypoint_script([
        Waypoint(0.0, RigidTransform(R, top(A) + [0.006, -0.004, 0.25])),
        Waypoint(5.0, None, assist=True),  # grasp A
        Waypoint(10.0, None, closed=True),
        Waypoint(11.0, RigidTransform(R, top(A) + [0, 0, 0.25]), closed=True),
        Waypoint(13.0, RigidTransform(R, top(B) + [0.004, 0.003, 0.25]), closed=True),
        Waypoint(19.0, None, closed=True, assist=True),  # place it on B
        Waypoint(24.0, None, closed=False),
        Waypoint(25.0, RigidTransform(R, top(B) + [0, 0, 0.25]), closed=False),
    ], workspace_view_rotation(scenario))
    teleop = build_teleop(scenario, blocks,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True))
    simulator = teleop.create_simulator()
    root = simulator.get_context()
    plant = teleop.plant
    context = plant.GetMyContextFromRoot(root)
    simulator.AdvanceTo(19.0)
    suggestion = teleop.assistance.GetOutputPort("suggestion").Eval(
        teleop.assistance.GetMyContextFromRoot(root))
    assert suggestion.kind == "place" and suggestion.target_id == B and suggestion.held_id == A
    simulator.AdvanceTo(27.0)  # released at 24 s, gripper gone at 25 s, 2 s to settle
    p_A = plant.EvalBodyPoseInWorld(context, teleop.scene.block_bodies[A]).translation()
    v_A = plant.EvalBodySpatialVelocityInWorld(context, teleop.scene.block_bodies[A])
    p_B = plant.EvalBodyPoseInWorld(context, teleop.scene.block_bodies[B]).translation()
    assert np.linalg.norm(p_A[:2] - p_B[:2]) < 0.008, "A is not on top of B"
    assert abs(p_A[2] - (p_B[2] + 0.032)) < 0.003
    assert np.linalg.norm(v_A.translational()) < 0.01  # resting
    np.testing.assert_allclose(p_A, suggestion.p_WO, atol=0.008)  # where the ghost was


@pytest.mark.slow
@pytest.mark.integration
def test_demo_pick_place_command(capsys):
    from teleop_drake.cli import main

    assert main(["demo", "pick-place", "--config", "1", "--device", "cpu"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("placed_ok=true reachable_checked=")
    assert int(last.split("=")[-1]) > 0


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.parametrize("orientation", ["standing", "lying_narrow_grip", "lying_wide_grip"])
def test_placed_block_stays_for_each_orientation_in_the_gripper(scenario, orientation):
    """A 3.2 x 3.2 x 6.4 cm block, grasped from above three ways (standing; lying, fingers across
    its 3.2 cm side; lying, fingers across its 6.4 cm side), is placed through assist on a wide
    block and still rests there 2 s after the gripper has left."""
    from teleop_drake.clutter import BlockSpec
    from teleop_drake.demo import block_tops, pick_place_script

    scenario = scenario.with_assist(device="cpu")
    unit = scenario.clutter.unit
    size = np.array([1.0, 1.0, 2.0]) * unit
    # The gripper keeps yaw 0.3 (R_WG_DOWN); the block's yaw decides which side the fingers close on.
    yaw = 0.3
    R = {
        "standing": RotationMatrix.MakeZRotation(yaw),
        "lying_narrow_grip": RotationMatrix.MakeZRotation(yaw) @ RotationMatrix.MakeYRotation(np.pi / 2),
        "lying_wide_grip": RotationMatrix.MakeZRotation(yaw + np.pi / 2)
        @ RotationMatrix.MakeYRotation(np.pi / 2),
    }[orientation]
    height = (np.abs(R.matrix()) @ size)[2]
    base = np.array([2.0, 2.0, 1.0]) * unit
    blocks = [
        BlockSpec("blue_0", "blue", size, RigidTransform(R, [0.5, -0.15, height / 2])),
        BlockSpec("grey_0", "grey", base, RigidTransform(RotationMatrix.MakeZRotation(yaw),
                                                         [0.5, 0.15, base[2] / 2])),
    ]
    tops = block_tops(blocks)
    script, duration = pick_place_script(tops, 0, 1, workspace_view_rotation(scenario),
                                         speed=0.8 * scenario.control.max_linear_speed)
    teleop = build_teleop(scenario, blocks,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True))
    simulator = teleop.create_simulator()
    simulator.AdvanceTo(duration - 3.5)  # placed, about to open (the script opens 3 s before the end)
    held = teleop.assistance.GetOutputPort("held").Eval(
        teleop.assistance.GetMyContextFromRoot(simulator.get_context()))
    grip_width = 2 * (np.abs(held.R_GO) @ (size / 2))[1]
    assert grip_width == pytest.approx(size[2] if orientation == "lying_wide_grip" else size[0],
                                       abs=1e-3)
    simulator.AdvanceTo(duration)
    plant = teleop.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    X_A = plant.EvalBodyPoseInWorld(context, teleop.scene.block_bodies[0])
    v_A = plant.EvalBodySpatialVelocityInWorld(context, teleop.scene.block_bodies[0])
    p_B = plant.EvalBodyPoseInWorld(context, teleop.scene.block_bodies[1]).translation()
    resting_height = (np.abs(X_A.rotation().matrix()) @ size)[2]
    assert abs(X_A.translation()[2] - (p_B[2] + base[2] / 2 + resting_height / 2)) < 0.004, (
        f"not resting on the base block: {X_A.translation()}")
    assert np.linalg.norm(X_A.translation()[:2] - p_B[:2]) < base[0] / 2
    assert np.linalg.norm(v_A.translational()) < 0.01
