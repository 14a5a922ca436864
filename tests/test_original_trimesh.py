"""The original (triangle mesh) filter against a simple numpy box check, and its known flaw."""

import numpy as np
import pytest

from teleop_drake.assist.collision.hand import panda_hand_boxes
from teleop_drake.assist.collision.original_trimesh import TrimeshCollisionFilter, box_triangles
from teleop_drake.assist.collision.types import Boxes, CandidatePoses

EPS = 1e-3  # cases closer than this to touching (or to containment) are not "clear"
R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper approaching straight down


def boxes(centers, halves, rotations=None) -> Boxes:
    centers, halves = np.atleast_2d(centers).astype(float), np.atleast_2d(halves).astype(float)
    rotations = np.repeat(np.eye(3)[None], len(centers), 0) if rotations is None else rotations
    return Boxes(centers, rotations, halves, np.arange(len(centers)))


def world_boxes(R_WC, p_WC, hand: Boxes):
    """The hand boxes at each candidate pose: centres (n, k, 3), rotations (n, k, 3, 3)."""
    centers = np.einsum("nij,kj->nki", R_WC, hand.centers) + p_WC[:, None]
    return centers, np.einsum("nij,kjl->nkil", R_WC, hand.rotations)


def separation(cA, RA, hA, cB, RB, hB):
    """Separating-axis gap of box pairs (broadcast over leading axes): > 0 apart, < 0 overlapping."""
    A, B = RA.swapaxes(-1, -2), RB.swapaxes(-1, -2)  # rows: the boxes' axes
    cross = np.cross(A[..., :, None, :], B[..., None, :, :]).reshape(*A.shape[:-2], 9, 3)
    axes = np.concatenate([A, B, cross], axis=-2)
    norm = np.linalg.norm(axes, axis=-1, keepdims=True)
    axes = np.where(norm > 1e-6, axes / np.maximum(norm, 1e-12), 0.0)
    radius = lambda R, h: np.abs(axes @ R) @ h[..., :, None]  # noqa: E731
    gap = np.abs(axes @ (cB - cA)[..., :, None]) - radius(RA, hA) - radius(RB, hB)
    gap = np.where(norm > 1e-6, gap, -np.inf)
    return gap[..., 0].max(axis=-1)


