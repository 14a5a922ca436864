"""Implicit (inference-based) assistance: the score, inference along scripted approaches, the
motion window, and that collided goals are never offered."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake import se3
from teleop_drake.assist.collision.reference import candidates_collide_reference
from teleop_drake.assist.collision.types import Boxes, CandidatePoses, scene_boxes
from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
from teleop_drake.assist.grasp import pose_distances, snap_grasps
from teleop_drake.assist.implicit import (
    ImplicitConfig,
    ImplicitPlanner,
    MotionWindow,
    goal_log_scores,
    goal_probabilities,
    grasp_goals,
)
from teleop_drake.messages import TABLE_ID, Held

CUBE = np.array([0.016, 0.016, 0.016])
SLAB = np.array([0.032, 0.032, 0.016])
TABLE = ([0.4, 0.0, -0.025], [0.65, 0.7, 0.025])
R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper pointing down, fingers closing along world y


def box_scene(blocks) -> Boxes:
    """Level blocks [(x, y, half extents)] resting on the table, then the table (id -1)."""
    centers = [[x, y, h[2]] for x, y, h in blocks] + [TABLE[0]]
    half = [h for _, _, h in blocks] + [TABLE[1]]
    n = len(blocks)
    return Boxes(np.array(centers, dtype=float), np.repeat(np.eye(3)[None], n + 1, axis=0),
                 np.array(half, dtype=float), np.append(np.arange(n), TABLE_ID))


@pytest.fixture(scope="module")
def collision_filter():
    return WarpCollisionFilter("cpu")


def pose(R, p) -> RigidTransform:
    return RigidTransform(RotationMatrix(R), p)


def approach(planner, scene, X_start, X_goal, steps=20, held=None, dt=0.1):
    """Moves the gripper along the straight line (geodesic in rotation) from X_start to X_goal,
    operator input on throughout, from a fresh motion window; the Inference after each step."""
    history, window = [], MotionWindow()
    for i in range(steps + 1):
        X = se3.interpolate(X_start, X_goal, i / steps)
        _, window, inference = planner.update(window, i * dt, X.rotation().matrix(), X.translation(),
                                              True, scene, held)
        history.append(inference)
    return history


def nearest_free_goal(inference, target_id, R_ref):
    """The row of the target's free goal whose rotation is nearest R_ref."""
    rows = np.flatnonzero(inference.free & (inference.goals.target_ids == target_id))
    assert len(rows) > 0
    angles = [se3.angle_between(RotationMatrix(inference.goals.R_WG[r]), RotationMatrix(R_ref))
              for r in rows]
    return int(rows[int(np.argmin(angles))])


def test_scores_match_a_hand_computation():
    """S at the origin, U 10 cm along x; G1 20 cm further along x, G2 at y = 0.2 turned 90 degrees
    about z. d^2 = |dp|^2 + 2 beta^2 (1 - tr(R)/3), beta = 0.15; tr(Rz(90)) = 1 gives 0.03."""
    R_WS = R_WU = np.eye(3)
    p_WS, p_WU = np.zeros(3), np.array([0.1, 0.0, 0.0])
    R_WG = np.array([np.eye(3), RotationMatrix.MakeZRotation(np.pi / 2).matrix()])
    p_WG = np.array([[0.3, 0.0, 0.0], [0.0, 0.2, 0.0]])
    scores = goal_log_scores(R_WS, p_WS, R_WU, p_WU, R_WG, p_WG, beta=0.15)
    # -C(S->U) - C(U->G) + C(S->G) - d(U, G):
    g1 = -0.01 - 0.04 + 0.09 - 0.2
    g2 = -0.01 - (0.01 + 0.04 + 0.03) + (0.04 + 0.03) - np.sqrt(0.08)
    np.testing.assert_allclose(scores, [g1, g2], atol=1e-12)
    p = goal_probabilities(np.append(scores, -np.inf))  # an excluded goal gets 0
    np.testing.assert_allclose(p, [1 / (1 + np.exp(g2 - g1)), 1 / (1 + np.exp(g1 - g2)), 0.0], atol=1e-12)
    # At the window's start (U = S) only the distance term is left: the nearest goal wins.
    at_start = goal_log_scores(R_WS, p_WS, R_WS, p_WS, R_WG, p_WG, beta=0.15)
    np.testing.assert_allclose(at_start, [-0.3, -np.sqrt(0.07)], atol=1e-12)


