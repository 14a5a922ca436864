"""Collision filter of grasp candidates in Warp: exact oriented-box tests (separating axes) of the
hand's boxes against the scene's boxes, float32, the same kernels on device "cpu" and "cuda".

Tolerance: every hand box is grown by `tolerance` (default 1e-5 m) on every side before testing.
Float32 rounding (~1e-7 m for coordinates within about a metre of the origin) stays far below it,
so a candidate reported free is free for the exact boxes, and a candidate reported colliding is
colliding or less than sqrt(3) x tolerance (a grown corner) from touching. Near-parallel edge pairs
(sin < 1e-6) skip their cross-product axis: that can only add collisions, within ~1e-6 x box size.

Warp's CPU backend runs a launch on one thread, so the design keeps per-candidate work minimal:
- broad phase on the host: only scene boxes whose bounding sphere meets a sphere holding the hand
  at every candidate (one per hand box around the anchor for a pattern, one around all candidates
  otherwise) reach the kernels, ignored ids dropped (`collides` also skips pairs whose spheres miss);
- `collides_pattern`: the candidates X_WC = X_WA X_AC share few rotations. For each (rotation, hand
  box, scene box) a small kernel computes the 15 axes and their projection radii once; the centre
  offset along an axis is then affine in p_AC, so the per-candidate test is one dot product and a
  compare per axis. Over the box bounding the rotation's p_AC values, an axis that separates all of
  them drops the pair, an axis that separates none is dropped, and only the rest reach candidates;
- device arrays are reused between calls and grow only when the sizes grow.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from teleop_drake.assist.candidates import CandidatePattern
from teleop_drake.assist.collision.types import Boxes, CandidatePoses

TOLERANCE = 1e-5
PARALLEL_SIN2 = wp.constant(1e-12)  # |a x b|^2 below this: parallel edges (float32 noise is ~1e-14)
NUM_AXES = wp.constant(15)


@wp.func
def sat_axis(j: int, At: wp.mat33, Bt: wp.mat33) -> wp.vec3:
    """Axis j of the 15 SAT axes; At and Bt hold the two boxes' axes as rows."""
    if j < 3:
        return At[j]
    if j < 6:
        return Bt[j - 3]
    return wp.cross(At[(j - 6) // 3], Bt[(j - 6) % 3])


@wp.func
def axis_is_valid(j: int, L: wp.vec3) -> bool:
    return j < 6 or wp.dot(L, L) >= PARALLEL_SIN2


@wp.func
def projected_radius(L: wp.vec3, At: wp.mat33, ea: wp.vec3, Bt: wp.mat33, eb: wp.vec3) -> float:
    """Sum of both boxes' projected half lengths on L (any length: the test is homogeneous in L)."""
    return wp.dot(ea, wp.abs(At * L)) + wp.dot(eb, wp.abs(Bt * L))


@wp.func
def boxes_overlap(At: wp.mat33, ea: wp.vec3, Bt: wp.mat33, eb: wp.vec3, t: wp.vec3) -> bool:
    """Closed-box SAT; t = centre of B minus centre of A."""
    for j in range(NUM_AXES):
        L = sat_axis(j, At, Bt)
        if axis_is_valid(j, L):
            if wp.abs(wp.dot(L, t)) > projected_radius(L, At, ea, Bt, eb):
                return False
    return True


@wp.kernel
def _collide_candidates(
    R_WC: wp.array(dtype=wp.mat33),
    p_WC: wp.array(dtype=wp.vec3),
    hand_c: wp.array(dtype=wp.vec3),
    hand_Rt: wp.array(dtype=wp.mat33),
    hand_e: wp.array(dtype=wp.vec3),
    n_hand: int,
    scene_c: wp.array(dtype=wp.vec3),
    scene_Rt: wp.array(dtype=wp.mat33),
    scene_e: wp.array(dtype=wp.vec3),
    scene_radius: wp.array(dtype=float),
    near: wp.array(dtype=wp.int32),
    n_near: int,
    out: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    R = R_WC[i]
    for h in range(n_hand):
        At = hand_Rt[h] * wp.transpose(R)  # rows: the hand box's axes in W
        a = p_WC[i] + R * hand_c[h]
        ea = hand_e[h]
        for q in range(n_near):
            s = near[q]
            t = scene_c[s] - a
            reach = wp.length(ea) + scene_radius[s]
            if wp.dot(t, t) <= reach * reach:  # bounding spheres touch: run the exact test
                if boxes_overlap(At, ea, scene_Rt[s], scene_e[s], t):
                    out[i] = 1
                    return
    out[i] = 0


@wp.kernel
def _prepare_pattern(
    R_WA: wp.mat33,
    p_WA: wp.vec3,
    R_AC: wp.array(dtype=wp.mat33),
    group_lo: wp.array(dtype=wp.vec3),
    group_hi: wp.array(dtype=wp.vec3),
    hand_c: wp.array(dtype=wp.vec3),
    hand_Rt: wp.array(dtype=wp.mat33),
    hand_e: wp.array(dtype=wp.vec3),
    n_hand: int,
    scene_c: wp.array(dtype=wp.vec3),
    scene_Rt: wp.array(dtype=wp.mat33),
    scene_e: wp.array(dtype=wp.vec3),
    near: wp.array(dtype=wp.int32),
    n_near: int,
    counts: wp.array(dtype=wp.int32),
    axes: wp.array(dtype=wp.vec4),
):
    """One thread per slot (rotation k, hand box h, near scene box). For a candidate with
    translation p = p_AC, along axis L the centres are L.t0 - u.p apart (t0 = offset at p = 0,
    u = R_WA^T L) and the pair is separated there iff |L.t0 - u.p| > r. Writes the axes that may
    separate some candidate of rotation k as (u, L.t0) / r, and their count (-1: always separated)."""
    slot = wp.tid()
    s = near[slot % n_near]
    h = (slot // n_near) % n_hand
    k = slot // (n_near * n_hand)
    R_WC = R_WA * R_AC[k]
    At = hand_Rt[h] * wp.transpose(R_WC)
    Bt = scene_Rt[s]
    ea = hand_e[h]
    eb = scene_e[s]
    t0 = (scene_c[s] - p_WA) - R_WC * hand_c[h]
    pc = 0.5 * (group_lo[k] + group_hi[k])  # the box bounding rotation k's translations
    pe = 0.5 * (group_hi[k] - group_lo[k])
    R_AW = wp.transpose(R_WA)
    count = wp.int32(0)  # a dynamic loop variable (wp.int32: not a literal that ruff folds)
    for j in range(NUM_AXES):
        L = sat_axis(j, At, Bt)
        if axis_is_valid(j, L):
            r = projected_radius(L, At, ea, Bt, eb)
            u = R_AW * L
            o = wp.dot(L, t0)
            # Over the group's box, o - u.p spans [vc - ve, vc + ve].
            vc = o - wp.dot(u, pc)
            ve = wp.dot(wp.abs(u), pe)
            if wp.abs(vc) - ve > r:  # separates every candidate of the group
                counts[slot] = -1
                return
            if wp.abs(vc) + ve > r:  # separates some: keep it for the per-candidate test
                axes[slot * NUM_AXES + count] = wp.vec4(u[0] / r, u[1] / r, u[2] / r, o / r)
                count += 1
    counts[slot] = count


@wp.kernel
def _collide_pattern(
    rotation_index: wp.array(dtype=wp.int32),
    p_AC: wp.array(dtype=wp.vec3),
    counts: wp.array(dtype=wp.int32),
    axes: wp.array(dtype=wp.vec4),
    slots_per_rotation: int,
    out: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    p = p_AC[i]
    first = rotation_index[i] * slots_per_rotation
    for slot in range(first, first + slots_per_rotation):
        count = counts[slot]
        if count >= 0:
            hit = wp.int32(1)  # a pair collides unless one of its remaining axes separates it
            for a in range(count):
                w = axes[slot * NUM_AXES + a]
                if wp.abs(w[0] * p[0] + w[1] * p[1] + w[2] * p[2] - w[3]) > 1.0:
                    hit = 0
                    break
            if hit == 1:
                out[i] = 1
                return
    out[i] = 0


class _Staged:
    """A device array plus a host twin to fill it from and read it back into (on "cpu" both are the
    same array). Grows (doubling) when asked for more elements; never shrinks."""

    def __init__(self, dtype, device):
        self.dtype, self.device, self.capacity = dtype, device, 0

    def reserve(self, n: int) -> wp.array:
        if n > self.capacity or self.capacity == 0:
            self.capacity = max(n, 2 * self.capacity, 64)
            self.dev = wp.empty(self.capacity, dtype=self.dtype, device=self.device)
            cpu = self.device.is_cpu
            self.host = self.dev if cpu else wp.empty_like(self.dev, device="cpu", pinned=True)
            self.host_np = self.host.numpy()  # a view of the host memory
        return self.dev

    def upload(self, values: np.ndarray) -> wp.array:
        n = len(values)
        self.reserve(n)
        self.host_np[:n] = values
        if self.host is not self.dev:
            wp.copy(self.dev, self.host, count=n)
        return self.dev

    def download(self, n: int) -> np.ndarray:
        if self.host is not self.dev:
            wp.copy(self.host, self.dev, count=n)
            wp.synchronize_device(self.device)
        return self.host_np[:n]


class WarpCollisionFilter:
    """Which candidate gripper poses make the hand's boxes intersect the scene's boxes.

    `device`: a Warp device name; None picks "cuda" when a CUDA device exists, else "cpu".
    `tolerance`: the growth of the hand boxes (see the module docstring). Call `set_scene` once per
    scene update, then `collides` / `collides_pattern` as often as needed; `last_near_count` tells
    how many scene boxes the last call's broad phase kept. Not thread safe: the device buffers are
    reused between calls."""

    def __init__(self, device: str | None = None, tolerance: float = TOLERANCE):
        wp.init()
        if device is None:
            device = "cuda" if wp.get_cuda_device_count() > 0 else "cpu"
        self._device = wp.get_device(device)
        self.device = self._device.alias
        self.tolerance = float(tolerance)
        staged = {
            "hand_c": wp.vec3, "hand_Rt": wp.mat33, "hand_e": wp.vec3, "near": wp.int32,
            "out": wp.int32, "R_WC": wp.mat33, "p_WC": wp.vec3, "counts": wp.int32, "axes": wp.vec4,
            "scene_c": wp.vec3, "scene_Rt": wp.mat33, "scene_e": wp.vec3, "scene_r": float,
        }  # fmt: skip
        self._buf = {name: _Staged(dtype, self._device) for name, dtype in staged.items()}
        self._pattern = None
        self.set_scene(Boxes(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, int)))
        self.last_near_count = 0  # scene boxes left by the last call's broad phase

    def set_scene(self, scene: Boxes) -> None:
        """Uploads the scene's boxes (blocks and table); cheap, call it whenever they move."""
        self._scene_centers = np.asarray(scene.centers, dtype=float)
        self._scene_radius = np.linalg.norm(scene.half_extents, axis=1)
        self._scene_ids = np.asarray(scene.ids)
        # Reused staged buffers: allocating device arrays on every update costs more than the
        # kernels on CUDA. (An empty scene is never read: the broad phase returns first.)
        b = self._buf
        self._scene = (
            b["scene_c"].upload(scene.centers),
            b["scene_Rt"].upload(np.swapaxes(scene.rotations, 1, 2)),  # rows = box axes
            b["scene_e"].upload(scene.half_extents),
            b["scene_r"].upload(self._scene_radius),
        )

    def _near(self, centers: np.ndarray, radii: np.ndarray, ignore_ids) -> np.ndarray:
        """Broad phase: indices of the scene boxes whose bounding sphere meets one of the spheres
        (centers (q, 3), radii (q,)) and whose id is not ignored."""
        distance = np.linalg.norm(self._scene_centers[:, None] - centers[None], axis=-1)
        keep = (distance <= self._scene_radius[:, None] + radii[None]).any(axis=1)
        ignore_ids = list(ignore_ids)
        if ignore_ids:
            keep &= ~np.isin(self._scene_ids, ignore_ids)
        near = np.flatnonzero(keep).astype(np.int32)
        self.last_near_count = len(near)
        return near

    def _upload(self, hand: Boxes, half: np.ndarray, near: np.ndarray):
        """Uploads the hand boxes (gripper frame; `half` = grown half extents) and the near indices.
        Called only once a launch follows: the download's synchronisation then ends the copies
        before the next call refills the host buffers."""
        b = self._buf
        hand_arrays = (
            b["hand_c"].upload(hand.centers),
            b["hand_Rt"].upload(np.swapaxes(hand.rotations, 1, 2)),
            b["hand_e"].upload(half),
        )
        return hand_arrays, b["near"].upload(near)

    def collides(self, candidates: CandidatePoses, hand: Boxes, ignore_ids=()) -> np.ndarray:
        """(n,) bool, True where the hand (boxes in the gripper frame G) at X_WC hits a scene box
        whose id is not in `ignore_ids`. Works for any candidate poses."""
        n = len(candidates)
        p = np.asarray(candidates.positions, dtype=float)
        if n == 0 or len(hand) == 0:
            return np.zeros(n, dtype=bool)
        half = np.asarray(hand.half_extents, dtype=float) + self.tolerance
        # One sphere holds every candidate's hand: around the positions' box, by the hand's reach.
        lo, hi = p.min(axis=0), p.max(axis=0)
        center = 0.5 * (lo + hi)
        reach = np.max(np.linalg.norm(hand.centers, axis=1) + np.linalg.norm(half, axis=1))
        near = self._near(center[None], np.array([reach + np.linalg.norm(hi - center)]), ignore_ids)
        if len(near) == 0:
            return np.zeros(n, dtype=bool)
        (hand_c, hand_Rt, hand_e), near = self._upload(hand, half, near)
        b = self._buf
        R_WC = b["R_WC"].upload(candidates.rotations)
        p_WC = b["p_WC"].upload(p)
        out = b["out"].reserve(n)
        wp.launch(
            _collide_candidates, dim=n, device=self._device,
            inputs=[R_WC, p_WC, hand_c, hand_Rt, hand_e, len(hand), *self._scene, near,
                    self.last_near_count, out],
        )  # fmt: skip
        return b["out"].download(n) != 0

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
            put(lo, wp.vec3),
            put(hi, wp.vec3),
            wp.array(pattern.rotation_index.astype(np.int32), dtype=wp.int32, device=self._device),
            put(pattern.positions, wp.vec3),
        )
        self._pattern_reach = float(np.max(np.linalg.norm(pattern.positions, axis=1), initial=0.0))
        self._pattern = pattern

    def collides_pattern(
        self, R_WA: np.ndarray, p_WA: np.ndarray, pattern: CandidatePattern, hand: Boxes, ignore_ids=()
    ) -> np.ndarray:
        """Same answer as `collides` on `apply_pattern(R_WA, p_WA, pattern)` (up to float32
        rounding at the tolerance's boundary), much faster: see the module docstring."""
        n = len(pattern)
        if n == 0 or len(hand) == 0:
            return np.zeros(n, dtype=bool)
        self._use_pattern(pattern)
        R_AC, group_lo, group_hi, rotation_index, p_AC = self._pattern_arrays
        half = np.asarray(hand.half_extents, dtype=float) + self.tolerance
        # A sphere per hand box holds that box for all candidates: its centres R_AC c_h over the
        # pattern's rotations, moved by at most the largest |p_AC|.
        R_WA, p_WA = np.asarray(R_WA, dtype=float), np.asarray(p_WA, dtype=float)
        c_A = np.einsum("kij,hj->hki", pattern.rotations, hand.centers)  # (H, K, 3)
        mid = 0.5 * (c_A.min(axis=1) + c_A.max(axis=1))
        spread = np.linalg.norm(c_A - mid[:, None], axis=-1).max(axis=1)
        reach = np.linalg.norm(half, axis=1) + spread + self._pattern_reach
        near = self._near(p_WA + mid @ R_WA.T, reach, ignore_ids)
        if len(near) == 0:
            return np.zeros(n, dtype=bool)
        (hand_c, hand_Rt, hand_e), near = self._upload(hand, half, near)
        slots_per_rotation = len(hand) * self.last_near_count
        slots = len(pattern.rotations) * slots_per_rotation
        b = self._buf
        counts = b["counts"].reserve(slots)
        axes = b["axes"].reserve(slots * 15)
        out = b["out"].reserve(n)
        wp.launch(
            _prepare_pattern, dim=slots, device=self._device,
            inputs=[wp.mat33(*R_WA.ravel()), wp.vec3(*p_WA), R_AC,
                    group_lo, group_hi, hand_c, hand_Rt, hand_e, len(hand), *self._scene[:3], near,
                    self.last_near_count, counts, axes],
        )  # fmt: skip
        wp.launch(
            _collide_pattern, dim=n, device=self._device,
            inputs=[rotation_index, p_AC, counts, axes, slots_per_rotation, out],
        )  # fmt: skip
        return b["out"].download(n) != 0
