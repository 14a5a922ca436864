"""Explicit grasp assistance, the pure parts: pointing, anchor, pattern, selection, snapping."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    GeometryInstance,
    ProximityProperties,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from teleop_drake import se3
from teleop_drake.assist.candidates import PatternConfig, apply_pattern, make_pattern
from teleop_drake.assist.collision.types import Boxes
from teleop_drake.assist.grasp import grasp_anchor, pattern_distances, pose_distances, snap_grasps
from teleop_drake.assist.pointing import RayHit, cast_ray

unit = st.floats(-1.0, 1.0, allow_nan=False)
vec3 = st.tuples(unit, unit, unit).map(np.array)


def random_boxes(rng, m=6) -> Boxes:
    rotations = np.array([se3.rotation_exp(rng.uniform(-3, 3, 3)).matrix() for _ in range(m)])
    return Boxes(rng.uniform(-0.3, 0.3, (m, 3)), rotations, rng.uniform(0.01, 0.08, (m, 3)),
                 np.arange(m))


class DrakeBoxes:
    """The same boxes in a SceneGraph, to ask Drake's own signed-distance queries."""

    def __init__(self, boxes: Boxes):
        builder = DiagramBuilder()
        scene_graph = builder.AddSystem(SceneGraph())
        source = scene_graph.RegisterSource("boxes")
        self.ids = []
        for i in range(len(boxes)):
            X = RigidTransform(RotationMatrix(boxes.rotations[i]), boxes.centers[i])
            gid = scene_graph.RegisterAnchoredGeometry(
                source, GeometryInstance(X, Box(*(2 * boxes.half_extents[i])), f"box{i}"))
            scene_graph.AssignRole(source, gid, ProximityProperties())
            self.ids.append(gid)
        self.diagram = builder.Build()
        context = self.diagram.CreateDefaultContext()
        self.query = scene_graph.get_query_output_port().Eval(
            scene_graph.GetMyContextFromRoot(context))

    def distances(self, p):
        """Signed distance from p to each box, in box order."""
        by_id = {r.id_G: r for r in self.query.ComputeSignedDistanceToPoint(p, threshold=10.0)}
        return [by_id[g] for g in self.ids]


@pytest.mark.parametrize("seed", range(5))
def test_ray_hits_agree_with_drake_signed_distance(seed):
    rng = np.random.default_rng(seed)
    boxes = random_boxes(rng)
    drake = DrakeBoxes(boxes)
    hits = 0
    for _ in range(200):
        origin = rng.uniform(-0.6, 0.6, 3)
        target = boxes.centers[rng.integers(len(boxes))] + rng.uniform(-0.05, 0.05, 3)
        hit = cast_ray(origin, target - origin, boxes)
        inside = [d.distance < 0 for d in drake.distances(origin)]
        if hit is None:
            continue
        assert not inside[hit.box]
        hits += 1
        d = drake.distances(hit.p_WT)[hit.box]
        assert abs(d.distance) < 1e-9  # on the surface of the box it names
        # Just before the hit the ray is outside every box it has not started in.
        direction = (target - origin) / np.linalg.norm(target - origin)
        before = drake.distances(hit.p_WT - 1e-6 * direction)
        assert all(b.distance > 0 or inside[i] for i, b in enumerate(before))
        # The normal is the face's, as Drake's gradient says just outside it.
        outside = drake.distances(hit.p_WT + 1e-4 * hit.n_W)[hit.box]
        np.testing.assert_allclose(outside.grad_W, hit.n_W, atol=1e-6)
    assert hits > 100


def test_ray_misses_ignores_and_table():
    boxes = Boxes(np.array([[0.5, 0, 0.016], [0.4, 0, -0.025]]), np.array([np.eye(3)] * 2),
                  np.array([[0.016] * 3, [0.6, 0.7, 0.025]]), np.array([0, -1]))
    down = [0, 0, -1.0]
    hit = cast_ray([0.5, 0, 0.3], down, boxes)
    assert hit.box_id == 0 and np.allclose(hit.p_WT, [0.5, 0, 0.032]) and np.allclose(hit.n_W, [0, 0, 1])
    table = cast_ray([0.5, 0, 0.3], down, boxes, ignore_ids=(0,))
    assert table.box_id == -1 and np.isclose(table.p_WT[2], 0.0)
    assert cast_ray([0.5, 0, 0.3], [0, 0, 1.0], boxes) is None  # pointing at the sky
    assert cast_ray([0.5, 0, 0.3], down, boxes, max_distance=0.1) is None