def test_grasp_goals_are_the_snap_grasps_of_every_block(settled_blocks_config1, scenario):
    scene = scene_boxes(settled_blocks_config1, scenario.table.size, scenario.table.center_xy)
    goals = grasp_goals(scene, depth=0.015)
    assert len(goals) == 24 * len(settled_blocks_config1)
    for k in range(len(settled_blocks_config1)):
        snaps = snap_grasps(k, scene, 0.015)
        np.testing.assert_allclose(goals.R_WG[24 * k:24 * (k + 1)], snaps.rotations, atol=1e-12)
        np.testing.assert_allclose(goals.p_WG[24 * k:24 * (k + 1)], snaps.positions, atol=1e-12)
        assert np.all(goals.target_ids[24 * k:24 * (k + 1)] == k)


@pytest.mark.parametrize("target", [1, 2, 3])
def test_heading_for_a_grasp_makes_it_the_argmax_before_arrival(collision_filter, target):
    """Four cubes; starting 20 cm above cube 0, the gripper heads in a straight line for a grasp of
    another cube. At first cube 0's grasp is offered (the nearest); from 60 % of the way on, the
    goal being approached is."""
    scene = box_scene([(0.45, -0.15, CUBE), (0.45, 0.15, CUBE), (0.65, -0.15, CUBE), (0.65, 0.15, CUBE)])
    planner = ImplicitPlanner(collision_filter)
    R_start = RotationMatrix.MakeZRotation(0.3).matrix() @ R_DOWN
    X_start = pose(R_start, scene.centers[0] + [0, 0, 0.2])
    first, _, inference = planner.update(MotionWindow(), 0.0, R_start, X_start.translation(), False, scene)
    assert first.kind == "grasp" and first.target_id == 0 and first.snapped
    row = nearest_free_goal(inference, target, R_start)
    goal = inference.goals
    history = approach(planner, scene, X_start, pose(goal.R_WG[row], goal.p_WG[row]))
    assert history[1].goals.target_ids[history[1].best] == 0
    assert all(h.best == row for h in history[12:]), [h.best for h in history]


def test_heading_for_a_grasp_in_the_settled_clutter(collision_filter, settled_blocks_config1, scenario):
    """Configuration 1: from 25 cm over the middle of the clutter, heading for blue_1 (one of the
    few blocks with a collision-free axis-aligned grasp there) makes its grasp the offer before
    arrival."""
    blocks = settled_blocks_config1
    scene = scene_boxes(blocks, scenario.table.size, scenario.table.center_xy)
    target = [b.name for b in blocks].index("blue_1")
    planner = ImplicitPlanner(collision_filter)
    R_start = RotationMatrix.MakeZRotation(0.4).matrix() @ R_DOWN
    X_start = pose(R_start, [0.5, 0.0, 0.25])
    _, _, inference = planner.update(MotionWindow(), 0.0, R_start, X_start.translation(), False, scene)
    row = nearest_free_goal(inference, target, R_start)
    goal = inference.goals
    history = approach(planner, scene, X_start, pose(goal.R_WG[row], goal.p_WG[row]))
    assert history[0].best != row
    assert all(h.best == row for h in history[14:]), [h.best for h in history]
    assert history[-1].probabilities[row] == history[-1].probabilities.max()


def held_cube(scene: Boxes, box: int, R_WG, p_WG) -> tuple[Boxes, Held]:
    """The scene with block `box` in the gripper at X_WG (a top grasp, centre 1 mm below G)."""
    p_GO = np.array([0.0, 0.0, 0.001])
    centers = scene.centers.copy()
    centers[box] = p_WG + R_WG @ p_GO
    rotations = scene.rotations.copy()
    rotations[box] = R_WG @ R_DOWN  # level in the world, as it was picked
    return Boxes(centers, rotations, scene.half_extents, scene.ids), Held(box, R_DOWN, p_GO, 2, -1.0)


