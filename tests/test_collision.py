"""Collision filter of grasp candidates: the numpy reference against Drake's geometry queries, and the
Warp filter (cpu; cuda when present) against the reference on random and adversarial poses."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import warp as wp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from teleop_drake.assist.candidates import CandidatePattern, PatternConfig, apply_pattern, make_pattern
from teleop_drake.assist.collision.hand import SweptBoxes, panda_hand_boxes, swept_back
from teleop_drake.assist.collision.reference import (
    candidates_collide_reference,
    obb_overlap,
)
from teleop_drake.assist.collision.types import Boxes, CandidatePoses, scene_boxes
from teleop_drake.assist.collision.warp_filter import TOLERANCE, WarpCollisionFilter, _Inputs

HAND = panda_hand_boxes(0.04)
CORRIDOR = swept_back(HAND, 0.15)
DELTA = 1e-6  # float32 rounding of the Warp filter stays well below this


def quaternion_to_matrix(q):
    """Rotation matrices (n, 3, 3) from quaternions (n, 4), w first, any nonzero length."""
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    ).transpose(2, 0, 1)


def rotations(rng, n):
    """n uniformly random rotation matrices (normalised Gaussian quaternions)."""
    return quaternion_to_matrix(rng.normal(size=(n, 4)))


def rot_axis(axis, angle):
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def grown(boxes: Boxes, d: float) -> Boxes:
    return replace(boxes, half_extents=boxes.half_extents + d)  # a SweptBoxes keeps its sweep


def boxes(centers, rots, halves, ids=None) -> Boxes:
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    ids = np.arange(len(centers)) if ids is None else np.asarray(ids)
    rots = np.asarray(rots, dtype=float).reshape(-1, 3, 3)
    return Boxes(centers, rots, np.asarray(halves, dtype=float).reshape(-1, 3), ids)


def sandwich(candidates, hand, scene, ignore_ids=()):
    """The reference for the hand grown by TOLERANCE -+ DELTA: the Warp filter answers for the hand
    grown by TOLERANCE, so its answer must lie between these two."""
    return [
        candidates_collide_reference(candidates, grown(hand, d), scene, ignore_ids)
        for d in (TOLERANCE - DELTA, TOLERANCE + DELTA)
    ]


def check_filter(result, candidates, hand, scene, ignore_ids=()):
    """The filter's contract. lo <= result <= hi implies the rule of the module docstring: since
    the exact answer <= lo, a colliding candidate is never reported free; since hi <= the answer
    for the hand grown by 2 x TOLERANCE, a free one is reported colliding only within the
    tolerance. Returns (lo, hi)."""
    lo, hi = sandwich(candidates, hand, scene, ignore_ids)
    assert not np.any(lo & ~result), "a candidate colliding by more than float32 rounding reported free"
    assert not np.any(result & ~hi), "a collision reported beyond the tolerance"
    return lo, hi


@pytest.fixture(scope="module")
def cpu_filter():
    return WarpCollisionFilter("cpu")


class _SavedBlock:
    """A block of bench/scene_config1.npz where Drake is missing, shaped like the BlockSpec that
    `top_anchor` reads (X_WB.rotation().matrix(), X_WB.translation(), size)."""

    def __init__(self, R, p, size):
        self.X_WB, self._R, self._p, self.size = self, R, p, size

    def rotation(self):
        return self

    def matrix(self):
        return self._R

    def translation(self):
        return self._p


@pytest.fixture(scope="module")
def real_scene():
    try:
        from teleop_drake.clutter import clutter_seed, generate_blocks
        from teleop_drake.scenario import Scenario
    except ImportError:  # no Drake (the GPU machine): the same scene, as saved by bench/filter.py
        data = np.load(Path(__file__).resolve().parent.parent / "bench" / "scene_config1.npz")
        scene = Boxes(data["centers"], data["rotations"], data["half_extents"], data["ids"])
        blocks = [_SavedBlock(*box) for box in zip(scene.rotations, scene.centers, 2 * scene.half_extents)]
        return blocks[: len(data["colors"])], scene

    s = Scenario()
    blocks = generate_blocks(s.clutter, clutter_seed(s.clutter, "1"))
    return blocks, scene_boxes(blocks, s.table.size, s.table.center_xy)


def top_anchor(block, yaw):
    """Gripper pointing down onto the block's top face centre, rotated by `yaw` about the vertical."""
    R_WA = rot_axis([0, 0, 1], yaw) @ np.diag([1.0, -1.0, -1.0])
    height = (np.abs(block.X_WB.rotation().matrix()) @ block.size)[2]
    return R_WA, block.X_WB.translation() + [0, 0, height / 2]