@settings(max_examples=200)
@given(vec3, vec3, st.floats(0.0, 0.03))
def test_anchor_approach_is_minus_normal_and_yaw_nearest(w, n, depth):
    assume(np.linalg.norm(n) > 0.1)
    n = n / np.linalg.norm(n)
    R_WG = se3.rotation_exp(3 * w).matrix()
    hit = RayHit(0.1, np.array([0.1, 0.2, 0.3]), n, 0, 0)
    R_WA, p_WA = grasp_anchor(hit, R_WG, depth)
    np.testing.assert_allclose(R_WA.T @ R_WA, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R_WA), 1.0)
    np.testing.assert_allclose(R_WA[:, 2], -n, atol=1e-12)  # exactly -n
    np.testing.assert_allclose(p_WA, hit.p_WT - depth * n, atol=1e-12)
    # No other rotation about the approach axis is nearer the current gripper (sampled, fine).
    best = se3.angle_between(RotationMatrix(R_WA), RotationMatrix(R_WG))
    for a in np.linspace(-np.pi, np.pi, 721):
        R_other = R_WA @ RotationMatrix.MakeZRotation(a).matrix()
        assert se3.angle_between(RotationMatrix(R_other), RotationMatrix(R_WG)) >= best - 1e-9


def test_default_pattern_is_the_papers_disc():
    pattern = make_pattern()
    assert len(pattern) == 7125
    radial = np.linalg.norm(pattern.positions[:, :2], axis=1)
    assert radial.max() == pytest.approx(0.01)  # 2 cm diameter
    assert np.ptp(pattern.positions[:, 2]) == pytest.approx(0.01)  # 1 cm thick
    assert len(pattern.rotations) == 75  # 15 yaws x 5 tilts, shared by all candidates
    for R in pattern.rotations:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert len(make_pattern(PatternConfig(yaw_count=13, depths=[0.0, 0.0075]))) == 13 * 5 * 19 * 2


def test_pattern_distances_equal_pose_distance_to_the_anchor():
    pattern = make_pattern()
    R_WA = se3.rotation_exp([0.3, -1.0, 2.0]).matrix()
    p_WA = np.array([0.4, -0.1, 0.2])
    R_WC, p_WC = apply_pattern(R_WA, p_WA, pattern)
    expected = pose_distances(R_WC, p_WC, R_WA, p_WA)
    np.testing.assert_allclose(pattern_distances(pattern), expected, atol=1e-9)
    assert pattern_distances(pattern)[0] == 0.0  # the anchor itself is candidate 0


def test_snap_grasps_are_the_24_axis_aligned_grasps():
    R_WB = se3.rotation_exp([0.2, 0.1, 0.7]).matrix()
    boxes = Boxes(np.array([[0.5, 0.0, 0.05]]), R_WB[None], np.array([[0.016, 0.032, 0.064]]),
                  np.array([0]))
    snaps = snap_grasps(0, boxes, depth=0.015)
    assert len(snaps) == 24
    for R, p in zip(snaps.rotations, snaps.positions):
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1)
        R_BG = R_WB.T @ R
        assert np.allclose(np.abs(R_BG).max(axis=0), 1)  # axis aligned with the block
        p_B = R_WB.T @ (p - boxes.centers[0])
        a = int(np.argmax(np.abs(R_BG[:, 2])))
        assert np.isclose(abs(p_B[a]), boxes.half_extents[0, a] - 0.015)  # 1.5 cm inside a face
        assert np.allclose(np.delete(p_B, a), 0)  # on the face's centre line
    assert len({tuple(np.round(R.ravel(), 6)) for R in snaps.rotations}) == 24


