"""The fused selection of the GPU path (`WarpCollisionFilter.select_pattern`, the planner's
`fused_selection`): the same best candidate, free count and snap pose as the selection from the
verdicts, on Warp's cpu device (and cuda where present). Needs no Drake: the scene is
bench/scene_config1.npz."""

from pathlib import Path

import numpy as np
import pytest
import warp as wp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleop_drake.assist.candidates import PatternConfig, make_pattern
from teleop_drake.assist.collision.hand import SweptBoxes, panda_hand_boxes, swept_back
from teleop_drake.assist.collision.types import Boxes, SnapSet
from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
from teleop_drake.assist.grasp import R_BG_SNAP, GraspPlanner, grasp_anchor, snap_grasp, snap_grasps
from teleop_drake.assist.pointing import cast_ray

HAND = panda_hand_boxes(0.04)
CORRIDOR = swept_back(HAND, 0.1)
SWEPT = SweptBoxes(HAND.centers, HAND.rotations, HAND.half_extents, HAND.ids,
                   sweep=np.array([0.03, -0.05, -0.08]))
R_DOWN = np.diag([1.0, -1.0, -1.0])
SMALL = make_pattern(PatternConfig(yaw_count=5, ring_radii=[0.006], depths=[-0.004, 0.0, 0.004]))


@pytest.fixture(scope="module")
def scene():
    data = np.load(Path(__file__).resolve().parent.parent / "bench" / "scene_config1.npz")
    return Boxes(data["centers"], data["rotations"], data["half_extents"], data["ids"])


@pytest.fixture(scope="module")
def cpu_filter():
    return WarpCollisionFilter("cpu")


def top(scene, k):
    return scene.centers[k] + [0.0, 0.0, (np.abs(scene.rotations[k]) @ scene.half_extents[k])[2]]


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def from_verdicts(f, R_WA, p_WA, pattern, order, hand, ignore):
    colliding, near = f.collides_pattern(R_WA, p_WA, pattern, hand, ignore, return_near_count=True)
    free = order[~colliding[order]]
    return (int(free[0]) if len(free) else None), int(np.count_nonzero(~colliding)), near


@pytest.mark.parametrize("hand", [HAND, CORRIDOR, SWEPT], ids=["hand", "corridor", "swept"])
def test_select_pattern_is_the_first_free_in_order(cpu_filter, scene, hand):
    """Over blocks, yaws and orders (the planner's and a shuffled one), the fused pick equals the
    first free candidate of `collides_pattern`'s verdicts, with the same counts."""
    pattern = make_pattern()
    rng = np.random.default_rng(3)
    cpu_filter.set_scene(scene)
    outcomes = set()
    for block in (0, 3, 10, 20):
        for yaw in (0.0, 0.7):
            for ignore, dz in (([block], 0.0), ([], 0.0), ([], -0.02)):  # the last: inside the block
                order = rng.permutation(len(pattern))
                R_WA, p_WA = rot_z(yaw) @ R_DOWN, top(scene, block) + [0.004, -0.003, dz]
                chosen = cpu_filter.select_pattern(R_WA, p_WA, pattern, order, hand, ignore)
                expected = from_verdicts(cpu_filter, R_WA, p_WA, pattern, order, hand, ignore)
                assert (chosen.best, chosen.n_free, chosen.n_near) == expected
                assert chosen.snap is None
                outcomes.add(chosen.best is None)
    assert outcomes == {True, False}  # some anchors had free candidates, some none


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 33), st.floats(-np.pi, np.pi), st.floats(-0.02, 0.02), st.floats(-0.02, 0.02),
       st.floats(-0.01, 0.03), st.integers(0, 2**31 - 1))
def test_select_pattern_property(cpu_filter, scene, block, yaw, dx, dy, dz, seed):
    """Any anchor near any block, any order: the fused pick is the verdicts' pick."""
    order = np.random.default_rng(seed).permutation(len(SMALL))
    R_WA, p_WA = rot_z(yaw) @ R_DOWN, top(scene, block) + [dx, dy, dz]
    cpu_filter.set_scene(scene)
    chosen = cpu_filter.select_pattern(R_WA, p_WA, SMALL, order, CORRIDOR, [block])
    assert (chosen.best, chosen.n_free, chosen.n_near) == from_verdicts(cpu_filter, R_WA, p_WA, SMALL, order,
                                                                        CORRIDOR, [block])


def test_snap_grasp_is_one_of_snap_grasps(scene):
    every = snap_grasps(5, scene, 0.015)
    for k in range(len(R_BG_SNAP)):
        R, p = snap_grasp(5, scene, 0.015, k)
        np.testing.assert_array_equal(R, every.rotations[k])
        np.testing.assert_allclose(p, every.positions[k], atol=1e-15)


def pointing_cases(scene):
    """Gripper poses 20 cm above each block, pointing down (snaps), some offset and turned."""
    rng = np.random.default_rng(0)
    for k in range(len(scene) - 1):
        for dy in (-0.01, 0.0, 0.004):
            yield R_DOWN, top(scene, k) + [0.002, dy, 0.2]
        yield rot_z(rng.uniform(-1, 1)) @ R_DOWN, top(scene, k) + [*rng.normal(0, 0.01, 2), 0.2]