# --- (a) the reference against Drake --------------------------------------------------------------


@pytest.fixture(scope="module")
def drake_pair():
    """Two free bodies with a Box each; shapes change per example through SceneGraph.ChangeShape."""
    from pydrake.all import (
        AddMultibodyPlantSceneGraph,
        Box,
        CoulombFriction,
        DiagramBuilder,
        RigidTransform,
        RotationMatrix,
        SpatialInertia,
    )

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    bodies, geometries = [], []
    for name in "ab":
        body = plant.AddRigidBody(name, SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
        geometries.append(
            plant.RegisterCollisionGeometry(body, RigidTransform(), Box(1, 1, 1), name, CoulombFriction())
        )
        bodies.append(body)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = scene_graph.GetMyMutableContextFromRoot(context)

    def query(pair):
        for body, geometry, (c, R, h) in zip(bodies, geometries, pair):
            scene_graph.ChangeShape(sg_context, plant.get_source_id(), geometry, Box(*(2 * h)))
            plant.SetFreeBodyPose(plant_context, body, RigidTransform(RotationMatrix(R), c))
        query_object = scene_graph.get_query_output_port().Eval(sg_context)
        (distance,) = query_object.ComputeSignedDistancePairwiseClosestPoints()
        return query_object.HasCollisions(), distance.distance

    return query


unit = st.floats(-1, 1)
quaternion = st.tuples(unit, unit, unit, unit).filter(lambda q: np.linalg.norm(q) > 0.1)
half_extents = st.tuples(st.floats(0.003, 0.15), st.floats(0.003, 0.15), st.floats(0.003, 0.15))
box_pair_strategy = st.tuples(
    quaternion, half_extents, quaternion, half_extents,
    quaternion,  # the direction from the first centre to the second
    st.floats(0.2, 1.0),  # their distance, as a fraction of the bounding spheres' radii sum
)  # fmt: skip


def to_rotation(q):
    return quaternion_to_matrix(np.array([q]))[0]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(box_pair_strategy)
def test_reference_agrees_with_drake(drake_pair, pair):
    """Random pairs whose bounding spheres overlap (where the answer is in doubt)."""
    q1, h1, q2, h2, direction, fraction = pair
    h1, h2 = np.array(h1), np.array(h2)
    c2 = to_rotation(direction)[:, 0] * fraction * (np.linalg.norm(h1) + np.linalg.norm(h2))
    a, b = (np.zeros(3), to_rotation(q1), h1), (c2, to_rotation(q2), h2)
    has_collisions, distance = drake_pair((a, b))
    assume(abs(distance) > 1e-6)  # Drake and the reference may disagree exactly at touching
    assert has_collisions == (distance < 0)
    assert obb_overlap(*a, *b) == has_collisions
    assert obb_overlap(*b, *a) == has_collisions


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    half_extents, st.integers(0, 2), st.sampled_from([-1, 1]), st.sampled_from([-1, 1]),
    st.floats(0.003, 0.05), st.floats(-1.5, 1.5), st.floats(-0.01, 0.01), quaternion,
)  # fmt: skip
def test_reference_crossing_edges_agree_with_drake(drake_pair, a, k, sj, sl, s, phi, gap, q):
    """Edge-edge contacts, which only a cross-product axis separates, at a random world pose."""
    assume(abs(gap) > 1e-5)
    a = np.array(a)
    R_HS, p_HS, b = crossing_edges(a, k, sj, sl, s, 0.05, phi, gap)
    R_WH = to_rotation(q)
    first, second = (np.zeros(3), R_WH, a), (R_WH @ p_HS, R_WH @ R_HS, b)
    has_collisions, distance = drake_pair((first, second))
    assert has_collisions == (gap < 0)
    if gap > 0:
        assert distance == pytest.approx(gap, abs=1e-7)  # the construction is right
    assert obb_overlap(*first, *second) == (gap < 0)