class ReferenceFilter:
    """The float64 reference behind the filter API the planner uses (slow, exact)."""

    def set_scene(self, scene):
        self.scene = scene

    def collides(self, candidates, hand, ignore_ids=(), return_near_count=False):
        from teleop_drake.assist.collision.reference import candidates_collide_reference

        colliding = candidates_collide_reference(candidates, hand, self.scene, ignore_ids)
        # No broad phase here: every box not ignored is near.
        near = int(np.count_nonzero(~np.isin(self.scene.ids, list(ignore_ids))))
        return (colliding, near) if return_near_count else colliding

    def collides_pattern(self, R_WA, p_WA, pattern, hand, ignore_ids=(), return_near_count=False):
        from teleop_drake.assist.collision.types import CandidatePoses

        return self.collides(CandidatePoses(*apply_pattern(R_WA, p_WA, pattern)), hand, ignore_ids,
                             return_near_count)


def clutter_scene():
    from teleop_drake.assist.collision.types import scene_boxes
    from teleop_drake.clutter import clutter_seed, generate_blocks
    from teleop_drake.scenario import Scenario

    s = Scenario()
    blocks = generate_blocks(s.clutter, clutter_seed(s.clutter, "1"))
    return scene_boxes(blocks, s.table.size, s.table.center_xy)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 33), st.floats(-0.012, 0.012), st.floats(-0.012, 0.012), st.floats(-0.4, 0.4))
def test_offered_grasp_is_free_and_nearest(block, dx, dy, yaw):
    """Against the exact reference: the offered candidate is collision-free, and no free candidate
    is nearer the anchor (snapping off, so the choice is the search's own)."""
    from teleop_drake.assist.grasp import GraspConfig, GraspPlanner

    scene = clutter_scene()
    config = GraspConfig(snap_distance=0.0, pattern=PatternConfig(yaw_count=7, depths=[0.0, 0.004]))
    planner = GraspPlanner(ReferenceFilter(), config)
    R_WG = RotationMatrix.MakeZRotation(yaw).matrix() @ np.diag([1.0, -1.0, -1.0])
    top = scene.centers[block] + [dx, dy, (np.abs(scene.rotations[block]) @ scene.half_extents[block])[2]]
    suggestion = planner.suggest(R_WG, top + [0, 0, 0.2], scene)
    assume(suggestion.diagnostics.hit is not None and suggestion.diagnostics.hit.box_id >= 0)
    planner.filter.set_scene(scene)
    anchor = suggestion.diagnostics
    colliding = planner.filter.collides_pattern(anchor.R_WA, anchor.p_WA, planner.pattern,
                                                planner.hand_with_corridor)
    d = pattern_distances(planner.pattern)
    if not suggestion.valid:
        assert colliding.all()
        return
    R_WC, p_WC = apply_pattern(anchor.R_WA, anchor.p_WA, planner.pattern)
    chosen = np.flatnonzero(np.all(np.isclose(p_WC, suggestion.p_WG), axis=1)
                            & np.all(np.isclose(R_WC, suggestion.R_WG), axis=(1, 2)))
    assert len(chosen) == 1 and not colliding[chosen[0]]
    assert d[chosen[0]] <= d[~colliding].min() + 1e-12
    assert suggestion.diagnostics.n_free == np.count_nonzero(~colliding)


def single_block_scene(p_block):
    return Boxes(np.array([p_block, [0.4, 0.0, -0.025]]), np.array([np.eye(3)] * 2),
                 np.array([[0.016] * 3, [0.65, 0.7, 0.025]]), np.array([0, -1]))