def test_heading_for_a_placement_makes_it_the_argmax_before_arrival(collision_filter):
    """Holding a cube over block 2, the gripper heads for a placement on block 1's top: it becomes
    the offer well before arrival, with the held block's pose on the support."""
    base = box_scene([(0.5, 0.0, CUBE), (0.45, -0.15, SLAB), (0.55, 0.15, CUBE)])
    R_start = RotationMatrix.MakeZRotation(-0.2).matrix() @ R_DOWN
    p_start = base.centers[2] + [0, 0, 0.2]
    scene, held = held_cube(base, 0, R_start, p_start)
    planner = ImplicitPlanner(collision_filter)
    first, _, inference = planner.update(MotionWindow(), 0.0, R_start, p_start, False, scene, held)
    assert first.kind == "place" and first.held_id == 0 and first.target_id == 2
    assert set(inference.goals.target_ids) == {1, 2, TABLE_ID}  # not on the held block itself
    row = nearest_free_goal(inference, 1, R_start)
    goals = inference.goals
    history = approach(planner, scene, pose(R_start, p_start), pose(goals.R_WG[row], goals.p_WG[row]),
                       held=held)
    # Table placements under the path lead midway (they are nearer U, and approached too).
    assert all(h.best == row for h in history[14:]), [h.best for h in history]
    # Free means free for the hand and the held cube, swept to the standoff (exact reference).
    _, boxes, ignore = planner.goals(scene, held)
    reference = candidates_collide_reference(CandidatePoses(goals.R_WC, goals.p_WC), boxes, scene,
                                             ignore)
    np.testing.assert_array_equal(inference.free, ~reference)
    assert reference[goals.target_ids == TABLE_ID].any()  # table cells under the blocks
    assert all(not reference[h.best] for h in history)
    offer, _, _ = planner.update(MotionWindow(), 2.1, goals.R_WG[row], goals.p_WG[row], True, scene, held)
    assert offer.kind == "place" and offer.target_id == 1 and offer.snapped
    # The held cube sits centred on the slab's top face, `clearance` above it, level.
    top = base.centers[1] + [0, 0, SLAB[2] + planner.place_config.clearance + CUBE[2]]
    np.testing.assert_allclose(offer.p_WO, top, atol=1e-9)
    np.testing.assert_allclose(offer.R_WG @ held.R_GO, offer.R_WO, atol=1e-12)
    np.testing.assert_allclose(offer.approach_W, [0, 0, -1], atol=1e-12)


def test_window_restarts_after_two_seconds_without_input_and_not_before(collision_filter):
    scene = box_scene([(0.5, 0.0, CUBE)])
    planner = ImplicitPlanner(collision_filter, config=ImplicitConfig(reset_after=2.0))
    p0 = np.array([0.5, 0.0, 0.3])

    window = MotionWindow()

    def at(t, dx, active, held=None):
        nonlocal window
        _, window, _ = planner.update(window, t, R_DOWN, p0 + [dx, 0, 0], active, scene, held)
        return window.p_WS

    np.testing.assert_allclose(at(0.0, 0.0, False), p0)  # the first update starts a window
    at(0.5, 0.01, True)
    np.testing.assert_allclose(at(1.0, 0.02, True), p0)  # moving: S stays
    for t in (1.5, 2.0, 2.9):  # idle, less than 2 s since the last input at 1.0
        np.testing.assert_allclose(at(t, 0.03, False), p0)
    np.testing.assert_allclose(at(3.0, 0.03, False), p0 + [0.03, 0, 0])  # 2 s idle: S := U
    np.testing.assert_allclose(at(3.5, 0.04, False), p0 + [0.04, 0, 0])  # idle on: S follows U
    # Input again: the window runs from where the gripper rested.
    np.testing.assert_allclose(at(3.6, 0.05, True), p0 + [0.04, 0, 0])
    np.testing.assert_allclose(at(3.7, 0.06, True), p0 + [0.04, 0, 0])
    # Picking or releasing starts a window at once.
    held = Held(0, R_DOWN, np.zeros(3), 2, -1.0)
    np.testing.assert_allclose(at(3.8, 0.07, True, held), p0 + [0.07, 0, 0])
    np.testing.assert_allclose(at(3.9, 0.08, True, held), p0 + [0.07, 0, 0])
    np.testing.assert_allclose(at(4.0, 0.09, True), p0 + [0.09, 0, 0])