def test_reference_touching_counts():
    R = rot_axis([0.0, 0.0, 1.0], 0.7)
    h = np.array([0.03, 0.02, 0.01])
    for gap, expected in [(0.0, True), (-1e-9, True), (1e-9, False)]:
        c = R @ [2 * h[0] + gap, 0.0, 0.0]  # face to face along the first box's x axis
        assert obb_overlap(np.zeros(3), R, h, c, R, h) == expected


def swept_gap_lp(c1, R1, h1, w, c2, R2, h2) -> float:
    """The least L-infinity distance between box 2 and box 1 swept by s w, s in [-1, 1], from a
    linear program in Drake's MathematicalProgram (an independent route: no separating axes): 0
    where they meet."""
    from pydrake.solvers import MathematicalProgram, Solve

    prog = MathematicalProgram()
    a, b = prog.NewContinuousVariables(3, "a"), prog.NewContinuousVariables(3, "b")
    s, e = prog.NewContinuousVariables(1, "s"), prog.NewContinuousVariables(1, "e")
    prog.AddBoundingBoxConstraint(-h1, h1, a)
    prog.AddBoundingBoxConstraint(-h2, h2, b)
    prog.AddBoundingBoxConstraint(-1.0, 1.0, s)
    prog.AddBoundingBoxConstraint(0.0, np.inf, e)
    # The points c1 + R1 a + s w and c2 + R2 b, each coordinate within e of the other.
    A = np.hstack([R1, -R2, np.asarray(w)[:, None]])
    x = np.concatenate([a, b, s])
    ones = np.ones((3, 1))
    prog.AddLinearConstraint(np.hstack([A, -ones]), np.full(3, -np.inf), c2 - c1, np.concatenate([x, e]))
    prog.AddLinearConstraint(np.hstack([A, ones]), c2 - c1, np.full(3, np.inf), np.concatenate([x, e]))
    prog.AddLinearCost([1.0], 0.0, e)
    result = Solve(prog)
    assert result.is_success()
    return float(result.GetSolution(e)[0])


@settings(max_examples=200, deadline=None)
@given(quaternion, half_extents, quaternion, half_extents, quaternion, st.floats(0.0, 0.15),
       quaternion, st.floats(0.2, 1.2))
def test_swept_reference_agrees_with_a_linear_program(q1, h1, q2, h2, q_sweep, sweep, direction, fraction):
    """A box swept along any direction against a box: the reference's 21 axes against the linear
    program's answer, wherever that is clearly overlapping or clearly apart."""
    pytest.importorskip("pydrake")
    from teleop_drake.assist.collision.reference import _obb_overlap

    h1, h2 = np.array(h1), np.array(h2)
    w = to_rotation(q_sweep)[:, 0] * sweep
    c2 = to_rotation(direction)[:, 0] * fraction * (np.linalg.norm(h1) + np.linalg.norm(h2) + sweep)
    R1, R2 = to_rotation(q1), to_rotation(q2)
    gap = swept_gap_lp(np.zeros(3), R1, h1, w, c2, R2, h2)
    assume(gap < 1e-9 or gap > 1e-6)  # the LP is good to ~1e-9
    assert bool(_obb_overlap(np.zeros(3), R1, h1, c2, R2, h2, w1=w)) == (gap < 1e-9)


# --- (b) the Warp filter against the reference ----------------------------------------------------


def test_random_poses(cpu_filter):
    rng = np.random.default_rng(7)
    m = 12
    scene = boxes(rng.uniform(-0.15, 0.15, (m, 3)), rotations(rng, m), rng.uniform(0.005, 0.05, (m, 3)))
    n = 4000
    candidates = CandidatePoses(rotations(rng, n), rng.uniform(-0.25, 0.25, (n, 3)))
    cpu_filter.set_scene(scene)
    for hand in (HAND, panda_hand_boxes(0.01, margin=0.002), CORRIDOR):
        lo, _ = check_filter(cpu_filter.collides(candidates, hand), candidates, hand, scene)
        assert 0.1 < lo.mean() < 0.9  # both outcomes well represented