@pytest.mark.parametrize("p_block, reachable", [
    ([0.5, 0.1, 0.016], True),
    ([1.0, 0.0, 0.016], False),  # the far edge of the table
    ([0.02, 0.0, 0.016], False),  # under the robot
])
def test_only_reachable_grasps_are_offered_and_their_ik_reproduces_them(p_block, reachable):
    from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
    from teleop_drake.assist.grasp import GraspPlanner
    from teleop_drake.assist.reach import ReachabilityChecker
    from teleop_drake.robot.model import GRIPPER_FRAME
    from teleop_drake.robot.panda import make_arm_plant

    q0 = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785])
    planner = GraspPlanner(WarpCollisionFilter("cpu"), reach=ReachabilityChecker(q_nominal=q0))
    scene = single_block_scene(np.array(p_block))
    R_WG = np.diag([1.0, -1.0, -1.0])
    suggestion = planner.suggest(R_WG, scene.centers[0] + [0, 0, 0.2], scene, q_seed=q0)
    assert suggestion.diagnostics.hit is not None and suggestion.diagnostics.hit.box_id == 0
    if not reachable:
        assert not suggestion.valid
        assert suggestion.diagnostics.unreachable and suggestion.diagnostics.n_free > 0
        return
    assert suggestion.valid and suggestion.q is not None
    arm = make_arm_plant()
    context = arm.CreateDefaultContext()
    arm.SetPositions(context, suggestion.q)
    X = arm.CalcRelativeTransform(context, arm.world_frame(), arm.GetFrameByName(GRIPPER_FRAME))
    assert np.linalg.norm(X.translation() - suggestion.p_WG) < 1e-3
    assert se3.angle_between(X.rotation(), RotationMatrix(suggestion.R_WG)) < np.deg2rad(1)
    lower, upper = arm.GetPositionLowerLimits(), arm.GetPositionUpperLimits()
    assert np.all(suggestion.q >= lower) and np.all(suggestion.q <= upper)


def test_pointing_just_past_a_block_keeps_its_grasp_and_farther_drops_it():
    """The ray just past a block's edge keeps the block's grasp (re-checked for collision against
    the scene as it is, see test_sound_offers.py, but with no reach checks of its own, so that
    they are not counted twice); farther across the table, the grasp goes."""
    from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
    from teleop_drake.assist.grasp import GraspPlanner
    from teleop_drake.assist.reach import ReachabilityChecker

    q0 = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785])
    planner = GraspPlanner(WarpCollisionFilter("cpu"), reach=ReachabilityChecker(q_nominal=q0))
    scene = single_block_scene(np.array([0.5, 0.0, 0.016]))
    R_WG = np.diag([1.0, -1.0, -1.0])
    on_block = planner.suggest(R_WG, np.array([0.5, 0.0, 0.2]), scene, q_seed=q0)
    assert on_block.kind == "grasp" and on_block.diagnostics.reach_checks > 0
    just_past = planner.suggest(R_WG, np.array([0.5, 0.025, 0.2]), scene, previous=on_block, q_seed=q0)
    # 9 mm past the edge, 2.5 cm across from the last hit: kept, with the block's hit.
    assert just_past.kind == "grasp" and just_past.p_WG is on_block.p_WG and just_past.q is on_block.q
    assert just_past.diagnostics.hit is on_block.diagnostics.hit
    assert just_past.diagnostics.reach_checks == just_past.diagnostics.ik_calls == 0
    far = planner.suggest(R_WG, np.array([0.5, 0.08, 0.2]), scene, previous=on_block)
    assert not far.valid and far.diagnostics.hit.box_id == -1