def outside(cA, RA, hA, cB, RB, hB):
    """How far the farthest corner of box A lies outside box B (< 0: A is inside B)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    corners = cA[..., None, :] + (signs * hA[..., None, :]) @ RA.swapaxes(-1, -2)
    local = np.abs((corners - cB[..., None, :]) @ RB) - hB[..., None, :]
    return local.max(axis=(-1, -2))


def numpy_surfaces_meet(R_WC, p_WC, hand: Boxes, scene: Boxes):
    """(expected, clear): do the hand's and the scene's box surfaces cross, and is that clear-cut?"""
    hc, hR = world_boxes(R_WC, p_WC, hand)
    # Every (candidate, hand box, scene box) pair: arrays (n, k, m, ...).
    cA, RA, hA = hc[:, :, None], hR[:, :, None], hand.half_extents[None, :, None]
    cB, RB, hB = scene.centers[None, None], scene.rotations[None, None], scene.half_extents[None, None]
    shape = (len(p_WC), len(hand), len(scene))
    cA, cB, hA, hB = (np.broadcast_to(x, shape + (3,)) for x in (cA, cB, hA, hB))
    RA, RB = (np.broadcast_to(x, shape + (3, 3)) for x in (RA, RB))
    gap = separation(cA, RA, hA, cB, RB, hB)
    a_in_b, b_in_a = outside(cA, RA, hA, cB, RB, hB), outside(cB, RB, hB, cA, RA, hA)
    meet = (gap < 0) & (a_in_b > 0) & (b_in_a > 0)
    clear = (np.abs(gap) > EPS) & ((gap > 0) | ((np.abs(a_in_b) > EPS) & (np.abs(b_in_a) > EPS)))
    return meet.any(axis=(1, 2)), clear.all(axis=(1, 2))


@pytest.fixture(scope="module")
def trimesh_filter():
    return TrimeshCollisionFilter("cpu")


def test_box_triangles_cover_the_surface_and_face_outward():
    center, R = np.array([0.1, 0.2, 0.3]), np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    tris = box_triangles(center, R, [0.01, 0.02, 0.03])
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert np.all(np.einsum("ij,ij->i", normals, tris.mean(axis=1) - center) > 0)
    assert np.isclose(0.5 * np.linalg.norm(normals, axis=1).sum(), 2 * (2 + 3 + 6) * 4e-4)


def test_clear_cases_match_numpy(trimesh_filter):
    hand = panda_hand_boxes(0.04)
    block, table = [0.5, 0.0, 0.016], [0.4, 0.0, -0.025]
    scene = boxes([block, table], [[0.016] * 3, [0.65, 0.7, 0.025]])
    trimesh_filter.set_scene(scene)
    # Far above everything: free. Fingers around the block from above: free. Palm through the block's
    # top face (fingers into the table): collides. Shifted sideways, a finger cuts the block: collides.
    p = np.array([[0.5, 0.0, 1.0], [0.5, 0.0, 0.04], [0.5, 0.0, -0.015], [0.5, 0.04, 0.02]])
    R = np.repeat(R_DOWN[None], len(p), 0)
    got = trimesh_filter.collides(CandidatePoses(R, p), hand)
    expected, clear = numpy_surfaces_meet(R, p, hand, scene)
    assert clear.all()
    assert list(got) == list(expected) == [False, False, True, True]


def test_random_poses_agree_with_numpy_where_clear(trimesh_filter):
    rng = np.random.default_rng(1)
    scene = boxes([[0.5, 0.0, 0.016], [0.55, 0.06, 0.032], [0.45, -0.05, 0.016]],
                  [[0.016] * 3, [0.016, 0.032, 0.032], [0.064, 0.016, 0.016]],
                  np.linalg.qr(rng.normal(size=(3, 3, 3)))[0])
    trimesh_filter.set_scene(scene)
    n = 3000
    R = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    p = rng.uniform([0.35, -0.15, -0.05], [0.65, 0.2, 0.2], size=(n, 3))
    hand = panda_hand_boxes(rng.uniform(0.0, 0.04))
    got = trimesh_filter.collides(CandidatePoses(R, p), hand)
    expected, clear = numpy_surfaces_meet(R, p, hand, scene)
    assert clear.mean() > 0.9 and 0.1 < expected[clear].mean() < 0.9
    np.testing.assert_array_equal(got[clear], expected[clear])
    # Moving the scene refits the mesh in place; the answers follow.
    moved = Boxes(scene.centers + [0.0, 0.0, 0.3], scene.rotations, scene.half_extents, scene.ids)
    trimesh_filter.set_scene(moved)
    expected, clear = numpy_surfaces_meet(R, p, hand, moved)
    np.testing.assert_array_equal(trimesh_filter.collides(CandidatePoses(R, p), hand)[clear], expected[clear])


def test_misses_containment_the_known_flaw(trimesh_filter):
    """A hand wholly inside a big block has no crossing triangles: reported free, though it collides."""
    hand = panda_hand_boxes(0.04)
    scene = boxes([[0.5, 0.0, 0.25]], [[0.25, 0.25, 0.25]])
    trimesh_filter.set_scene(scene)
    R, p = R_DOWN[None], np.array([[0.5, 0.0, 0.25]])
    hc, hR = world_boxes(R, p, hand)
    assert np.all(outside(hc[0], hR[0], hand.half_extents, scene.centers, scene.rotations,
                          scene.half_extents) < -EPS)  # each hand box is inside the block
    assert not trimesh_filter.collides(CandidatePoses(R, p), hand)[0]
    # The same for a small block inside the palm box.
    palm = hand.select([0])
    trimesh_filter.set_scene(boxes(p[0] + R_DOWN @ palm.centers[0], [[0.01] * 3]))
    assert not trimesh_filter.collides(CandidatePoses(R, p), hand)[0]




def test_an_edge_within_a_millimetre_of_a_face_counts_as_contact(trimesh_filter):
    """Warp's Moeller test zeroes plane distances below 1e-6 in units of twice the triangle's area
    (m^3): for a centimetre hand triangle a scene vertex within about a millimetre of its plane lies
    "on" it. So a block's edge 0.5 mm below a fingertip is a collision: a conservative error near
    contact, which the original filter had too. (A block stood on an edge under a finger, the whole
    set-up turned by a generic rotation Q so that the triangles' bounding boxes overlap.)"""
    hand = panda_hand_boxes(0.04)
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    R_edge_up = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    Q = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    Q *= np.linalg.det(Q)
    ridge = 0.016 * np.sqrt(2)  # the top edge's height above the block's centre; it lies at z = 0
    scene = boxes([Q @ [0.0, -hand.centers[1, 1], -ridge]], [[0.016] * 3], (Q @ R_edge_up)[None])
    trimesh_filter.set_scene(scene)
    finger_tip = hand.centers[1, 2] + hand.half_extents[1, 2]  # z_G of the fingertips
    R = (Q @ R_DOWN)[None]
    for gap, expected in [(0.0005, True), (0.003, False)]:
        p = np.array([Q @ [0.0, 0.0, finger_tip + gap]])
        assert not numpy_surfaces_meet(R, p, hand, scene)[0][0]  # apart by `gap`
        assert trimesh_filter.collides(CandidatePoses(R, p), hand)[0] == expected, gap
