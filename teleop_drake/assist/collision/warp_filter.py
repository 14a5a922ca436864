"""Collision filter of grasp candidates in Warp: exact oriented-box tests (separating axes) of the
hand's boxes against the scene's boxes, float32, the same kernels on device "cpu" and "cuda".

Tolerance: every hand box is grown by `tolerance` (default 1e-5 m) on every side before testing.
Float32 rounding (~1e-7 m for coordinates within about a metre of the origin) stays far below it,
so a candidate reported free is free for the exact boxes, and a candidate reported colliding is
colliding or less than sqrt(3) x tolerance (a grown corner) from touching. Near-parallel edge pairs
(sin < 1e-6) skip their cross-product axis: that can only add collisions, within ~1e-6 x box size.

A `SweptBoxes` hand is swept (hand.py): each hand box then stands for the volume it passes through
on the straight move, the exact swept box of `reference.py` (6 more axes, each box's projection
widened by the move's); with no sweep those axes vanish (zero cross products) and are skipped.

Warp's CPU backend runs a launch on one thread, so the design keeps per-candidate work minimal:
- broad phase on the host (CPU backend only): only scene boxes whose bounding sphere meets a
  sphere holding the hand at every candidate (one per hand box around the anchor for a pattern,
  one around all candidates otherwise) reach the kernels. Ignored ids are always dropped there. In
  `collides` each candidate then tests a sphere around its whole hand, then one per hand box,
  before the exact test;
- `collides_pattern`: the candidates X_WC = X_WA X_AC share few rotations. For each (rotation, hand
  box, scene box) a small kernel computes the 15 axes and their projection radii once; the centre
  offset along an axis is then affine in p_AC, so the per-candidate test is one dot product and a
  compare per axis. Over the box bounding the rotation's p_AC values, a sphere test or an axis that
  separates all of them drops the pair, an axis that separates none is dropped, and only the pairs
  left are listed for the rotation's candidates.
On CUDA a small call is bound by host overhead, not by the GPU (an empty launch + sync is ~10 us):
- no positional broad phase on the host: its numpy work costs more than the kernels' own sphere
  tests, which run in parallel, save;
- a call's inputs (anchor, hand, near scene boxes, counters, poses) go in one device buffer with a
  pinned host twin, moved by one or two copies; the only synchronisation is the final read-back;
- the copies, launches and read-back of a pattern call, or of up to GRAPH_MAX_N poses, are
  captured once per set of sizes into a CUDA graph and replayed: one graph launch instead of ~5
  driver calls of 15-30 us of Python each (poses are padded to a power of two so that few
  graphs serve every count; the padding's results are never read);
- otherwise launches are recorded once (`wp.launch(record_cmd=True)`) and replayed with new
  scalars, and large pose arrays are cast to float32 by a thread pool, chunk by chunk, each
  chunk's copy starting as soon as it is cast; device arrays are reused and only grow. A pose's
  rotation travels as two columns (36 bytes a pose, not 48; see vec6);
- the grasp update's whole pipeline can stay on the device: `select_pattern` fuses the pattern
  test with the selection (an atomic minimum over the free candidates' ranks, an atomic count)
  and the snap check, and `point_and_select` also casts the pointing ray and places the anchor
  (one thread, float64). One graph launch and one read-back of a few numbers per update, where
  the verdicts' path reads back n bytes, selects in numpy and makes a second round trip for the
  snap poses.
"""

from __future__ import annotations

import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import warp as wp

from teleop_drake.assist.candidates import CandidatePattern
from teleop_drake.assist.collision.hand import sweep_of
from teleop_drake.assist.collision.types import Boxes, CandidatePoses, PatternSelection, SnapSet

TOLERANCE = 1e-5
PARALLEL_SIN2 = wp.constant(1e-12)  # |a x b|^2 below this: parallel edges (float32 noise is ~1e-14)
# 15 box-box axes, 6 more for a swept hand box. Two loops of constant length, the second run only
# for a swept hand: Warp unrolls constant loops of up to 16 iterations, one of 21 it would not.
NUM_BOX_AXES = wp.constant(15)
NUM_AXES = wp.constant(21)
CAST_CHUNK = 1 << 16  # poses per chunk of the threaded float64 -> float32 cast
# On CUDA a candidate's rotation travels as its x and y columns (row by row: R00 R01 R10 R11 R20
# R21) and the kernels rebuild z = x × y: 36 bytes a pose instead of 48, since at 10^6 poses the
# upload is the cost. On "cpu" (no upload) the full matrix, which the kernel reads faster.
vec6 = wp.types.vector(length=6, dtype=wp.float32)
GRAPH_MAX_N = 1 << 14  # `collides` on CUDA replays a graph up to this many poses (see above)


@wp.struct
class Box:
    c: wp.vec3  # centre
    Rt: wp.mat33  # rows = the box's axes
    e: wp.vec3  # half extents
    r: float  # bounding-sphere radius |e|


BOX_FLOATS = 16  # Box is 16 packed float32 (host views rely on it)
assert wp.types.type_size_in_bytes(Box) == 4 * BOX_FLOATS


def pack_boxes(centers, rotations, half_extents) -> np.ndarray:
    """(m, 16) float32 rows laid out as `Box`."""
    m = len(centers)
    packed = np.empty((m, BOX_FLOATS), dtype=np.float32)
    packed[:, 0:3] = centers
    packed[:, 3:12] = np.swapaxes(rotations, 1, 2).reshape(m, 9)
    packed[:, 12:15] = half_extents
    packed[:, 15] = np.linalg.norm(half_extents, axis=1)
    return packed