def test_two_column_rotations(cpu_filter):
    """The CUDA path's layout (each candidate's x and y columns, z rebuilt in the kernel), run on
    "cpu": against the reference, and equal to the full matrices but where float32 rounding
    decides."""
    rng = np.random.default_rng(5)
    m = 12
    scene = boxes(rng.uniform(-0.15, 0.15, (m, 3)), rotations(rng, m), rng.uniform(0.005, 0.05, (m, 3)))
    n = 3000
    candidates = CandidatePoses(rotations(rng, n), rng.uniform(-0.25, 0.25, (n, 3)))
    two = WarpCollisionFilter("cpu")
    two._inputs = _Inputs(two._device, rotation_columns=2)
    sweep = SweptBoxes(HAND.centers, HAND.rotations, HAND.half_extents, HAND.ids,
                       sweep=np.array([0.03, 0.0, -0.05]))
    for f in (cpu_filter, two):
        f.set_scene(scene)
    for hand in (HAND, CORRIDOR, sweep):
        colliding = two.collides(candidates, hand)
        lo, hi = check_filter(colliding, candidates, hand, scene)
        assert 0.1 < lo.mean() < 0.9
        assert np.array_equal(colliding[lo == hi], cpu_filter.collides(candidates, hand)[lo == hi])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(quaternion, st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3), st.integers(0, 2**31 - 1))
def test_two_column_rotations_property(cpu_filter, q, p, seed):
    """Any pose, any small random scene: the two-column layout answers within the reference's
    float32 bracket."""
    rng = np.random.default_rng(seed)
    m = 6
    scene = boxes(rng.uniform(-0.1, 0.1, (m, 3)), rotations(rng, m), rng.uniform(0.005, 0.05, (m, 3)))
    candidates = CandidatePoses(to_rotation(q)[None], np.array([p]))
    two = WarpCollisionFilter("cpu")
    two._inputs = _Inputs(two._device, rotation_columns=2)
    two.set_scene(scene)
    for hand in (HAND, CORRIDOR):
        check_filter(two.collides(candidates, hand), candidates, hand, scene)


def test_swept_hand_random_poses(cpu_filter):
    """A hand swept along random directions (and along -z, where stretching the boxes, CORRIDOR,
    is the same volume): `collides` and `collides_pattern` against the reference, and the swept
    hand collides wherever the hand does at either end of its move."""
    rng = np.random.default_rng(11)
    m = 12
    scene = boxes(rng.uniform(-0.15, 0.15, (m, 3)), rotations(rng, m), rng.uniform(0.005, 0.05, (m, 3)))
    n = 3000
    candidates = CandidatePoses(rotations(rng, n), rng.uniform(-0.25, 0.25, (n, 3)))
    pattern = make_pattern(PatternConfig(yaw_count=5, depths=[0.0, 0.01]))
    anchors = list(zip(rotations(rng, 3), [[0.2, 0.0, 0.0], [0.0, -0.2, 0.05], [-0.15, 0.15, -0.17]]))
    cpu_filter.set_scene(scene)
    pattern_results = []
    for sweep in [*(rng.normal(size=(3, 3)) * 0.06), [0.0, 0.0, -0.15]]:
        hand = SweptBoxes(HAND.centers, HAND.rotations, HAND.half_extents, HAND.ids, sweep=np.array(sweep))
        colliding = cpu_filter.collides(candidates, hand)
        lo, hi = check_filter(colliding, candidates, hand, scene)
        assert 0.1 < lo.mean() < 0.9
        moved = candidates.positions + candidates.rotations @ hand.sweep
        far_end = CandidatePoses(candidates.rotations, moved)
        for ends in (candidates, far_end):
            assert not np.any(candidates_collide_reference(ends, HAND, scene) & ~colliding)
        for R_WA, p_WA in anchors:
            on_pattern = CandidatePoses(*apply_pattern(R_WA, np.array(p_WA), pattern))
            fast = cpu_filter.collides_pattern(R_WA, np.array(p_WA), pattern, hand)
            pattern_results.append(check_filter(fast, on_pattern, hand, scene)[0])
    assert 0.1 < np.concatenate(pattern_results).mean() < 0.9
    along_z = candidates_collide_reference(candidates, hand, scene)
    np.testing.assert_array_equal(along_z, candidates_collide_reference(candidates, CORRIDOR, scene))