def test_the_planner_keeps_no_window(collision_filter):
    """An update depends on the window it is given, not on the updates before it: the same window
    and pose give the same inference after another run's update in between; windows are read-only."""
    scene = box_scene([(0.45, -0.15, CUBE), (0.45, 0.15, CUBE)])
    planner = ImplicitPlanner(collision_filter)
    start = planner.update(MotionWindow(), 0.0, R_DOWN, np.array([0.45, -0.15, 0.2]), True, scene).window
    step = (0.5, R_DOWN, np.array([0.45, 0.0, 0.1]), True, scene)
    first = planner.update(start, *step)
    planner.update(MotionWindow(), 3.0, R_DOWN, np.array([0.45, 0.15, 0.1]), False, scene)
    again = planner.update(start, *step)
    np.testing.assert_array_equal(again.inference.log_scores, first.inference.log_scores)
    assert again.suggestion.target_id == first.suggestion.target_id
    np.testing.assert_array_equal(again.window.p_WS, first.window.p_WS)
    assert again.window.last_input == first.window.last_input == 0.5
    with pytest.raises(ValueError):
        start.p_WS[0] = 0.0


def test_collided_goals_are_never_offered(collision_filter):
    """Cube 0 with cube 1 6 mm away along y: the grasps of either with the fingers closing along y
    put a finger into the other. Heading straight for such a grasp, the inference (scores over all
    goals) would pick it; the planner offers only goals that the exact reference filter finds free,
    and gives the collided ones probability 0."""
    scene = box_scene([(0.5, 0.0, CUBE), (0.5, 0.038, CUBE), (0.5, -0.2, CUBE)])
    planner = ImplicitPlanner(collision_filter)
    R_start = R_DOWN
    X_start = pose(R_start, [0.5, -0.2, 0.25])
    _, _, inference = planner.update(MotionWindow(), 0.0, R_start, X_start.translation(), False, scene)
    goals = inference.goals
    reference = candidates_collide_reference(CandidatePoses(goals.R_WG, goals.p_WG),
                                             planner.hand_with_corridor, scene)
    np.testing.assert_array_equal(inference.free, ~reference)
    # The top grasp of cube 0 with the fingers along y, as the gripper points now: collided.
    row = int(np.argmin(pose_distances(goals.R_WG, goals.p_WG, R_DOWN,
                                       scene.centers[0] + [0, 0, CUBE[2] - 0.015])))
    assert reference[row]
    history = approach(planner, scene, X_start, pose(goals.R_WG[row], goals.p_WG[row]))
    unfiltered = [int(np.argmax(goal_log_scores(h.R_WS, h.p_WS, h.R_WU, h.p_WU, goals.R_WG, goals.p_WG)))
                  for h in history]
    assert unfiltered[-1] == row  # without the filter, the approached goal would be offered
    for h in history:
        assert h.best is not None and not reference[h.best]
        assert np.all(h.probabilities[reference] == 0) and np.isclose(h.probabilities.sum(), 1)
    assert history[-1].best != row



@pytest.mark.parametrize("p_block, reachable", [([0.5, 0.1], True), ([1.0, 0.0], False)])
def test_with_reach_the_offer_has_its_arm_configuration(collision_filter, p_block, reachable):
    """With a reachability checker the offered goal comes with q (its IK solution), and a block at
    the far edge of the table gets no offer, marked unreachable."""
    from teleop_drake.assist.reach import ReachabilityChecker

    q0 = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785])
    reach = ReachabilityChecker(q_nominal=q0)
    planner = ImplicitPlanner(collision_filter, reach=reach)
    scene = box_scene([(*p_block, CUBE)])
    offer, _, _ = planner.update(MotionWindow(), 0.0, R_DOWN, scene.centers[0] + [0, 0, 0.2], False,
                                 scene, q_seed=q0)
    assert offer.diagnostics.reach_checks > 0
    # Each check solves the pose and, where the pose has a solution, its standoff.
    assert offer.diagnostics.reach_checks <= offer.diagnostics.ik_calls <= 2 * offer.diagnostics.reach_checks
    if not reachable:
        assert not offer.valid and offer.diagnostics.unreachable and offer.diagnostics.n_free > 0
        return
    assert offer.kind == "grasp" and offer.q is not None
    X = reach.model.link_frames(offer.q)[0, 9]  # G
    np.testing.assert_allclose(X[:3, 3], offer.p_WG, atol=1e-6)
    np.testing.assert_allclose(X[:3, :3], offer.R_WG, atol=1e-6)