def test_assistance_in_imp_mode_offers_the_inferred_goal():
    """The Assistance system with an ImplicitPlanner, on fixed inputs: the grasp offered follows
    the gripper's heading, the window restarts after 2 s without input (held buttons count as
    input), and a pick starts a window with placements for the held block."""
    from pydrake.systems.analysis import Simulator

    from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
    from teleop_drake.assist.grasp import GraspPlanner
    from teleop_drake.assist.implicit import ImplicitPlanner
    from teleop_drake.assist.system import Assistance

    cube = np.full(3, 0.032)
    blocks = [RigidTransform([0.45, -0.12, 0.016]), RigidTransform([0.45, 0.12, 0.016])]
    fingers = [RigidTransform(), RigidTransform()]  # bodies 2 and 3, read only while closed
    collision_filter = WarpCollisionFilter("cpu")
    explicit = Assistance(GraspPlanner(collision_filter), None, [0, 1], [cube, cube], [1.3, 1.4, 0.05],
                          [0.4, 0.0], [2, 3])
    assert not explicit.HasInputPort("twist")  # the explicit system is unchanged
    planner = ImplicitPlanner(collision_filter)
    assistance = Assistance(None, None, [0, 1], [cube, cube], [1.3, 1.4, 0.05], [0.4, 0.0], [2, 3],
                            implicit=planner)
    context = assistance.CreateDefaultContext()
    R_WG = RotationMatrix(np.diag([1.0, -1.0, -1.0]))
    X_start = RigidTransform(R_WG, [0.45, -0.12, 0.22])

    def inputs(X_WG, twist=None, closed=0.0, body_poses=blocks + fingers, buttons=None):
        assistance.GetInputPort("X_WG").FixValue(context, X_WG)
        assistance.GetInputPort("body_poses").FixValue(context, body_poses)
        assistance.GetInputPort("gripper_closed").FixValue(context, [closed])
        assistance.GetInputPort("twist").FixValue(context, np.zeros(6) if twist is None else twist)
        if buttons is not None:
            assistance.GetInputPort("buttons").FixValue(context, buttons)

    def suggestion():
        return assistance.GetOutputPort("suggestion").Eval(context)

    def window():
        return assistance.motion_window(context)

    inputs(X_start)
    simulator = Simulator(assistance, context)
    simulator.AdvanceTo(0.1)
    assert suggestion().kind == "grasp" and suggestion().target_id == 0 and suggestion().snapped
    # Head for block 1's top grasp, twist on: its grasp is offered before arrival.
    X_goal = RigidTransform(R_WG, [0.45, 0.12, 0.017])
    for i in range(1, 11):
        inputs(RigidTransform(R_WG, X_start.translation() + i / 10 * (X_goal.translation()
                                                                     - X_start.translation())),
               twist=np.array([0, 0, 0, 0, 0.5, -0.5]))
        simulator.AdvanceTo(0.1 + 0.1 * i)
        if i >= 7:
            assert suggestion().target_id == 1, i
    np.testing.assert_allclose(window().p_WS, X_start.translation())
    # Still, assist held (twist zero): no restart; released: S := U after 2 s.
    inputs(X_goal, buttons=[1.0, 0, 0, 0])
    simulator.AdvanceTo(3.6)
    np.testing.assert_allclose(window().p_WS, X_start.translation())
    inputs(X_goal, buttons=[0.0, 0, 0, 0])
    simulator.AdvanceTo(5.5)
    np.testing.assert_allclose(window().p_WS, X_start.translation())
    simulator.AdvanceTo(5.7)
    np.testing.assert_allclose(window().p_WS, X_goal.translation())
    # Closed on block 1 (fingers 16 mm each side, the block between the pads): placements.
    X_lifted = RigidTransform(R_WG, [0.45, 0.12, 0.2])
    p_block = X_lifted.translation() + [0, 0, -0.001]
    y = R_WG.matrix()[:, 1]
    held_poses = [blocks[0], RigidTransform(p_block),
                  RigidTransform(p_block + 0.016 * y), RigidTransform(p_block - 0.016 * y)]
    inputs(X_lifted, closed=1.0, body_poses=held_poses)
    simulator.AdvanceTo(5.8)
    held = assistance.GetOutputPort("held").Eval(context)
    assert held is not None and held.box == 1
    offer = suggestion()
    assert offer.kind == "place" and offer.held_id == 1 and offer.snapped and offer.diagnostics.n_free > 0
    np.testing.assert_allclose(window().p_WS, X_lifted.translation())  # the pick restarted it
    assert assistance.reachability_checks(context) == 0  # no checker given


# The Assistance keeps its state in the Context ---------------------------------------------------


class SweepingGripper(LeafSystem):
    """Test input for an Assistance: the gripper pose moves in a straight line from p_start to
    p_end (pointing down at yaw 0.3) over `move_until` seconds and then rests; the twist is on while
    it moves. Both outputs are pure functions of time and of the path, a numeric parameter (so each
    context may sweep its own path).

    Output ports: X_WG (AbstractValue[RigidTransform]), twist (6). Parameter: [p_start, p_end]."""

    def __init__(self, move_until: float):
        super().__init__()
        self._R_WG = RotationMatrix.MakeZRotation(0.3) @ RotationMatrix(np.diag([1.0, -1.0, -1.0]))
        self._move_until = move_until
        self._path = self.DeclareNumericParameter(BasicVector(np.zeros(6)))
        self.DeclareAbstractOutputPort("X_WG", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WG)
        self.DeclareVectorOutputPort("twist", 6, self._calc_twist)

    def set_path(self, context, p_start, p_end):
        context.get_mutable_numeric_parameter(self._path).SetFromVector(np.r_[p_start, p_end])

    def _calc_X_WG(self, context, output):
        p_start, p_end = np.split(context.get_numeric_parameter(self._path).value(), 2)
        s = min(context.get_time() / self._move_until, 1.0)
        output.set_value(RigidTransform(self._R_WG, p_start + s * (p_end - p_start)))

    def _calc_twist(self, context, output):
        moving = context.get_time() < self._move_until
        output.SetFromVector(np.array([0, 0, 0, 0.5, 0.5, 0]) if moving else np.zeros(6))