def crossing_edges(a, k, sj, sl, s, length, phi, gap):
    """A box S whose edge crosses the edge of box H (half extents a, at the origin, axis aligned)
    that runs along axis k at the corner (sj a_j, sl a_l), at distance `gap` (< 0: overlapping)
    along the corner's outward diagonal n, the only separating axis (a cross product). S (half
    extents (length, s, s)) has that edge extreme along -n; phi turns it about n (0: the edges are
    perpendicular, +-pi/2: parallel). Returns (R_HS, p_HS, half extents of S)."""
    j, l_ = (k + 1) % 3, (k + 2) % 3
    ek, ej, el = np.eye(3)[k], np.eye(3)[j], np.eye(3)[l_]
    n = (sj * ej + sl * el) / np.sqrt(2)
    d = (sj * ej - sl * el) / np.sqrt(2)
    axes = np.column_stack([d, (n + ek) / np.sqrt(2), (n - ek) / np.sqrt(2)])
    axes[:, 0] *= np.sign(np.linalg.det(axes))  # right-handed
    corner = sj * a[j] * ej + sl * a[l_] * el
    return rot_axis(n, phi) @ axes, corner + (gap + s * np.sqrt(2)) * n, np.array([length, s, s])


def adversarial_cases(rng):
    """Poses X_HS of one scene box S against one hand box H with the known answer: True (touching,
    overlapping or contained), False (apart by 1e-4 m) or None (apart by under 2 x the tolerance,
    so either answer is allowed). Yields (hand box index, R_HS, p_HS, half extents of S, answer)."""
    for _ in range(4):
        h = int(rng.integers(3))
        a = HAND.half_extents[h]
        b = rng.uniform(0.004, 0.04, 3)
        for k in range(3):
            j, l_ = (k + 1) % 3, (k + 2) % 3
            ek, ej, el = np.eye(3)[k], np.eye(3)[j], np.eye(3)[l_]
            sj, sl = rng.choice([-1, 1], 2)
            # Face to face along hand axis k, S turned about that axis (angle 0: parallel edges).
            for sign in (-1, 1):
                for angle in (0.0, np.pi / 2, rng.uniform(0, np.pi)):
                    lateral = rng.uniform(-0.5, 0.5, 3) * np.minimum(a, b)  # the faces overlap
                    for gap, answer in [(0.0, True), (-1e-4, True), (1e-4, False), (5e-6, None)]:
                        p = lateral.copy()
                        p[k] = sign * (a[k] + b[k] + gap)
                        yield h, rot_axis(ek, angle), p, b, answer
            for gap, answer in [(0.0, True), (-1e-5, True), (1e-4, False), (1e-5, None)]:
                phi = rng.choice([0.0, rng.uniform(-1.5, 1.5)])
                yield h, *crossing_edges(a, k, sj, sl, rng.uniform(0.005, 0.03), 0.02, phi, gap), answer
            # Edge to edge, parallel (same orientation, diagonal offset): degenerate cross axes.
            for gap, answer in [(0.0, True), (1e-4, False), (5e-6, None)]:
                p = sj * (a[j] + b[j] + gap) * ej + sl * (a[l_] + b[l_] + gap) * el
                yield h, np.eye(3), p, b, answer
        # Containment both ways: a small box inside the hand box, the hand box inside a big one.
        small = 0.2 * np.min(a)
        yield h, rotations(rng, 1)[0], rng.uniform(-0.5, 0.5, 3) * (a - 2 * small), [small] * 3, True
        yield h, rotations(rng, 1)[0], rng.uniform(-0.01, 0.01, 3), [np.linalg.norm(a) + 0.02] * 3, True


