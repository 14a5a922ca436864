"""The collision filter's specification: numpy float64, single thread, exact oriented-box tests.

Two closed oriented boxes are disjoint iff one of 15 axes separates their projections (separating
axis theorem): the 3 face normals of each box and the 9 cross products of an edge of one with an
edge of the other. Unlike the paper's triangle-triangle test this also reports full containment.

A swept box, the volume a box passes through on a straight move (the Minkowski sum of the box and
a segment w), is a convex polytope with one more edge direction, w: against a box, 6 more axes
(w x each edge of either box) complete the test, and its projection on an axis L is the box's
widened by |w . L| / 2 about the midpoint of the move. So an approach along any direction is
checked exactly, not only along a box axis (where stretching the box, `hand.swept_back`, is exact).
"""

from __future__ import annotations

import numpy as np

from teleop_drake.assist.collision.hand import sweep_of
from teleop_drake.assist.collision.types import Boxes, CandidatePoses

# Closed boxes: a pair counts as overlapping unless some axis shows a gap wider than this.
TOUCH_GAP = 1e-12
# Cross products of (nearly) parallel edges are skipped: for exactly parallel edges the face axes
# already cover every separating direction, and skipping an axis can only turn "separated" into
# "overlap". For edges within 1e-9 rad of parallel the answer is exact to ~1e-9 x the box size.
PARALLEL_SIN = 1e-9


def _obb_overlap(c1, R1, h1, c2, R2, h2, gap: float = TOUCH_GAP, w1=None) -> np.ndarray:
    """Vectorised SAT over any broadcastable leading dimensions. R's columns are the box axes
    (in the common frame), h the half extents. With `w1`, box 1 is swept: it occupies every
    translation of itself by s w1, s in [-1, 1] (so c1 is the middle of the move). Returns a bool
    array of the leading shape."""
    R1, R2 = np.broadcast_arrays(R1, R2)
    axes1, axes2 = np.swapaxes(R1, -1, -2), np.swapaxes(R2, -1, -2)  # rows = box axes
    cross = np.cross(axes1[..., :, None, :], axes2[..., None, :, :]).reshape(*R1.shape[:-2], 9, 3)
    L = [axes1, axes2, cross]
    if w1 is not None:
        w1 = np.broadcast_to(np.asarray(w1, dtype=float), (*R1.shape[:-2], 3))[..., None, :]
        L += [np.cross(axes1, w1), np.cross(w1, axes2)]  # the swept box's faces and edges along w1
    L = np.concatenate(L, axis=-2)  # (..., 15 or 21, 3) candidate axes
    norm = np.linalg.norm(L, axis=-1)
    # Unit box axes: |L| is the sine between the edges; for the sweep's axes, |w1| times it.
    scale = 1.0 if w1 is None else np.concatenate(
        [np.ones(norm.shape[:-1] + (15,)), np.repeat(np.linalg.norm(w1, axis=-1), 6, axis=-1)], axis=-1)
    valid = norm > PARALLEL_SIN * scale
    L = L / np.where(valid, norm, 1.0)[..., None]
    # Half length of a box's projection on L: sum_k h_k |axis_k . L| (L @ R = the dots).
    r1 = (np.abs(L @ R1) @ np.asarray(h1)[..., None])[..., 0]
    if w1 is not None:
        r1 = r1 + np.abs(L @ np.swapaxes(w1, -1, -2))[..., 0]
    r2 = (np.abs(L @ R2) @ np.asarray(h2)[..., None])[..., 0]
    distance = np.abs(L @ (np.asarray(c2) - np.asarray(c1))[..., None])[..., 0]
    separated = valid & (distance > r1 + r2 + gap)
    return ~separated.any(axis=-1)


def obb_overlap(c1, R1, h1, c2, R2, h2) -> bool:
    """Whether two closed oriented boxes intersect (touching counts, within 1e-12 m).

    c: centre (3,), R: rotation (3, 3) whose columns are the box axes, h: half extents (3,), both
    boxes expressed in the same frame."""
    return bool(_obb_overlap(c1, R1, h1, c2, R2, h2))


def obbs_within(c1, R1, h1, c2, R2, h2, gap: float) -> np.ndarray:
    """Which boxes of a batch (c2, R2, h2 with a leading dimension) come within `gap` of box 1: the
    SAT test with every projection widened by `gap` (conservative by up to ~gap along edges)."""
    return _obb_overlap(c1, R1, h1, c2, R2, h2, gap)


def hand_in_world(candidates: CandidatePoses, hand: Boxes) -> tuple[np.ndarray, np.ndarray]:
    """World centres (n, H, 3) and rotations (n, H, 3, 3) of the hand boxes at every candidate."""
    R_WC, p_WC = candidates.rotations, candidates.positions
    centers = p_WC[:, None, :] + np.einsum("nij,hj->nhi", R_WC, hand.centers)
    rotations = np.einsum("nij,hjk->nhik", R_WC, hand.rotations)
    return centers, rotations


def candidates_collide_reference(
    candidates: CandidatePoses, hand: Boxes, scene: Boxes, ignore_ids=(), chunk: int = 2048
) -> np.ndarray:
    """(n,) bool: True where the hand (boxes in the gripper frame) at candidate pose X_WC
    intersects a scene box whose id is not in `ignore_ids`. A `SweptBoxes` hand is checked over
    its whole sweep (a straight approach to or from X_WC). Each (candidate, hand box, scene box) triple whose
    circumscribed spheres meet gets the exact test (spheres apart: boxes apart); `chunk`
    candidates at a time bound the memory."""
    scene = scene.select(~np.isin(scene.ids, list(ignore_ids)))
    n = len(candidates)
    out = np.zeros(n, dtype=bool)
    if len(scene) == 0 or len(hand) == 0:
        return out
    sweep_C = sweep_of(hand)
    w_C = np.zeros(3) if sweep_C is None else 0.5 * np.asarray(sweep_C, dtype=float)  # half the move
    moved = Boxes(hand.centers + w_C, hand.rotations, hand.half_extents, hand.ids)  # mid-move
    centers, rotations = hand_in_world(candidates, moved)
    w_W = candidates.rotations @ w_C  # (n, 3)
    reach = (np.linalg.norm(hand.half_extents, axis=1)[:, None] + np.linalg.norm(w_C)
             + np.linalg.norm(scene.half_extents, axis=1))
    for start in range(0, n, chunk):
        c = centers[start : start + chunk]
        distance = np.linalg.norm(c[:, :, None] - scene.centers[None, None], axis=-1)  # (chunk, H, m)
        i, h, s = np.nonzero(distance <= reach + 1e-9)
        hit = _obb_overlap(
            c[i, h], rotations[start + i, h], hand.half_extents[h],
            scene.centers[s], scene.rotations[s], scene.half_extents[s],
            w1=None if sweep_C is None else w_W[start + i],
        )  # fmt: skip
        out[start + i[hit]] = True
    return out