def assistance_diagram(blocks, scenario, implicit: bool, move_until: float = 1.0):
    """An Assistance (exp or imp, with reachability, updating at 10 Hz) on the settled clutter's
    block poses, fed by a SweepingGripper; the fingers are never closed."""
    from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

    from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
    from teleop_drake.assist.grasp import GraspPlanner
    from teleop_drake.assist.implicit import ImplicitPlanner
    from teleop_drake.assist.place import PlacementPlanner
    from teleop_drake.assist.reach import ReachabilityChecker
    from teleop_drake.assist.system import Assistance

    collision_filter, reach = WarpCollisionFilter("cpu"), ReachabilityChecker()
    n = len(blocks)
    if implicit:
        planners = (None, None, ImplicitPlanner(collision_filter, reach=reach))
    else:
        planners = (GraspPlanner(collision_filter, reach=reach),
                    PlacementPlanner(collision_filter, reach=reach), None)
    builder = DiagramBuilder()
    assistance = builder.AddSystem(Assistance(
        planners[0], planners[1], range(n), [b.size for b in blocks], scenario.table.size,
        scenario.table.center_xy, [n, n + 1], period=0.1, implicit=planners[2]))
    gripper = builder.AddSystem(SweepingGripper(move_until))
    poses = [b.X_WB for b in blocks] + [RigidTransform(), RigidTransform()]  # the fingers: unread
    body_poses = builder.AddSystem(ConstantValueSource(AbstractValue.Make(poses)))
    closed = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.Connect(gripper.GetOutputPort("X_WG"), assistance.GetInputPort("X_WG"))
    builder.Connect(body_poses.get_output_port(), assistance.GetInputPort("body_poses"))
    builder.Connect(closed.get_output_port(), assistance.GetInputPort("gripper_closed"))
    if implicit:
        builder.Connect(gripper.GetOutputPort("twist"), assistance.GetInputPort("twist"))
    return builder.Build(), assistance, gripper


def suggestion_probe(assistance, implicit: bool):
    """What an Assistance shows at a time: its suggestion (all but the wall time), its running IK
    check count and, imp, its motion window."""

    def probe(diagram, root):
        context = assistance.GetMyContextFromRoot(root)
        s = assistance.GetOutputPort("suggestion").Eval(context)
        d = s.diagnostics
        seen = [str(s.kind), s.target_id, s.snapped, "none" if s.p_WG is None else s.p_WG.copy(),
                "none" if s.R_WG is None else s.R_WG.copy(), "none" if s.q is None else s.q.copy(),
                d.n_candidates, d.n_free, d.n_near, d.reach_checks, d.ik_calls, d.unreachable,
                assistance.reachability_checks(context)]
        if implicit:
            window = assistance.motion_window(context)
            seen += [window.p_WS.copy(), window.last_input]
        return seen

    return probe


def assert_paths_do_not_mix(diagram, gripper, probe, times, paths):
    """Each path swept by a context of its own, alone; then all of them at once, their contexts
    advanced alternately: each context sees what it saw alone. (Contexts that did the same thing
    in lockstep would hide state shared between them; these do different things.)"""
    from pydrake.systems.analysis import Simulator

    def simulator(path):
        context = diagram.CreateDefaultContext()
        gripper.set_path(gripper.GetMyMutableContextFromRoot(context), *path)
        simulator = Simulator(diagram, context)
        simulator.Initialize()
        return simulator

    def seen(simulator, t):
        simulator.AdvanceTo(t)
        return probe(diagram, simulator.get_context())

    alone = []
    for path in paths:
        one = simulator(path)
        alone.append([seen(one, t) for t in times])
    assert any(str(a) != str(b) for a, b in zip(alone[0], alone[1])), "the paths must differ to tell"
    together = [simulator(path) for path in paths]
    for k, t in enumerate(times):
        for i, one in enumerate(together):
            np.testing.assert_equal(seen(one, t), alone[i][k], err_msg=f"path {i}, t={t}")
    return alone