def test_adversarial(cpu_filter):
    """Each case: a one-box scene at a random world pose and the candidate X_WG = X_WS X_SH X_HG,
    tested with that hand box alone (so the other hand boxes cannot change the answer), through
    both `collides` and `collides_pattern` (a one-candidate pattern around a random anchor)."""
    rng = np.random.default_rng(3)
    count = 0
    for h, R_HS, p_HS, b, answer in adversarial_cases(rng):
        R_WS, p_WS = rotations(rng, 1)[0], rng.uniform(-0.3, 0.3, 3)
        R_WH = R_WS @ R_HS.T
        p_WH = p_WS - R_WH @ p_HS
        R_WG = R_WH @ HAND.rotations[h].T
        p_WG = p_WH - R_WG @ HAND.centers[h]
        scene, hand = boxes(p_WS, R_WS, b), HAND.select([h])
        candidate = CandidatePoses(R_WG[None], p_WG[None])
        exact = candidates_collide_reference(candidate, hand, scene)[0]
        if answer is not None:
            assert exact == answer
        R_WA, p_WA = rotations(rng, 1)[0], p_WG + rng.uniform(-0.01, 0.01, 3)
        pattern = CandidatePattern((R_WA.T @ R_WG)[None], np.zeros(1, np.int32), ((p_WG - p_WA) @ R_WA)[None])
        cpu_filter.set_scene(scene)
        general = cpu_filter.collides(candidate, hand)
        fast = cpu_filter.collides_pattern(R_WA, p_WA, pattern, hand)
        for result in (general, fast):
            check_filter(result, candidate, hand, scene)
            if answer is not None:
                assert result[0] == answer
        count += 1
    assert count > 300


# --- (c) the pattern fast path ----------------------------------------------------------------


@pytest.mark.parametrize(
    "block, yaw, hand",
    [(0, 0.0, HAND)] + [pytest.param(*case, marks=pytest.mark.slow)  # 3-5 s each: near more blocks
                        for case in [(3, 0.4, CORRIDOR), (10, -1.2, HAND), (20, 2.0, CORRIDOR)]],
)
def test_pattern_matches_collides(cpu_filter, real_scene, block, yaw, hand):
    blocks, scene = real_scene
    R_WA, p_WA = top_anchor(blocks[block], yaw)
    pattern = make_pattern()
    assert len(pattern) == 7125
    candidates = CandidatePoses(*apply_pattern(R_WA, p_WA, pattern))
    cpu_filter.set_scene(scene)
    fast, near = cpu_filter.collides_pattern(R_WA, p_WA, pattern, hand, ignore_ids=[block],
                                             return_near_count=True)
    assert 0 < near < len(scene)
    general, general_near = cpu_filter.collides(candidates, hand, ignore_ids=[block], return_near_count=True)
    assert 0 < general_near < len(scene)
    lo, hi = check_filter(fast, candidates, hand, scene, ignore_ids=[block])
    check_filter(general, candidates, hand, scene, ignore_ids=[block])
    assert np.array_equal(fast[lo == hi], general[lo == hi])  # they differ only at float32 rounding
    assert lo.any() and not hi.all()


def test_pattern_any_config_and_order(cpu_filter, real_scene):
    """Other pattern sizes, and candidates not grouped by rotation."""
    blocks, scene = real_scene
    config = PatternConfig(yaw_count=6, tilt_cones_deg=[5.0, 15.0], tilt_azimuths=3, depths=[0.0, 0.01])
    base = make_pattern(config)
    order = np.random.default_rng(1).permutation(len(base))
    pattern = CandidatePattern(base.rotations, base.rotation_index[order], base.positions[order])
    R_WA, p_WA = top_anchor(blocks[5], 0.9)
    candidates = CandidatePoses(*apply_pattern(R_WA, p_WA, pattern))
    cpu_filter.set_scene(scene)
    fast = cpu_filter.collides_pattern(R_WA, p_WA, pattern, CORRIDOR)
    lo, hi = check_filter(fast, candidates, CORRIDOR, scene)
    assert np.array_equal(fast[lo == hi], cpu_filter.collides(candidates, CORRIDOR)[lo == hi])


# --- (d) the approach corridor and (e) ignored ids ----------------------------------------------


