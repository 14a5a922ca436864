"""Reachability: frankik's frames against Drake, IK accuracy and limits, unreachable targets, the
arm-scene and self-collision model (conservative, broad phase loses nothing) and the standoff."""

import pickle
from functools import cache

import frankik
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleop_drake.assist.collision.types import Boxes
from teleop_drake.assist.reach import (
    SCENE_LINKS,
    X_GF,
    ReachabilityChecker,
    _in_frames,
    _spheres_hit_boxes,
    segment_distances,
)
from teleop_drake.robot.model import example_robot_data_share

TABLE = Boxes(np.array([[0.4, 0.0, -0.025]]), np.eye(3)[None], np.array([[0.65, 0.7, 0.025]]),
              np.array([-1]))


@cache
def checker() -> ReachabilityChecker:
    return ReachabilityChecker()


@cache
def drake_arm():
    from teleop_drake.robot.panda import make_arm_plant

    plant = make_arm_plant()
    return plant, plant.CreateDefaultContext()


def drake_pose(q, frame: str = "panda_hand_tcp") -> np.ndarray:
    plant, context = drake_arm()
    plant.SetPositions(context, q)
    return plant.CalcRelativeTransform(context, plant.world_frame(),
                                       plant.GetFrameByName(frame)).GetAsMatrix4()