def same_suggestion(a, b):
    if (a.kind, a.snapped, a.target_id) != (b.kind, b.snapped, b.target_id):
        return False
    if a.diagnostics.n_free != b.diagnostics.n_free:  # (n_near: the device path has no host broad phase)
        return False
    if a.R_WG is None or b.R_WG is None:
        return a.R_WG is None and b.R_WG is None
    # The device's float64 ray and anchor may round differently from numpy's.
    return np.allclose(a.R_WG, b.R_WG, rtol=0, atol=1e-12) and np.allclose(a.p_WG, b.p_WG, rtol=0, atol=1e-12)


def test_planner_fused_equals_verdicts(cpu_filter, scene):
    """The whole update, fused and from the verdicts, offers the same on every pose: grasps,
    snaps and nothing all occur."""
    verdicts, fused = GraspPlanner(cpu_filter), GraspPlanner(cpu_filter, fused_selection=True)
    assert not verdicts.fused_selection and fused.fused_selection  # cpu: verdicts by default
    kinds = set()
    for R, p in pointing_cases(scene):
        a, b = verdicts.suggest(R, p, scene), fused.suggest(R, p, scene)
        assert same_suggestion(a, b), (p, a, b)
        kinds.add((a.valid, a.snapped))
    assert kinds == {(True, True), (True, False), (False, False)}


def test_bad_order_and_filter_refused(cpu_filter, scene):
    cpu_filter.set_scene(scene)
    with pytest.raises(ValueError, match="permutation"):
        cpu_filter.select_pattern(R_DOWN, top(scene, 0), SMALL, np.arange(3), HAND)

    class VerdictsOnly:
        def collides_pattern(self, *args, **kwargs):
            raise AssertionError("not called")

    with pytest.raises(ValueError, match="point_and_select"):
        GraspPlanner(VerdictsOnly(), fused_selection=True)
    assert not GraspPlanner(VerdictsOnly()).fused_selection


def test_snap_set_of_select_pattern(cpu_filter, scene):
    """With a snap set, the pick is the nearest free snap pose within the distance, as the planner's
    host check finds it."""
    planner = GraspPlanner(cpu_filter)
    c = planner.config
    cpu_filter.set_scene(scene)
    found = 0
    for block in range(0, 30, 3):
        R_WA, p_WA = R_DOWN, top(scene, block) - [0.0, 0.0, c.grasp_depth]
        snaps = SnapSet(R_BG_SNAP, c.grasp_depth, c.beta, c.snap_distance)
        chosen = cpu_filter.select_pattern(R_WA, p_WA, planner.pattern, planner.order,
                                           planner.hand_with_corridor, [], snaps, block)
        reference = (R_WA, p_WA) if chosen.best is None else planner._candidate_pose(R_WA, p_WA, chosen.best)
        expected = planner._snap(block, scene, [], reference)
        if expected is None:
            assert chosen.snap is None
        else:
            found += 1
            R, p = snap_grasp(block, scene, c.grasp_depth, chosen.snap)
            np.testing.assert_array_equal(R, expected[0])
            np.testing.assert_array_equal(p, expected[1])
    assert found > 0


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="no CUDA device")
def test_cuda_fused_equals_cpu_verdicts(cpu_filter, scene):
    """The GPU path (fused by default there) offers what the CPU path offers, pose for pose."""
    cuda = GraspPlanner(WarpCollisionFilter("cuda"))
    assert cuda.fused_selection
    verdicts = GraspPlanner(cpu_filter)
    for R, p in pointing_cases(scene):
        assert same_suggestion(verdicts.suggest(R, p, scene), cuda.suggest(R, p, scene))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.tuples(st.floats(0.2, 0.8), st.floats(-0.4, 0.4), st.floats(0.005, 0.4)),
       st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       st.booleans())
def test_device_ray_and_anchor_are_cast_ray_and_grasp_anchor(cpu_filter, scene, p, q, ignore):
    """point_and_select's ray and anchor against pointing.cast_ray and grasp.grasp_anchor, from
    any gripper pose over the table (blocks, the table, misses, origins inside a block)."""
    q = np.array(q)
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.0, 1.0, 0.0, 0.0])  # pointing down
    w, x, y, z = q / np.linalg.norm(q)
    R_WG = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    p_WG = np.array(p)
    ignore_ids = [0, 3] if ignore else []
    planner = GraspPlanner(cpu_filter)
    c = planner.config
    cpu_filter.set_scene(scene)
    pointed = cpu_filter.point_and_select(R_WG, p_WG, c.grasp_depth, c.max_ray_distance, planner.pattern,
                                          planner.order, planner.hand_with_corridor, ignore_ids)
    hit = cast_ray(p_WG, R_WG[:, 2], scene, ignore_ids, c.max_ray_distance)
    assert (pointed is None) == (hit is None)
    if hit is None:
        return
    (t, p_WT, n_W, box), R_WA, p_WA, _ = pointed
    assert box == hit.box
    np.testing.assert_allclose([t, *p_WT, *n_W], [hit.distance, *hit.p_WT, *hit.n_W], rtol=0, atol=1e-12)
    R_expected, p_expected = grasp_anchor(hit, R_WG, c.grasp_depth)
    np.testing.assert_allclose(R_WA, R_expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_WA, p_expected, rtol=0, atol=1e-12)