def _over(blocks, name):
    k = [b.name for b in blocks].index(name)
    return blocks[k].X_WB.translation() + [0.0, 0.0, 0.25]


def test_explicit_assistance_state_lives_in_the_context(settled_blocks_config1, scenario):
    """Sweeping the ray across the clutter: the grasps offered (and the running IK check count)
    are the same for contexts advanced alternately, sweeping two paths, as for each alone; and
    again after a context is reset (`assert_state_lives_in_the_context`)."""
    from context_checks import assert_state_lives_in_the_context

    blocks = settled_blocks_config1
    diagram, assistance, gripper = assistance_diagram(blocks, scenario, implicit=False)
    probe, times = suggestion_probe(assistance, False), [0.05, 0.35, 0.65, 0.95, 1.25]
    p, q = _over(blocks, "blue_1"), _over(blocks, "blue_0")
    paths = [(p - [0.06, 0.0, 0.0], p + [0.06, 0.0, 0.0]), (q + [0.0, 0.06, 0.0], q - [0.0, 0.06, 0.0])]
    alone = assert_paths_do_not_mix(diagram, gripper, probe, times, paths)
    assert all(any(s[0] == "grasp" for s in run) for run in alone)

    def prepare(diagram, root):
        gripper.set_path(gripper.GetMyMutableContextFromRoot(root), *paths[0])

    assert_state_lives_in_the_context(diagram, probe, times, prepare)


def test_implicit_assistance_state_lives_in_the_context(settled_blocks_config1, scenario):
    """Heading across the clutter for 1 s, then resting: the inferred goals and the motion window
    (kept from the start while moving, restarted at the rest pose 2 s after the input stopped) are
    the same for contexts advanced alternately, on two paths, as for each alone; and again after a
    context is reset (so no guess at a new run from the time is needed)."""
    from context_checks import assert_state_lives_in_the_context

    blocks = settled_blocks_config1
    diagram, assistance, gripper = assistance_diagram(blocks, scenario, implicit=True)
    probe, times = suggestion_probe(assistance, True), [0.05, 0.55, 1.05, 2.55, 3.15]
    p, q = _over(blocks, "blue_1"), _over(blocks, "blue_0")
    paths = [(p - [0.08, 0.0, 0.0], p + [0.0, 0.0, -0.1]), (q + [0.0, 0.08, 0.0], q + [0.0, 0.0, -0.1])]
    alone = assert_paths_do_not_mix(diagram, gripper, probe, times, paths)
    for (p_start, p_end), run in zip(paths, alone):
        for s in run[:4]:  # moving, then resting under 2 s: S kept
            np.testing.assert_allclose(s[-2], p_start)
        np.testing.assert_allclose(run[4][-2], p_end)  # 2 s idle: S := U

    def prepare(diagram, root):
        gripper.set_path(gripper.GetMyMutableContextFromRoot(root), *paths[0])

    assert_state_lives_in_the_context(diagram, probe, times, prepare)


def test_the_assist_sees_the_scene_that_the_clutter_was_built_as():
    """Assistance.scene_boxes, from the blocks' body poses, is scene_boxes of the blocks' specs:
    the same boxes, ids and table, so the scripts that rebuild the scene from logs see it too."""
    from teleop_drake.assist.collision.types import scene_boxes
    from teleop_drake.assist.system import Assistance
    from teleop_drake.clutter import clutter_seed, generate_blocks
    from teleop_drake.scenario import Scenario

    s = Scenario()
    blocks = generate_blocks(s.clutter, clutter_seed(s.clutter, "1"))
    assistance = Assistance(None, None, range(len(blocks)), [b.size for b in blocks], s.table.size,
                            s.table.center_xy, [0, 1])
    seen = assistance.scene_boxes([b.X_WB for b in blocks])
    built = scene_boxes(blocks, s.table.size, s.table.center_xy)
    for field in ("centers", "rotations", "half_extents", "ids"):
        np.testing.assert_array_equal(getattr(seen, field), getattr(built, field))
    assert seen.ids[-1] == -1 and len(seen) == len(blocks) + 1