def down(yaw: float) -> np.ndarray:
    """Gripper pointing down (z_G = -z_W), rotated by yaw about the vertical."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def with_boxes(*boxes) -> Boxes:
    """TABLE plus axis-aligned boxes (centre, half extents, id)."""
    return Boxes(np.vstack([TABLE.centers, [b[0] for b in boxes]]),
                 np.repeat(np.eye(3)[None], len(boxes) + 1, axis=0),
                 np.vstack([TABLE.half_extents, [b[1] for b in boxes]]),
                 np.array([-1, *[b[2] for b in boxes]]))


def assert_reproduces(q, R_WG, p_WG):
    X = drake_pose(q)
    assert np.linalg.norm(X[:3, 3] - p_WG) < 1e-3
    angle = np.arccos(np.clip((np.trace(X[:3, :3].T @ R_WG) - 1) / 2, -1, 1))
    assert np.rad2deg(angle) < 1.0
    ch = checker()
    assert np.all(q >= ch.lower) and np.all(q <= ch.upper)


def random_q(rng, n):
    ch = checker()
    return rng.uniform(ch.lower, ch.upper, size=(n, 7))


# ---- frames ---------------------------------------------------------------------------------------


def test_frankik_frames_match_drake():
    """fk gives G itself; ik takes the flange X_WF = X_WG X_GF, and solves it back to q."""
    rng = np.random.default_rng(0)
    for q in random_q(rng, 50):
        X_WG = drake_pose(q)
        assert np.abs(frankik.fk(q) - X_WG).max() < 1e-9
        assert np.abs(X_WG @ X_GF - drake_pose(q, "panda_link8")).max() < 1e-9
        if q[3] < -0.6 and abs(q[1]) > 0.05:  # frankik's covered branch, away from the singularity
            solutions = frankik.ik_full(X_WG @ X_GF, q, q[6])
            assert np.nanmin(np.abs(solutions - q).max(axis=1)) < 1e-6  # frankik: ~1e-8 rad


def test_limits():
    """frankik's Panda limits are the URDF's, its solutions keep them; ours keep the shrunk ones."""
    ch = checker()
    m = ch.model
    assert np.allclose(frankik.q_min_panda, m.lower) and np.allclose(frankik.q_max_panda, m.upper)
    assert np.allclose(ch.lower, m.lower + np.deg2rad(2)) and np.allclose(ch.upper, m.upper - np.deg2rad(2))
    rng = np.random.default_rng(5)
    for q in random_q(rng, 30):
        X_WG = frankik.fk(q)
        raw = np.reshape(frankik.ik_sample_q7(X_WG @ X_GF, q, False, 60, 330, True), (-1, 7))
        assert np.all(raw >= m.lower - 1e-9) and np.all(raw <= m.upper + 1e-9)
        Q = ch.solutions(X_WG[:3, :3], X_WG[:3, 3], q)
        assert np.all(Q >= ch.lower) and np.all(Q <= ch.upper)


def test_numpy_fk_matches_drake():
    names = [f"panda_link{i}" for i in range(8)] + ["panda_hand", "panda_hand_tcp"]
    rng = np.random.default_rng(1)
    Q = random_q(rng, 20)
    frames = checker().model.link_frames(Q)
    for q, F in zip(Q, frames):
        for k, name in enumerate(names):
            assert np.abs(F[k] - drake_pose(q, name)).max() < 1e-9


# ---- IK -------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(x=st.floats(0.35, 0.7), y=st.floats(-0.3, 0.3), z=st.floats(0.02, 0.3),
       yaw=st.floats(-np.pi, np.pi))
def test_table_poses_from_above_are_solved_accurately(x, y, z, yaw):
    ch = checker()
    R, p = down(yaw), np.array([x, y, z])
    q = ch.solve(R, p, ch.q_nominal)
    assert q is not None
    assert_reproduces(q, R, p)
    found = ch.check(R, p, TABLE, ch.q_nominal, standoff=0.1)
    assert found.q is not None
    assert_reproduces(found.q, R, p)
    assert_reproduces(found.q_standoff, R, p + [0, 0, 0.1])


@settings(max_examples=60, deadline=None)
@given(u=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7))
def test_the_seed_itself_is_the_nearest_solution(u):
    """solve(FK(q), seed=q) returns q wherever frankik covers q (elbow q4 < -0.47, away from the
    shoulder singularity q2 = 0)."""
    ch = checker()
    q = ch.lower + np.array(u) * (ch.upper - ch.lower)
    if q[3] > -0.5 or abs(q[1]) < 0.01:
        return
    X = drake_pose(q)
    assert np.abs(ch.solve(X[:3, :3], X[:3, 3], q) - q).max() < 1e-6


@pytest.mark.parametrize("p", [(1.0, 0.0, 0.02),  # the far edge of the table
                               (0.0, 0.0, 0.05),  # under the robot
                               (-0.15, 0.0, 0.02), (-0.2, 0.0, 0.05)])  # behind the base, low
def test_unreachable_targets(p):
    ch = checker()
    for yaw in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        assert ch.reachable(down(yaw), np.array(p), TABLE, ch.q_nominal) is None


def test_far_and_under_are_kinematically_out_of_reach():
    ch = checker()
    assert ch.solve(down(0.0), np.array([1.0, 0.0, 0.02])) is None
    assert ch.solve(down(0.0), np.array([0.0, 0.0, 0.05])) is None
    # Behind the base the IK finds the arm folded back; only the self-collision check rejects it.
    assert ch.solve(down(0.0), np.array([-0.15, 0.0, 0.02])) is not None


# ---- collision ------------------------------------------------------------------------------------


def test_a_tall_box_between_base_and_target_blocks_the_arm():
    ch = checker()
    R, p = down(0.3), np.array([0.6, 0.0, 0.05])
    pillar = with_boxes(([0.45, 0.0, 0.3], [0.05, 0.05, 0.3], 7))  # 10 x 10 x 60 cm
    q_free = ch.reachable(R, p, TABLE, ch.q_nominal)
    assert q_free is not None
    assert ch.collisions(q_free[None], pillar)[0]
    # The pillar is 10 cm from G's vertical line, clear of link7's capsule (7 cm): the upper arm and
    # forearm hit it, whatever the elbow's position.
    assert ch.reachable(R, p, pillar, ch.q_nominal) is None
    # Ignored boxes are the hand's business only; held ones are not checked at all.
    assert ch.reachable(R, p, pillar, ch.q_nominal, ignore_ids=(7,)) is None
    assert ch.reachable(R, p, pillar, ch.q_nominal, held_ids=(7,)) is not None


def test_the_search_goes_past_the_nearest_solution():
    """A box around the elbow of the nearest solution: another solution (the elbow turned about the
    shoulder-wrist axis) is found, collision-free and accurate."""
    ch = checker()
    R, p = down(0.3), np.array([0.6, 0.0, 0.05])
    nearest = ch.solutions(R, p, ch.q_nominal)[0]
    elbow = ch.model.link_frames(nearest)[0, 4, :3, 3]
    box = with_boxes((elbow, [0.03, 0.03, 0.03], 5))
    assert ch.collisions(nearest[None], box)[0]
    q = ch.reachable(R, p, box, ch.q_nominal)
    assert q is not None and not ch.collisions(q[None], box)[0]
    assert_reproduces(q, R, p)


def test_standoff_must_be_reachable_and_free():
    ch = checker()
    R, p = down(0.0), np.array([0.75, 0.0, 0.1])
    found = ch.check(R, p, TABLE, ch.q_nominal, standoff=0.1)  # from above
    assert found.q is not None and found.ik_calls == 2
    assert_reproduces(found.q_standoff, R, p + [0, 0, 0.1])
    assert ch.check(R, p, TABLE, ch.q_nominal).ik_calls == 1  # no standoff: the pose alone
    # Approaching toward -x: the standoff lies 10 cm further out, beyond reach.
    found = ch.check(R, p, TABLE, ch.q_nominal, standoff=0.1, approach_W=[-1.0, 0, 0])
    assert found.q is None and found.q_standoff is None and found.ik_calls == 2
    assert ch.reachable(R, p, TABLE, ch.q_nominal, standoff=0.1, approach_W=[-1.0, 0, 0]) is None
    # Approaching along +y, with a box where the standoff's wrist would be but clear of the pose.
    R, p = down(0.0), np.array([0.5, 0.0, 0.1])
    wall = with_boxes(([0.5, -0.2, 0.15], [0.05, 0.05, 0.15], 3))
    assert ch.reachable(R, p, wall, ch.q_nominal) is not None
    assert ch.reachable(R, p, wall, ch.q_nominal, standoff=0.1, approach_W=[0, 1.0, 0]) is None


def test_checks_change_nothing_on_the_checker():
    """One checker serves every context of a diagram: what a check finds is returned, not kept."""
    ch = ReachabilityChecker()
    before = pickle.dumps(vars(ch))
    R, p = down(0.0), np.array([0.75, 0.0, 0.1])
    assert ch.check(R, p, TABLE, ch.q_nominal, standoff=0.1).q is not None
    assert ch.check(R, p, TABLE, ch.q_nominal, standoff=0.1, approach_W=[-1.0, 0, 0]).q is None
    assert ch.solve(R, p) is not None
    assert pickle.dumps(vars(ch)) == before


def test_the_hand_capsule_is_checked_only_on_request():
    """A box 3-5 cm behind G, inside the hand's capsule but short of link7's (6 cm behind G)."""
    R, p = down(0.0), np.array([0.5, 0.1, 0.1])
    box = with_boxes((p + [0, 0, 0.04], [0.02, 0.02, 0.01], 4))
    assert checker().reachable(R, p, box) is not None
    with_hand = ReachabilityChecker(check_hand=True)
    assert with_hand.reachable(R, p, box) is None
    assert with_hand.reachable(R, p, box, ignore_ids=(4,)) is not None
    assert with_hand.reachable(R, p, box, held_ids=(4,)) is not None


def stl_vertices(name: str) -> np.ndarray:
    data = (example_robot_data_share() / f"robots/panda_description/meshes/collision/{name}.stl").read_bytes()
    n = int.from_bytes(data[80:84], "little")
    facets = np.frombuffer(data[84:84 + 50 * n], dtype=np.dtype(
        [("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]))
    return np.unique(facets["v"].reshape(-1, 3).astype(float), axis=0)


def test_link_meshes_lie_inside_the_checked_capsules():
    """Conservative: the collision meshes of links 2..7 are inside the union of those links'
    capsules, by at least 5 mm, at random configurations."""
    m = checker().model
    checked = np.isin(m.cap_links, SCENE_LINKS)
    meshes = {i: stl_vertices(f"link{i}") for i in SCENE_LINKS}
    rng = np.random.default_rng(2)
    for q in random_q(rng, 20):
        frames = m.link_frames(q)
        a = _in_frames(frames, m.cap_links, m.cap_a)[0, checked]
        b = _in_frames(frames, m.cap_links, m.cap_b)[0, checked]
        for i, V in meshes.items():
            W = V @ frames[0, i, :3, :3].T + frames[0, i, :3, 3]
            depth = m.cap_r[checked] - segment_distances(W[:, None], W[:, None], a, b)
            assert depth.max(axis=1).min() > 0.005


def test_spheres_cover_each_capsule_within_the_tolerance():
    m = checker().model
    rng = np.random.default_rng(3)
    for j in range(len(m.cap_links)):
        a, b, r = m.cap_a[j], m.cap_b[j], m.cap_r[j]
        c, rs = m.sphere_centers[m.sphere_capsule == j], m.sphere_radii[m.sphere_capsule == j]
        assert rs.max() <= r + 0.002 + 1e-12
        # Points inside the capsule (on its axis plus up to r sideways) lie in some sphere.
        t = rng.uniform(0, 1, (500, 1))
        v = rng.normal(size=(500, 3))
        points = a + t * (b - a) + r * rng.uniform(0, 1, (500, 1)) ** (1 / 3) * v / np.linalg.norm(
            v, axis=1, keepdims=True)
        assert (np.linalg.norm(points[:, None] - c, axis=2) <= rs).any(axis=1).all()


def test_segment_distances_against_dense_sampling():
    rng = np.random.default_rng(4)
    a1, b1, a2, b2 = rng.normal(size=(4, 200, 3))
    b1[:20] = a1[:20]  # zero-length segments (spheres) too
    b2[10:30] = a2[10:30]
    b2[40:60] = a2[40:60] + 2 * (b1[40:60] - a1[40:60])  # parallel ones
    # Points along the first segment, each one's exact distance to the second: d is their minimum
    # to within half a step (the distance is 1-Lipschitz along the segment).
    t = np.linspace(0, 1, 2001)[:, None, None]
    points = a1 + t * (b1 - a1)  # (2001, 200, 3)
    d2 = b2 - a2
    u = np.clip(np.sum((points - a2) * d2, -1) / np.maximum(np.sum(d2 * d2, -1), 1e-12), 0, 1)
    sampled = np.linalg.norm(points - a2 - u[..., None] * d2, axis=-1).min(axis=0)
    d = segment_distances(a1, b1, a2, b2)
    step = np.linalg.norm(b1 - a1, axis=1) / 2000
    assert np.all(d <= sampled + 1e-12) and np.all(sampled - d <= step / 2 + 1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_broad_phase_loses_no_collision(seed):
    """`collisions` against all spheres against all boxes (no broad phase), random boxes near the
    arm at random configurations."""
    ch = checker()
    m = ch.model
    rng = np.random.default_rng(seed)
    Q = random_q(rng, 16)
    n = 12
    rotations = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    rotations[:, :, 2] *= np.linalg.det(rotations)[:, None]  # proper rotations
    scene = Boxes(rng.uniform([-0.6, -0.6, 0.0], [0.8, 0.6, 0.9], (n, 3)), rotations,
                  rng.uniform(0.01, 0.15, (n, 3)), np.arange(n))
    frames = m.link_frames(Q)
    spheres = np.flatnonzero(np.isin(m.cap_links[m.sphere_capsule], SCENE_LINKS))
    centers = _in_frames(frames, m.cap_links[m.sphere_capsule[spheres]], m.sphere_centers[spheres])
    K, S = centers.shape[:2]
    k, s, i = (x.ravel() for x in np.meshgrid(np.arange(K), np.arange(S), np.arange(n), indexing="ij"))
    touching = _spheres_hit_boxes(centers[k, s], m.sphere_radii[spheres][s], scene.rotations[i],
                                  scene.centers[i], scene.half_extents[i]).reshape(K, -1).any(axis=1)
    empty = Boxes(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, dtype=int))
    expected = touching | ch.collisions(Q, empty)
    assert np.array_equal(ch.collisions(Q, scene), expected)
    # Holding every box leaves only self-collision; ignoring them changes nothing (no hand).
    assert np.array_equal(ch.collisions(Q, scene, held_ids=tuple(range(n))), ch.collisions(Q, empty))
    assert np.array_equal(ch.collisions(Q, scene, ignore_ids=tuple(range(n))), expected)


def test_self_collision_of_the_folded_arm():
    """The start posture is free; the wrist folded into the base is not."""
    ch = checker()
    empty = Boxes(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, dtype=int))
    assert not ch.collisions(ch.q_nominal[None], empty)[0]
    X = drake_pose(ch.q_nominal)
    assert ch.reachable(X[:3, :3], X[:3, 3], TABLE, ch.q_nominal) is not None
    q = ch.solve(down(0.0), np.array([-0.15, 0.0, 0.02]))
    assert ch.collisions(q[None], empty)[0]