@wp.func
def sat_axis(j: int, At: wp.mat33, Bt: wp.mat33, w: wp.vec3) -> wp.vec3:
    """Axis j of the 21 SAT axes; At and Bt hold the two boxes' axes as rows, w is box A's half
    sweep (zero: not swept, and axes 15-20 vanish)."""
    if j < 3:
        return At[j]
    if j < 6:
        return Bt[j - 3]
    if j < 15:
        return wp.cross(At[(j - 6) // 3], Bt[(j - 6) % 3])
    if j < 18:
        return wp.cross(At[j - 15], w)
    return wp.cross(w, Bt[j - 18])


@wp.func
def axis_is_valid(j: int, L: wp.vec3, w: wp.vec3) -> bool:
    """Face axes always; an edge pair's cross product unless the edges are parallel (for the
    sweep's, relative to |w|)."""
    if j < 6:
        return True
    if j < 15:
        return wp.dot(L, L) >= PARALLEL_SIN2
    return wp.dot(L, L) >= PARALLEL_SIN2 * wp.dot(w, w) and wp.dot(w, w) > 0.0


@wp.func
def projected_radius(L: wp.vec3, At: wp.mat33, ea: wp.vec3, w: wp.vec3, Bt: wp.mat33, eb: wp.vec3) -> float:
    """Sum of both boxes' projected half lengths on L (any length: the test is homogeneous in L),
    box A's widened by its half sweep w."""
    return wp.dot(ea, wp.abs(At * L)) + wp.abs(wp.dot(w, L)) + wp.dot(eb, wp.abs(Bt * L))


@wp.func
def boxes_overlap(At: wp.mat33, ea: wp.vec3, Bt: wp.mat33, eb: wp.vec3, t: wp.vec3) -> bool:
    """Closed-box SAT; t = centre of B minus centre of A (the hand at rest: no sweep terms)."""
    zero = wp.vec3(0.0)
    for j in range(NUM_BOX_AXES):
        L = sat_axis(j, At, Bt, zero)
        if axis_is_valid(j, L, zero):
            if wp.abs(wp.dot(L, t)) > wp.dot(ea, wp.abs(At * L)) + wp.dot(eb, wp.abs(Bt * L)):
                return False
    return True


@wp.func
def swept_box_overlaps(At: wp.mat33, ea: wp.vec3, w: wp.vec3, Bt: wp.mat33, eb: wp.vec3, t: wp.vec3) -> bool:
    """Closed-box SAT of box A swept by +-w and box B; t = centre of B minus the centre of A's
    move."""
    for j in range(NUM_BOX_AXES):  # two constant loops: see NUM_BOX_AXES
        L = sat_axis(j, At, Bt, w)
        if axis_is_valid(j, L, w):
            if wp.abs(wp.dot(L, t)) > projected_radius(L, At, ea, w, Bt, eb):
                return False
    for j in range(NUM_BOX_AXES, NUM_AXES):
        L = sat_axis(j, At, Bt, w)
        if axis_is_valid(j, L, w):
            if wp.abs(wp.dot(L, t)) > projected_radius(L, At, ea, w, Bt, eb):
                return False
    return True


@wp.func
def candidate_collides(R: wp.mat33, p: wp.vec3, w: wp.vec3, swept: bool, hand: wp.array(dtype=Box),
                       n_hand: int, sphere: wp.vec4, scene: wp.array(dtype=Box), n_near: int) -> bool:
    """Whether the hand at (R, p), swept by +-w when `swept`, hits one of the near scene boxes."""
    c0 = p + R * wp.vec3(sphere[0], sphere[1], sphere[2])
    for q in range(n_near):
        sb = scene[q]
        d = sb.c - c0
        if wp.dot(d, d) <= (sphere[3] + sb.r) * (sphere[3] + sb.r):  # near the whole hand
            for h in range(n_hand):
                hb = hand[h]
                t = sb.c - (p + R * hb.c)
                if wp.dot(t, t) <= (hb.r + sb.r) * (hb.r + sb.r):  # spheres touch: exact test
                    At = hb.Rt * wp.transpose(R)
                    if swept:
                        if swept_box_overlaps(At, hb.e, w, sb.Rt, sb.e, t):
                            return True
                    elif boxes_overlap(At, hb.e, sb.Rt, sb.e, t):
                        return True
    return False


@wp.func
def candidate_rotation(R: wp.mat33) -> wp.mat33:
    return R


@wp.func
def candidate_rotation(v: vec6) -> wp.mat33:  # noqa: F811  (a Warp overload, by argument type)
    """The rotation whose x and y columns `v` holds (see vec6), z = x × y."""
    x = wp.vec3(v[0], v[2], v[4])
    y = wp.vec3(v[1], v[3], v[5])
    z = wp.cross(x, y)
    return wp.mat33(x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2])


@wp.kernel
def _collide_candidates(
    R_WC: wp.array(dtype=Any),  # mat33 or vec6 (see vec6)
    p_WC: wp.array(dtype=wp.vec3),
    hand: wp.array(dtype=Box),
    n_hand: int,
    hand_sphere: wp.array(dtype=wp.vec4),  # [(centre in G, radius)] holding every hand box
    hand_sweep: wp.array(dtype=wp.vec3),  # [half the hand's sweep, in G]: unread (see below)
    scene: wp.array(dtype=Box),
    n_near: int,
    out: wp.array(dtype=wp.uint8),
):
    """The hand at rest. A kernel of its own: compiled together with the swept test, this one ran
    about a third slower on the CPU backend, though it never takes that branch."""
    i = wp.tid()
    hit = candidate_collides(candidate_rotation(R_WC[i]), p_WC[i], wp.vec3(0.0), False, hand, n_hand,
                             hand_sphere[0], scene, n_near)
    out[i] = wp.uint8(1) if hit else wp.uint8(0)


@wp.kernel
def _collide_swept_candidates(
    R_WC: wp.array(dtype=Any),
    p_WC: wp.array(dtype=wp.vec3),
    hand: wp.array(dtype=Box),
    n_hand: int,
    hand_sphere: wp.array(dtype=wp.vec4),
    hand_sweep: wp.array(dtype=wp.vec3),  # [half the hand's sweep, in G]
    scene: wp.array(dtype=Box),
    n_near: int,
    out: wp.array(dtype=wp.uint8),
):
    """A swept hand (the same arguments as `_collide_candidates`)."""
    i = wp.tid()
    R = candidate_rotation(R_WC[i])
    hit = candidate_collides(R, p_WC[i], R * hand_sweep[0], True, hand, n_hand, hand_sphere[0], scene,
                             n_near)
    out[i] = wp.uint8(1) if hit else wp.uint8(0)


for _kernel in (_collide_candidates, _collide_swept_candidates):  # both layouts, built at module load
    for _rotations in (wp.mat33, vec6):
        wp.overload(_kernel, {"R_WC": wp.array(dtype=_rotations)})


@wp.func
def pattern_axis(j: int, At: wp.mat33, ea: wp.vec3, w: wp.vec3, Bt: wp.mat33, eb: wp.vec3, t0: wp.vec3,
                 R_AW: wp.mat33, pc: wp.vec3, pe: wp.vec3, axes: wp.array(dtype=wp.vec4), at: int) -> int:
    """SAT axis j over a group of candidates (see `_prepare_pattern`): -1 where it separates every
    one, 1 where it separates some (written to axes[at] for the per-candidate test), else 0."""
    L = sat_axis(j, At, Bt, w)
    if not axis_is_valid(j, L, w):
        return 0
    r = projected_radius(L, At, ea, w, Bt, eb)
    u = R_AW * L
    o = wp.dot(L, t0)
    # Over the group's box, o - u.p spans [vc - ve, vc + ve].
    vc = o - wp.dot(u, pc)
    ve = wp.dot(wp.abs(u), pe)
    if wp.abs(vc) - ve > r:
        return -1
    if wp.abs(vc) + ve > r:
        axes[at] = wp.vec4(u[0] / r, u[1] / r, u[2] / r, o / r)
        return 1
    return 0


@wp.kernel
def _prepare_pattern(
    anchor_R: wp.array(dtype=wp.mat33),  # [R_WA]
    anchor_p: wp.array(dtype=wp.vec3),  # [p_WA]
    R_AC: wp.array(dtype=wp.mat33),
    group_center: wp.array(dtype=wp.vec3),
    group_half: wp.array(dtype=wp.vec3),
    hand: wp.array(dtype=Box),
    n_hand: int,
    hand_sweep: wp.array(dtype=wp.vec3),
    scene: wp.array(dtype=Box),
    n_near: int,
    counts: wp.array(dtype=wp.int32),
    axes: wp.array(dtype=wp.vec4),
    live_count: wp.array(dtype=wp.int32),
    live_slots: wp.array(dtype=wp.int32),
):
    """One thread per slot (rotation k, hand box h, near scene box). For a candidate with
    translation p = p_AC, along axis L the centres are L.t0 - u.p apart (t0 = offset at p = 0,
    u = R_WA^T L) and the pair is separated there iff |L.t0 - u.p| > r. Writes the axes that may
    separate some candidate of rotation k as (u, L.t0) / r and their count, and lists the slot
    for rotation k unless it is separated for all of rotation k's candidates."""
    slot = wp.tid()
    slots_per_rotation = n_hand * n_near
    k = slot // slots_per_rotation
    hb = hand[(slot // n_near) % n_hand]
    sb = scene[slot % n_near]
    R_WA = anchor_R[0]
    R_WC = R_WA * R_AC[k]
    t0 = (sb.c - anchor_p[0]) - R_WC * hb.c
    pc = group_center[k]  # the box bounding rotation k's translations
    pe = group_half[k]
    # Spheres apart at every translation of the box (|R_WA (p - pc)| <= |pe|): nothing to test.
    tc = t0 - R_WA * pc
    reach = hb.r + sb.r + wp.length(pe)
    if wp.dot(tc, tc) > reach * reach:
        return
    At = hb.Rt * wp.transpose(R_WC)
    w = R_WC * hand_sweep[0]
    R_AW = wp.transpose(R_WA)
    count = wp.int32(0)  # a dynamic loop variable (wp.int32: not a literal that ruff folds)
    for j in range(NUM_BOX_AXES):
        kept = pattern_axis(j, At, hb.e, w, sb.Rt, sb.e, t0, R_AW, pc, pe, axes, slot * NUM_AXES + count)
        if kept < 0:
            return
        count += kept
    if wp.dot(w, w) > 0.0:
        for j in range(NUM_BOX_AXES, NUM_AXES):
            kept = pattern_axis(j, At, hb.e, w, sb.Rt, sb.e, t0, R_AW, pc, pe, axes, slot * NUM_AXES + count)
            if kept < 0:
                return
            count += kept
    counts[slot] = count
    listed = wp.atomic_add(live_count, k, 1)  # the order may vary; the per-candidate OR does not
    live_slots[k * slots_per_rotation + listed] = slot


@wp.func
def pattern_candidate_hits(i: int, rotation_index: wp.array(dtype=wp.int32), p_AC: wp.array(dtype=wp.vec3),
                           counts: wp.array(dtype=wp.int32), axes: wp.array(dtype=wp.vec4),
                           live_count: wp.array(dtype=wp.int32), live_slots: wp.array(dtype=wp.int32),
                           slots_per_rotation: int) -> bool:
    """Whether pattern candidate i collides: a listed pair collides unless one of its remaining
    axes separates it (see `_prepare_pattern`)."""
    p = p_AC[i]
    k = rotation_index[i]
    first = k * slots_per_rotation
    for listed in range(first, first + live_count[k]):
        slot = live_slots[listed]
        hit = wp.int32(1)
        for a in range(counts[slot]):
            w = axes[slot * NUM_AXES + a]
            if wp.abs(w[0] * p[0] + w[1] * p[1] + w[2] * p[2] - w[3]) > 1.0:
                hit = 0
                break
        if hit == 1:
            return True
    return False


@wp.kernel
def _collide_pattern(
    rotation_index: wp.array(dtype=wp.int32),
    p_AC: wp.array(dtype=wp.vec3),
    counts: wp.array(dtype=wp.int32),
    axes: wp.array(dtype=wp.vec4),
    live_count: wp.array(dtype=wp.int32),
    live_slots: wp.array(dtype=wp.int32),
    slots_per_rotation: int,
    out: wp.array(dtype=wp.uint8),
):
    i = wp.tid()
    hit = pattern_candidate_hits(i, rotation_index, p_AC, counts, axes, live_count, live_slots,
                                 slots_per_rotation)
    out[i] = wp.uint8(1) if hit else wp.uint8(0)


@wp.kernel
def _select_pattern(
    rotation_index: wp.array(dtype=wp.int32),
    p_AC: wp.array(dtype=wp.vec3),
    counts: wp.array(dtype=wp.int32),
    axes: wp.array(dtype=wp.vec4),
    live_count: wp.array(dtype=wp.int32),
    live_slots: wp.array(dtype=wp.int32),
    slots_per_rotation: int,
    rank: wp.array(dtype=wp.int32),  # candidate i's place in the preference order
    result: wp.array(dtype=wp.int32),  # [best rank (starts at n), free count (starts at 0), ...]
):
    """The pattern test fused with the selection: a free candidate counts itself and offers its
    rank to an atomic minimum, so the call reads back two integers instead of n verdicts."""
    i = wp.tid()
    if not pattern_candidate_hits(i, rotation_index, p_AC, counts, axes, live_count, live_slots,
                                  slots_per_rotation):
        wp.atomic_min(result, 0, rank[i])
        wp.atomic_add(result, 1, 1)


@wp.kernel
def _snap_distances(
    anchor_R: wp.array(dtype=wp.mat33),
    anchor_p: wp.array(dtype=wp.vec3),
    R_AC: wp.array(dtype=wp.mat33),
    rotation_index: wp.array(dtype=wp.int32),
    p_AC: wp.array(dtype=wp.vec3),
    order: wp.array(dtype=wp.int32),  # rank -> candidate
    result: wp.array(dtype=wp.int32),
    target: wp.array(dtype=Box),  # [the box the snap poses are fixed to, not grown]
    R_BS: wp.array(dtype=wp.mat33),  # snap rotations in the box frame
    depth: float,
    beta: float,
    snap_distance: float,
    hand: wp.array(dtype=Box),
    n_hand: int,
    hand_sphere: wp.array(dtype=wp.vec4),
    hand_sweep: wp.array(dtype=wp.vec3),
    swept: int,
    scene: wp.array(dtype=Box),
    n_near: int,
    distance: wp.array(dtype=float),
):
    """One thread per snap pose s: X_WS = X_WB (R_BS, -z_S (h_a - depth)), as `snap_grasps` builds
    it (h_a: the box's half extent along the approach axis z_S). Writes d(X_WS, X_ref), the
    reference being the best free candidate (or the anchor when none is free), where that is below
    `snap_distance` and the pose is free; +inf otherwise."""
    s = wp.tid()
    R_ref = anchor_R[0]
    p_ref = anchor_p[0]
    best = result[0]
    if best < order.shape[0]:
        i = order[best]
        p_ref = p_ref + R_ref * p_AC[i]
        R_ref = R_ref * R_AC[rotation_index[i]]
    box = target[0]
    R_WB = wp.transpose(box.Rt)
    z_S = wp.vec3(R_BS[s][0, 2], R_BS[s][1, 2], R_BS[s][2, 2])
    R = R_WB * R_BS[s]
    p = box.c - R_WB * (z_S * (wp.dot(wp.abs(z_S), box.e) - depth))
    dp = p - p_ref
    trace = wp.ddot(R, R_ref)
    d = wp.sqrt(wp.dot(dp, dp) + 2.0 * beta * beta * wp.max(0.0, 1.0 - trace / 3.0))
    distance[s] = wp.inf
    if d < snap_distance:
        if not candidate_collides(R, p, R * hand_sweep[0], swept != 0, hand, n_hand, hand_sphere[0], scene,
                                  n_near):
            distance[s] = d


@wp.struct
class RayBox:
    c: wp.vec3d  # centre
    R: wp.mat33d  # columns = the box's axes (as `Boxes.rotations`)
    e: wp.vec3d  # half extents


RAYBOX_DOUBLES = 15
assert wp.types.type_size_in_bytes(RayBox) == 8 * RAYBOX_DOUBLES
RAY_OUT = 20  # [t, p_WT (3), n_W (3), R_WA (9), p_WA (3), unused]


@wp.kernel
def _point_and_anchor(
    ray: wp.array(dtype=wp.float64),  # [R_WG (9, row-major), p_WG (3)]
    boxes: wp.array(dtype=RayBox),
    n_boxes: int,
    max_distance: wp.float64,
    depth: wp.float64,
    scene: wp.array(dtype=Box),  # the same boxes, float32
    anchor_R: wp.array(dtype=wp.mat33),
    anchor_p: wp.array(dtype=wp.vec3),
    target: wp.array(dtype=Box),
    result: wp.array(dtype=wp.int32),  # result[3]: the box hit, or -1
    out: wp.array(dtype=wp.float64),
):
    """One thread, float64: `pointing.cast_ray` from the gripper along its z axis (the slab method,
    the first face entered, lower index on ties; boxes holding the origin skipped), then
    `grasp.grasp_anchor` on the face hit (`frames.nearest_frame_with_z`), the anchor written for
    the pattern kernels in float32 and read back in float64 with the hit."""
    R_WG = wp.mat33d(ray[0], ray[1], ray[2], ray[3], ray[4], ray[5], ray[6], ray[7], ray[8])
    o = wp.vec3d(ray[9], ray[10], ray[11])
    d = wp.normalize(wp.vec3d(R_WG[0, 2], R_WG[1, 2], R_WG[2, 2]))
    zero = wp.float64(0.0)
    big = wp.float64(1.0e300)
    best = int(-1)
    best_t = big
    for q in range(n_boxes):
        b = boxes[q]
        Rt = wp.transpose(b.R)
        o_B = Rt * (o - b.c)
        d_B = Rt * d
        t_near = -big
        t_far = big
        for a in range(3):
            tn = -big
            tf = big
            if wp.abs(d_B[a]) < wp.float64(1.0e-12):
                if wp.abs(o_B[a]) > b.e[a]:
                    tn = big
                    tf = -big
            else:
                inv = wp.float64(1.0) / d_B[a]  # as cast_ray rounds it
                t1 = (-b.e[a] - o_B[a]) * inv
                t2 = (b.e[a] - o_B[a]) * inv
                tn = wp.min(t1, t2)
                tf = wp.max(t1, t2)
            t_near = wp.max(t_near, tn)
            t_far = wp.min(t_far, tf)
        if t_near <= t_far and t_near >= zero and t_near <= max_distance and t_near < best_t:
            best_t = t_near
            best = q
    result[3] = best
    if best < 0:
        return
    b = boxes[best]
    Rt = wp.transpose(b.R)
    o_B = Rt * (o - b.c)
    d_B = Rt * d
    axis = int(0)  # the axis of the largest slab entry (the first on ties)
    entry = -big
    for a in range(3):
        tn = -big
        if wp.abs(d_B[a]) < wp.float64(1.0e-12):
            if wp.abs(o_B[a]) > b.e[a]:
                tn = big
        else:
            inv = wp.float64(1.0) / d_B[a]
            tn = wp.min((-b.e[a] - o_B[a]) * inv, (b.e[a] - o_B[a]) * inv)
        if tn > entry:
            entry = tn
            axis = a
    n_B = wp.vec3d(zero, zero, zero)
    n_B[axis] = -wp.sign(d_B[axis])
    n_W = b.R * n_B
    p_WT = o + best_t * d
    # The anchor: z = -n, the rotation about it nearest the gripper (see nearest_frame_with_z).
    z = wp.normalize(-n_W)
    helper = wp.vec3d(zero, wp.float64(1.0), zero)
    if wp.abs(z[0]) < wp.float64(0.9):
        helper = wp.vec3d(wp.float64(1.0), zero, zero)
    e1 = wp.normalize(helper - wp.dot(helper, z) * z)
    e2 = wp.cross(z, e1)
    rx = wp.vec3d(R_WG[0, 0], R_WG[1, 0], R_WG[2, 0])
    ry = wp.vec3d(R_WG[0, 1], R_WG[1, 1], R_WG[2, 1])
    angle = wp.atan2(wp.dot(e2, rx) - wp.dot(e1, ry), wp.dot(e1, rx) + wp.dot(e2, ry))
    x = wp.cos(angle) * e1 + wp.sin(angle) * e2
    y = wp.cross(z, x)
    p_WA = p_WT + depth * z
    out[0] = best_t
    for i in range(3):
        out[1 + i] = p_WT[i]
        out[4 + i] = n_W[i]
        out[7 + 3 * i] = x[i]
        out[8 + 3 * i] = y[i]
        out[9 + 3 * i] = z[i]
        out[16 + i] = p_WA[i]
    anchor_R[0] = wp.mat33(float(x[0]), float(y[0]), float(z[0]), float(x[1]), float(y[1]), float(z[1]),
                           float(x[2]), float(y[2]), float(z[2]))
    anchor_p[0] = wp.vec3(float(p_WA[0]), float(p_WA[1]), float(p_WA[2]))
    target[0] = scene[best]


@wp.kernel
def _pick_snap(distance: wp.array(dtype=float), count: int, result: wp.array(dtype=wp.int32)):
    """One thread: the nearest snap pose of `_snap_distances`, the lower index on ties (as the
    host's stable sort), or -1 when none is near and free."""
    chosen = wp.int32(-1)
    nearest = float(wp.inf)
    for s in range(count):
        if distance[s] < nearest:
            nearest = distance[s]
            chosen = s
    result[2] = chosen


class _Inputs:
    """A call's inputs in one device buffer cut into typed sections, with a pinned host twin (on
    "cpu" the same memory): a call fills the host sections it uses and copies byte ranges (each
    wp.copy costs several us of Python and driver time, far more than a few KB of transfer). The
    poses come last, so their unused capacity is never copied. Sections grow (doubling) and never
    shrink; growing replaces the buffers, so callers take `arrays` after `reserve`."""

    ALIGN = 256

    def __init__(self, device, rotation_columns: int | None = None):
        self.device = device
        # Of each candidate's R (see vec6); tests choose 2 on "cpu" to run the CUDA layout there.
        self.rotation_columns = rotation_columns or (3 if device.is_cpu else 2)
        self.LAYOUT = (
            ("anchor_R", wp.mat33), ("anchor_p", wp.vec3), ("hand_sphere", wp.vec4), ("hand_sweep", wp.vec3),
            ("result", wp.int32), ("target", Box), ("ray", wp.float64), ("ray_out", wp.float64),
            ("hand", Box), ("live_count", wp.int32), ("ray_scene", RayBox), ("scene", Box), ("p", wp.vec3),
            ("R", wp.mat33 if self.rotation_columns == 3 else vec6),
        )  # fmt: skip
        self.version = 0  # counts buffer replacements (captured graphs hold the old pointers)
        self.capacity = dict.fromkeys((name for name, _ in self.LAYOUT), 0)
        self.itemsize = {name: wp.types.type_size_in_bytes(dtype) for name, dtype in self.LAYOUT}

    def reserve(self, **counts) -> None:
        if all(n <= self.capacity[name] for name, n in counts.items()) and self.capacity["R"]:
            return
        for name, n in counts.items():
            if n > self.capacity[name]:
                self.capacity[name] = max(n, 2 * self.capacity[name])
        self.offset, end = {}, 0
        for name, _ in self.LAYOUT:
            self.capacity[name] = max(self.capacity[name], 16)
            self.offset[name] = end
            end += -(-self.capacity[name] * self.itemsize[name] // self.ALIGN) * self.ALIGN
        self.dev = wp.empty(end, dtype=wp.uint8, device=self.device)
        cpu = self.device.is_cpu
        self.host = self.dev if cpu else wp.empty(end, dtype=wp.uint8, device="cpu", pinned=True)
        self.version += 1
        raw = self.host.numpy()
        self.arrays, self.views = {}, {}
        for name, dtype in self.LAYOUT:
            n, start = self.capacity[name], self.offset[name]
            # Views into self.dev (kept alive by self), and numpy views of the host twin's bytes.
            self.arrays[name] = wp.array(ptr=self.dev.ptr + start, dtype=dtype, shape=n, device=self.device)
            view = raw[start : start + n * self.itemsize[name]]
            if dtype is wp.int32:
                self.views[name] = view.view(np.int32)
            elif dtype is wp.float64:
                self.views[name] = view.view(np.float64)
            elif dtype is RayBox:
                self.views[name] = view.view(np.float64).reshape(n, RAYBOX_DOUBLES)
            else:
                self.views[name] = view.view(np.float32).reshape(n, self.itemsize[name] // 4)

    def send(self, first: str, last: str, count: int, start: int = 0) -> None:
        """Copies from section `first` through elements [start, count) of section `last`."""
        if self.host is self.dev:
            return
        a = self.offset[first] + (start * self.itemsize[last] if first == last else 0)
        b = self.offset[last] + count * self.itemsize[last]
        wp.copy(self.dev, self.host, dest_offset=a, src_offset=a, count=b - a)

    def receive(self, first: str, last: str, count: int) -> None:
        """Copies back from section `first` through the first `count` elements of section `last`
        into the host twin."""
        if self.host is not self.dev:
            a, b = self.offset[first], self.offset[last] + count * self.itemsize[last]
            wp.copy(self.host, self.dev, dest_offset=a, src_offset=a, count=b - a)


class _Staged:
    """A device array plus a pinned host twin to read it back into (on "cpu" the same array).
    Grows (doubling) when asked for more elements; never shrinks."""

    def __init__(self, dtype, device):
        self.dtype, self.device, self.capacity, self.version = dtype, device, 0, 0

    def reserve(self, n: int) -> wp.array:
        if n > self.capacity or self.capacity == 0:
            self.capacity = max(n, 2 * self.capacity, 64)
            self.version += 1
            self.dev = wp.empty(self.capacity, dtype=self.dtype, device=self.device)
            cpu = self.device.is_cpu
            self.host = self.dev if cpu else wp.empty_like(self.dev, device="cpu", pinned=True)
            self.host_np = self.host.numpy()  # a view of the host memory
        return self.dev

    def enqueue_download(self, n: int) -> None:
        if self.host is not self.dev:
            wp.copy(self.host, self.dev, count=n)

    def read(self, n: int) -> np.ndarray:
        if self.host is not self.dev:
            wp.synchronize_device(self.device)  # the call's only wait for the GPU
        return self.host_np[:n]


class _Hand:
    """A hand's boxes prepared once (they rarely change between calls): packed rows with the
    grown half extents, centred on the middle of the sweep, their spheres holding the swept boxes,
    the reach of `collides`' union sphere, and the sphere around all boxes."""

    def __init__(self, hand: Boxes, tolerance: float, sweep_C: np.ndarray):
        self.key = _hand_key(hand, sweep_C)
        half = np.asarray(hand.half_extents, dtype=float) + tolerance
        self.sweep_half = 0.5 * sweep_C
        self.swept = bool(np.any(sweep_C != 0.0))
        centers = np.asarray(hand.centers, dtype=float) + self.sweep_half
        self.packed = pack_boxes(centers, hand.rotations, half)
        radius = np.linalg.norm(half, axis=1) + np.linalg.norm(self.sweep_half)
        self.packed[:, 15] = radius
        self.centers, self.radius = centers, radius
        self.reach = float(np.max(np.linalg.norm(centers, axis=1) + radius))
        c0 = 0.5 * (centers.min(axis=0) + centers.max(axis=0))
        r0 = np.max(np.linalg.norm(centers - c0, axis=1) + radius) * (1 + 1e-6)  # float32 slack
        self.sphere = np.array([*c0, r0], dtype=np.float32)
        self.pattern = None  # (pattern, per-box sphere centres in A, radii) of the last pattern


def _values_key(*arrays) -> tuple:
    """A cache key by value (the arrays are small; ~0.3 us each)."""
    return tuple(np.asarray(a).tobytes() for a in arrays)


def _hand_key(hand: Boxes, sweep_C: np.ndarray) -> tuple:
    return _values_key(hand.centers, hand.rotations, hand.half_extents, sweep_C)


class WarpCollisionFilter:
    """Which candidate gripper poses make the hand's boxes intersect the scene's boxes.

    `device`: a Warp device name; None picks "cuda" when a CUDA device exists, else "cpu".
    `tolerance`: the growth of the hand boxes (see the module docstring). Call `set_scene` once per
    scene update, then `collides` / `collides_pattern` as often as needed; with
    `return_near_count` they also return how many scene boxes their broad phase kept (on CUDA, which
    has no host broad phase: all but the ignored ones). Not thread safe: the device buffers are
    reused between calls."""

    def __init__(self, device: str | None = None, tolerance: float = TOLERANCE):
        wp.init()
        if device is None:
            device = "cuda" if wp.get_cuda_device_count() > 0 else "cpu"
        self._device = wp.get_device(device)
        self.device = self._device.alias
        self.tolerance = float(tolerance)
        self._inputs = _Inputs(self._device)
        self._out = _Staged(wp.uint8, self._device)
        self._scratch = {}  # device-only arrays of the pattern kernels
        self._launches = {}  # kernel key -> (recorded launch, its array arguments)
        self._graphs, self._graph_versions = {}, None  # sizes -> captured CUDA graph
        self._use_graphs = not self._device.is_cpu
        self._scratch_version = self._pattern_version = 0
        self._hand = None
        self._pattern = None
        self._order = self._snap = None  # (host array, its device copies) of `select_pattern`
        self._pool = None  # threads of the large-n cast, made on first use
        self._host_broad_phase = self._device.is_cpu  # see the module docstring
        self._scene_key = None
        self.set_scene(Boxes(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, int)))

    def load_kernels(self) -> None:
        """Loads this module's kernels on the filter's device now, compiling them first when Warp's
        kernel cache is cold (seconds), so that no call stalls for it (Warp loads a module on its
        first launch)."""
        wp.load_module(__name__, device=self._device)

    def set_scene(self, scene: Boxes) -> None:
        """Takes the scene's boxes (blocks and table); cheap, call it whenever they move. Host work
        only: each call uploads the boxes its broad phase keeps, with its other inputs."""
        key = _values_key(scene.centers, scene.rotations, scene.half_extents, scene.ids)
        if key == self._scene_key:  # the planner passes the scene on every update
            return
        self._scene_key = key
        self._scene_centers = np.asarray(scene.centers, dtype=float)
        self._scene_radius = np.linalg.norm(scene.half_extents, axis=1)
        self._scene_ids = np.asarray(scene.ids)
        self._scene_packed = pack_boxes(self._scene_centers, scene.rotations, scene.half_extents)
        self._scene_doubles = np.hstack([self._scene_centers, np.reshape(scene.rotations, (-1, 9)),
                                         scene.half_extents])  # rows laid out as RayBox

    def _near(self, centers: np.ndarray, radii: np.ndarray | None, ignore_ids) -> np.ndarray:
        """Broad phase: indices of the scene boxes whose bounding sphere meets one of the spheres
        (centers (q, 3), radii (q,); None: every box) and whose id is not ignored."""
        if radii is None:
            keep = np.ones(len(self._scene_ids), dtype=bool)
        else:
            d = self._scene_centers[:, None] - centers[None]
            reach = self._scene_radius[:, None] + radii[None]
            keep = (np.einsum("mqi,mqi->mq", d, d) <= reach * reach).any(axis=1)
        for i in ignore_ids:  # (np.isin costs ~20 us for these few ids)
            keep &= self._scene_ids != i
        return np.flatnonzero(keep)

    def _prepared(self, hand: Boxes) -> _Hand:
        sweep = sweep_of(hand)
        sweep_C = np.zeros(3) if sweep is None else np.asarray(sweep, dtype=float)
        if self._hand is None or _hand_key(hand, sweep_C) != self._hand.key:
            self._hand = _Hand(hand, self.tolerance, sweep_C)
        return self._hand

    def _fill_common(self, hand: _Hand, near: np.ndarray) -> None:
        """Host sections of the hand and the near scene boxes (after `reserve`)."""
        views = self._inputs.views
        views["hand"][: len(hand.packed)] = hand.packed
        views["hand_sphere"][0] = hand.sphere
        views["hand_sweep"][0] = hand.sweep_half
        views["scene"][: len(near)] = self._scene_packed[near]

    def _launch(self, kernel, dim: int, inputs: list) -> None:
        """wp.launch through a recorded command, recorded again only when an array argument is a
        new object: packing every argument costs ~20 us of Python, replaying ~5 us."""
        arrays = [a for a in inputs if isinstance(a, wp.array)]
        cached = self._launches.get(kernel.key)
        if cached is None or any(a is not b for a, b in zip(arrays, cached[1])):
            cmd = wp.launch(kernel, dim=dim, inputs=inputs, device=self._device, record_cmd=True)
            self._launches[kernel.key] = (cmd, arrays)
        else:
            cmd = cached[0]
            for i, value in enumerate(inputs):
                if not isinstance(value, wp.array):
                    cmd.set_param_at_index(i, value)
            cmd.set_dim(dim)
        cmd.launch()

    def _scratch_array(self, name: str, dtype, n: int) -> wp.array:
        a = self._scratch.get(name)
        if a is None or a.shape[0] < n:
            a = wp.empty(max(n, 2 * (0 if a is None else a.shape[0]), 64), dtype=dtype, device=self._device)
            self._scratch[name] = a
            self._scratch_version += 1
        return a

    def _submit(self, sizes: tuple, enqueue) -> None:
        """Runs `enqueue` (a call's copies, launches and read-back, all on the device's stream)
        through the CUDA graph captured the first time these sizes were seen with the current
        buffers: the graph holds the pointers, byte counts and launch scalars, the pinned host
        sections are read when it runs."""
        if not self._use_graphs:
            enqueue()
            return
        versions = (self._inputs.version, self._out.version, self._scratch_version, self._pattern_version)
        if versions != self._graph_versions or len(self._graphs) >= 32:
            self._graphs.clear()
            self._graph_versions = versions
        graph = self._graphs.get(sizes)
        if graph is None:
            try:
                with wp.ScopedCapture(device=self._device) as capture:
                    enqueue()
            except Exception as e:  # capture unsupported here: direct launches still work
                warnings.warn(f"CUDA graph capture failed, launching directly: {e}", stacklevel=3)
                self._use_graphs = False
                enqueue()
                return
            graph = self._graphs[sizes] = capture.graph
        wp.capture_launch(graph)

    def collides(self, candidates: CandidatePoses, hand: Boxes, ignore_ids=(),
                 return_near_count: bool = False):
        """(n,) bool, True where the hand (boxes in the gripper frame G) at X_WC hits a scene box
        whose id is not in `ignore_ids`. Works for any candidate poses. A `SweptBoxes` hand is
        checked over its whole sweep. With `return_near_count`: (that, the number of scene boxes
        the broad phase kept)."""
        colliding, near_count = self._collides(candidates, hand, ignore_ids)
        return (colliding, near_count) if return_near_count else colliding

    def _collides(self, candidates: CandidatePoses, hand: Boxes, ignore_ids) -> tuple[np.ndarray, int]:
        n = len(candidates)
        if n == 0 or len(hand) == 0:
            return np.zeros(n, dtype=bool), 0
        prepared = self._prepared(hand)
        p = np.asarray(candidates.positions)
        if self._host_broad_phase:
            # One sphere holds every candidate's hand: around the positions' box, by the hand's
            # reach. (Reducing the transposed copy: numpy's axis-0 min of (n, 3) is ~10x slower.)
            columns = np.ascontiguousarray(p.T)
            lo, hi = columns.min(axis=1), columns.max(axis=1)
            center = 0.5 * (lo + hi)
            radius = np.array([prepared.reach + np.linalg.norm(hi - center)])
            near = self._near(center[None], radius, ignore_ids)
        else:
            near = self._near(None, None, ignore_ids)
        if len(near) == 0:
            return np.zeros(n, dtype=bool), 0
        graph = self._use_graphs and n <= GRAPH_MAX_N
        padded = 1 << max(5, (n - 1).bit_length()) if graph else n  # few sizes, few graphs
        inputs = self._inputs
        inputs.reserve(hand=len(hand), scene=len(near), p=padded, R=padded)
        self._fill_common(prepared, near)
        R = np.asarray(candidates.rotations)[:, :, : inputs.rotation_columns]
        arrays = inputs.arrays
        out = self._out.reserve(padded)

        def enqueue() -> None:
            if graph:
                inputs.send("anchor_R", "p", padded)
                inputs.send("R", "R", padded)
            self._launch(
                _collide_swept_candidates if prepared.swept else _collide_candidates, padded,
                [arrays["R"], arrays["p"], arrays["hand"], len(hand), arrays["hand_sphere"],
                 arrays["hand_sweep"], arrays["scene"], len(near), out],
            )  # fmt: skip
            self._out.enqueue_download(padded)

        if graph:
            inputs.views["R"][:n].reshape(R.shape)[...] = R
            inputs.views["p"][:n] = p
            self._submit(("poses", padded, len(hand), len(near), prepared.swept), enqueue)  # which kernel
        else:
            self._fill_poses(R, p, n)  # casts and copies, in chunks when large
            enqueue()
        return self._out.read(n).view(bool).copy(), len(near)  # the kernels write 0 or 1

    def _fill_poses(self, R: np.ndarray, p: np.ndarray, n: int) -> None:
        """Casts the poses into their host sections and copies everything up to them. Large arrays
        go in chunks cast by a thread pool (numpy releases the GIL), each chunk copied as soon as
        it is ready, so the casts run in parallel and overlap the transfers. R: (n, 3, columns)."""
        inputs = self._inputs
        R_host, p_host = inputs.views["R"], inputs.views["p"]
        if n < 2 * CAST_CHUNK:
            R_host[:n].reshape(R.shape)[...] = R
            p_host[:n] = p
            inputs.send("anchor_R", "p", n)
            inputs.send("R", "R", n)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=min(16, os.cpu_count() or 1))

        def cast(a: int, b: int) -> None:
            R_host[a:b].reshape(R[a:b].shape)[...] = R[a:b]
            p_host[a:b] = p[a:b]

        chunks = [(a, min(a + CAST_CHUNK, n)) for a in range(0, n, CAST_CHUNK)]
        futures = [self._pool.submit(cast, a, b) for a, b in chunks]
        inputs.send("anchor_R", "scene", inputs.capacity["scene"])
        for future, (a, b) in zip(futures, chunks):
            future.result()
            inputs.send("p", "p", b, start=a)
            inputs.send("R", "R", b, start=a)

    def _use_pattern(self, pattern: CandidatePattern) -> None:
        """Uploads a pattern once (patterns are treated as immutable; identity is the cache key),
        with the box bounding each rotation's translations."""
        if pattern is self._pattern:
            return
        k = len(pattern.rotations)
        lo, hi = np.full((k, 3), np.inf), np.full((k, 3), -np.inf)
        np.minimum.at(lo, pattern.rotation_index, pattern.positions)
        np.maximum.at(hi, pattern.rotation_index, pattern.positions)
        used = np.isfinite(lo[:, 0])
        lo[~used], hi[~used] = 0.0, 0.0

        def put(values, dtype):
            return wp.array(np.ascontiguousarray(values, dtype=np.float32), dtype=dtype, device=self._device)

        self._pattern_arrays = (
            put(pattern.rotations, wp.mat33),
            put(0.5 * (lo + hi), wp.vec3),
            put(0.5 * (hi - lo), wp.vec3),
            wp.array(pattern.rotation_index.astype(np.int32), dtype=wp.int32, device=self._device),
            put(pattern.positions, wp.vec3),
        )
        self._pattern_reach = float(np.max(np.linalg.norm(pattern.positions, axis=1), initial=0.0))
        self._pattern = pattern
        self._pattern_version += 1

    def _pattern_spheres(self, hand: _Hand, pattern: CandidatePattern):
        """A sphere per hand box holding that (swept) box for all candidates: its centres R_AC c_h
        over the pattern's rotations, moved by at most the largest |p_AC|. Cached with the hand."""
        if hand.pattern is None or hand.pattern[0] is not pattern:
            c_A = np.einsum("kij,hj->hki", pattern.rotations, hand.centers)  # (H, K, 3)
            mid = 0.5 * (c_A.min(axis=1) + c_A.max(axis=1))
            spread = np.linalg.norm(c_A - mid[:, None], axis=-1).max(axis=1)
            reach = hand.radius + spread + self._pattern_reach
            hand.pattern = (pattern, mid, reach)
        return hand.pattern[1:]

    def collides_pattern(
        self, R_WA: np.ndarray, p_WA: np.ndarray, pattern: CandidatePattern, hand: Boxes, ignore_ids=(),
        return_near_count: bool = False,
    ):
        """Same answer as `collides` on `apply_pattern(R_WA, p_WA, pattern)` (up to float32
        rounding at the tolerance's boundary), much faster: see the module docstring. With
        `return_near_count`: (that, the number of scene boxes the broad phase kept)."""
        colliding, near_count = self._collides_pattern(R_WA, p_WA, pattern, hand, ignore_ids)
        return (colliding, near_count) if return_near_count else colliding

    def _collides_pattern(self, R_WA, p_WA, pattern: CandidatePattern, hand: Boxes,
                          ignore_ids) -> tuple[np.ndarray, int]:
        n = len(pattern)
        if n == 0 or len(hand) == 0:
            return np.zeros(n, dtype=bool), 0
        self._use_pattern(pattern)
        R_AC, group_center, group_half, rotation_index, p_AC = self._pattern_arrays
        prepared = self._prepared(hand)
        R_WA, p_WA = np.asarray(R_WA, dtype=float), np.asarray(p_WA, dtype=float)
        if self._host_broad_phase:
            mid, reach = self._pattern_spheres(prepared, pattern)
            near = self._near(p_WA + mid @ R_WA.T, reach, ignore_ids)
        else:
            near = self._near(None, None, ignore_ids)
        if len(near) == 0:
            return np.zeros(n, dtype=bool), 0
        k = len(pattern.rotations)
        inputs = self._inputs
        inputs.reserve(hand=len(hand), scene=len(near), live_count=k)
        self._fill_common(prepared, near)
        views = inputs.views
        views["anchor_R"][0] = R_WA.ravel()
        views["anchor_p"][0] = p_WA
        views["live_count"][:k] = 0
        slots_per_rotation = len(hand) * len(near)
        slots = k * slots_per_rotation
        counts = self._scratch_array("counts", wp.int32, slots)
        axes = self._scratch_array("axes", wp.vec4, slots * NUM_AXES)
        live_slots = self._scratch_array("live_slots", wp.int32, slots)
        out = self._out.reserve(n)
        arrays = inputs.arrays

        def enqueue() -> None:
            inputs.send("anchor_R", "scene", len(near))
            self._launch(
                _prepare_pattern, slots,
                [arrays["anchor_R"], arrays["anchor_p"], R_AC, group_center, group_half, arrays["hand"],
                 len(hand), arrays["hand_sweep"], arrays["scene"], len(near), counts, axes,
                 arrays["live_count"], live_slots],
            )  # fmt: skip
            self._launch(
                _collide_pattern, n,
                [rotation_index, p_AC, counts, axes, arrays["live_count"], live_slots, slots_per_rotation,
                 out],
            )  # fmt: skip
            self._out.enqueue_download(n)

        self._submit(("pattern", n, k, len(hand), len(near)), enqueue)
        return self._out.read(n).view(bool).copy(), len(near)

    def select_pattern(self, R_WA, p_WA, pattern: CandidatePattern, order: np.ndarray, hand: Boxes,
                       ignore_ids=(), snap: SnapSet | None = None, snap_box: int | None = None
                       ) -> PatternSelection:
        """The first free candidate of `pattern` in `order` (candidate indices, most preferred
        first; a permutation of the pattern) and how many are free, as `collides_pattern` would
        decide, with the nearest free pose of `snap` on scene box `snap_box` if any: the verdicts
        never leave the device, and one launch sequence (a CUDA graph) and one read-back of a few
        integers serve the call."""
        R_WA, p_WA = np.asarray(R_WA, dtype=float), np.asarray(p_WA, dtype=float)
        selection, _ = self._selection(pattern, order, hand, ignore_ids, snap, (R_WA, p_WA, snap_box))
        return selection

    def point_and_select(self, R_WG, p_WG, depth: float, max_distance: float, pattern: CandidatePattern,
                         order: np.ndarray, hand: Boxes, ignore_ids=(), snap: SnapSet | None = None):
        """`select_pattern` with the anchor found on the device too: the ray from p_WG along R_WG's
        z axis (as `pointing.cast_ray`, over the boxes not ignored) and the anchor on the face hit
        (as `grasp.grasp_anchor` at `depth`), the snap poses on the box hit. Returns None where the
        ray hits nothing, else (hit as (t, p_WT, n_W, box index), R_WA, p_WA, selection), float64."""
        ray = np.concatenate([np.asarray(R_WG, dtype=float).ravel(), np.asarray(p_WG, dtype=float)])
        return self._selection(pattern, order, hand, ignore_ids, snap, None, (ray, depth, max_distance))[1]

    def _selection(self, pattern, order, hand, ignore_ids, snap, anchor, ray=None):
        """select_pattern (`anchor` = (R_WA, p_WA, snap box)) or point_and_select (`ray` = (R_WG and
        p_WG as 12 floats, depth, max distance)): (selection, pointed)."""
        n = len(pattern)
        if len(order) != n:
            raise ValueError(f"select_pattern: order has {len(order)} entries for {n} candidates; pass "
                             "a permutation of the pattern's indices")
        if n == 0 or len(hand) == 0:
            raise ValueError("select_pattern: an empty pattern or hand; pass at least one candidate and box")
        self._use_pattern(pattern)
        R_AC, group_center, group_half, rotation_index, p_AC = self._pattern_arrays
        order_dev, rank_dev = self._use_order(order)
        prepared = self._prepared(hand)
        R_WA, p_WA, box = anchor if ray is None else (None, None, None)
        if self._host_broad_phase and ray is None:
            mid, reach = self._pattern_spheres(prepared, pattern)
            near = self._near(p_WA + mid @ R_WA.T, reach, ignore_ids)
            n_near = len(near)  # what `collides_pattern` reports
            if snap is not None:  # the snap poses' hands: within the hand's reach of the box
                around = self._near(self._scene_centers[box][None],
                                    np.array([prepared.reach + self._scene_radius[box]]), ignore_ids)
                near = np.union1d(near, around)
        else:  # (the ray must see every box not ignored)
            near = self._near(None, None, ignore_ids)
            n_near = len(near)
        k = len(pattern.rotations)
        n_snap = 0 if snap is None else len(snap.R_BS)
        inputs = self._inputs
        inputs.reserve(hand=len(hand), scene=max(len(near), 1), ray_scene=max(len(near), 1), live_count=k,
                       ray=12, ray_out=RAY_OUT)
        self._fill_common(prepared, near)
        views = inputs.views
        views["live_count"][:k] = 0
        views["result"][:4] = (n, 0, -1, -1)
        if ray is None:
            views["anchor_R"][0] = R_WA.ravel()
            views["anchor_p"][0] = p_WA
            if snap is not None:
                views["target"][0] = self._scene_packed[box]
        else:
            views["ray"][:12] = ray[0]
            views["ray_scene"][: len(near)] = self._scene_doubles[near]
        slots_per_rotation = len(hand) * len(near)
        slots = max(k * slots_per_rotation, 1)
        counts = self._scratch_array("counts", wp.int32, slots)
        axes = self._scratch_array("axes", wp.vec4, slots * NUM_AXES)
        live_slots = self._scratch_array("live_slots", wp.int32, slots)
        distance = self._scratch_array("snap_distance", wp.float32, n_snap)
        snap_R = None if snap is None else self._use_snap(snap)
        arrays = inputs.arrays

        def enqueue() -> None:
            inputs.send("anchor_R", "scene", len(near))
            if ray is not None:
                self._launch(
                    _point_and_anchor, 1,
                    [arrays["ray"], arrays["ray_scene"], len(near), float(ray[2]), float(ray[1]),
                     arrays["scene"], arrays["anchor_R"], arrays["anchor_p"], arrays["target"],
                     arrays["result"], arrays["ray_out"]],
                )  # fmt: skip
            if len(near):
                self._launch(
                    _prepare_pattern, k * slots_per_rotation,
                    [arrays["anchor_R"], arrays["anchor_p"], R_AC, group_center, group_half, arrays["hand"],
                     len(hand), arrays["hand_sweep"], arrays["scene"], len(near), counts, axes,
                     arrays["live_count"], live_slots],
                )  # fmt: skip
            self._launch(
                _select_pattern, n,
                [rotation_index, p_AC, counts, axes, arrays["live_count"], live_slots, slots_per_rotation,
                 rank_dev, arrays["result"]],
            )  # fmt: skip
            if snap is not None:
                self._launch(
                    _snap_distances, n_snap,
                    [arrays["anchor_R"], arrays["anchor_p"], R_AC, rotation_index, p_AC, order_dev,
                     arrays["result"], arrays["target"], snap_R, snap.depth, snap.beta, snap.distance,
                     arrays["hand"], len(hand), arrays["hand_sphere"], arrays["hand_sweep"],
                     int(prepared.swept), arrays["scene"], len(near), distance],
                )  # fmt: skip
                self._launch(_pick_snap, 1, [distance, n_snap, arrays["result"]])
            if ray is None:
                inputs.receive("result", "result", 4)
            else:
                inputs.receive("result", "ray_out", RAY_OUT)

        scalars = (None if snap is None else (snap.depth, snap.beta, snap.distance),
                   None if ray is None else ray[1:])  # captured in the graph with the launches
        self._submit(("select", n, k, len(hand), len(near), n_snap, prepared.swept, scalars), enqueue)
        if inputs.host is not inputs.dev:
            wp.synchronize_device(self._device)  # the call's only wait for the GPU
        best, n_free, chosen, hit = (int(v) for v in views["result"][:4])
        selection = PatternSelection(int(order[best]) if best < n else None, n_free, n_near,
                                     chosen if chosen >= 0 else None)
        if ray is None or hit < 0:
            return selection, None
        out = views["ray_out"][:RAY_OUT].copy()
        return selection, ((float(out[0]), out[1:4], out[4:7], int(near[hit])), out[7:16].reshape(3, 3),
                           out[16:19], selection)

    def _use_order(self, order: np.ndarray):
        """The device copies of a preference order (rank -> candidate) and its inverse, uploaded
        once per order array (identity is the cache key, like the pattern's)."""
        if self._order is None or self._order[0] is not order:
            rank = np.empty(len(order), dtype=np.int32)
            rank[order] = np.arange(len(order), dtype=np.int32)
            put = lambda a: wp.array(a, dtype=wp.int32, device=self._device)  # noqa: E731
            self._order = (order, put(np.asarray(order, dtype=np.int32)), put(rank))
            self._pattern_version += 1
        return self._order[1:]

    def _use_snap(self, snap: SnapSet) -> wp.array:
        """The device copy of a snap set's rotations, uploaded once per array."""
        if self._snap is None or self._snap[0] is not snap.R_BS:
            self._snap = (snap.R_BS, wp.array(np.ascontiguousarray(snap.R_BS, dtype=np.float32),
                                              dtype=wp.mat33, device=self._device))
            self._pattern_version += 1
        return self._snap[1]