def test_corridor_and_ignore_ids(cpu_filter):
    """A block 0.2 m behind the grasp (above a block's top, gripper pointing down) is outside the
    hand but inside its corridor swept back by 0.15 m."""
    unit = 0.032
    scene = boxes(
        [[0.5, 0.0, unit / 2], [0.5, 0.0, unit + 0.2], [0.4, 0.0, -0.025]],
        np.repeat(np.eye(3)[None], 3, axis=0),
        [[unit / 2] * 3, [unit] * 3, [0.65, 0.7, 0.025]],
        ids=[0, 1, -1],
    )
    R_WA, p_WA = rot_axis([0, 0, 1], 0.3) @ np.diag([1.0, -1, -1]), np.array([0.5, 0.0, unit])
    pattern = make_pattern()
    candidates = CandidatePoses(*apply_pattern(R_WA, p_WA, pattern))
    cpu_filter.set_scene(scene)
    for hand, expected in [(HAND, False), (CORRIDOR, True)]:
        assert np.all(candidates_collide_reference(candidates, hand, scene) == expected)
        assert np.all(cpu_filter.collides(candidates, hand) == expected)
        assert np.all(cpu_filter.collides_pattern(R_WA, p_WA, pattern, hand) == expected)
    assert not cpu_filter.collides_pattern(R_WA, p_WA, pattern, CORRIDOR, ignore_ids=[1]).any()
    assert not cpu_filter.collides(candidates, CORRIDOR, ignore_ids=[1]).any()
    assert not candidates_collide_reference(candidates, CORRIDOR, scene, ignore_ids=[1]).any()
    # Pushed 5 cm down, the hand reaches into block 0 and the table, unless both are ignored.
    deep = CandidatePoses(candidates.rotations, candidates.positions - [0.0, 0.0, unit + 0.02])
    assert cpu_filter.collides(deep, HAND).all()
    assert not cpu_filter.collides(deep, HAND, ignore_ids=[-1, 0]).any()


def test_ignore_ids_equals_removing(cpu_filter, real_scene):
    blocks, scene = real_scene
    R_WA, p_WA = top_anchor(blocks[3], 0.4)
    pattern = make_pattern()
    cpu_filter.set_scene(scene)
    full = cpu_filter.collides_pattern(R_WA, p_WA, pattern, CORRIDOR)
    ignore = [3, 11, -1]
    ignored = cpu_filter.collides_pattern(R_WA, p_WA, pattern, CORRIDOR, ignore_ids=ignore)
    assert ignored.sum() < full.sum()
    cpu_filter.set_scene(scene.select(~np.isin(scene.ids, ignore)))
    assert np.array_equal(ignored, cpu_filter.collides_pattern(R_WA, p_WA, pattern, CORRIDOR))


# --- devices ------------------------------------------------------------------------------------


def test_default_device():
    wp.init()
    expected = "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    assert WarpCollisionFilter().device == expected


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="no CUDA device")
def test_cpu_and_cuda_agree(cpu_filter, real_scene):
    cuda_filter = WarpCollisionFilter("cuda")
    blocks, scene = real_scene
    rng = np.random.default_rng(11)
    n = 20000
    candidates = CandidatePoses(rotations(rng, n), rng.uniform([0.3, -0.35, 0.0], [0.75, 0.35, 0.2], (n, 3)))
    pattern = make_pattern()
    for f in (cpu_filter, cuda_filter):
        f.set_scene(scene)
    for hand in (HAND, CORRIDOR):
        cpu, cuda = cpu_filter.collides(candidates, hand), cuda_filter.collides(candidates, hand)
        lo, hi = sandwich(candidates, hand, scene)
        assert np.array_equal(cpu[lo == hi], cuda[lo == hi])
        check_filter(cuda, candidates, hand, scene)
        assert lo.any() and not hi.all()
        for block in (0, 3, 10):
            R_WA, p_WA = top_anchor(blocks[block], 0.3 * block)
            cpu = cpu_filter.collides_pattern(R_WA, p_WA, pattern, hand, [block])
            cuda = cuda_filter.collides_pattern(R_WA, p_WA, pattern, hand, [block])
            # Identical but where float32 rounding decides (the devices may contract differently).
            pattern_candidates = CandidatePoses(*apply_pattern(R_WA, p_WA, pattern))
            lo, hi = check_filter(cuda, pattern_candidates, hand, scene, [block])
            assert np.array_equal(cpu[lo == hi], cuda[lo == hi])
