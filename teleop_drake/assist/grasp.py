"""Explicit grasp assistance as plain functions: anchor, candidates, selection and snapping.

    ray hit (p_t, n_t) + current gripper  ->  anchor X_WA (z = -n_t, yaw nearest the gripper)
    anchor x pattern                      ->  candidates X_WC = X_WA X_AC
    collision filter                      ->  the free ones; the nearest to the anchor under d wins
    snap poses of the block that was hit  ->  offered instead when within `snap_distance`

No Drake systems here: `teleop_drake.assist.system` adapts this to the diagram.
"""

# No `from __future__ import annotations`: yaml_load_typed reads the config field types at run time.

import time
from dataclasses import dataclass, field, replace

import numpy as np

from teleop_drake.assist.candidates import CandidatePattern, PatternConfig, make_pattern
from teleop_drake.assist.collision.hand import panda_hand_boxes, swept_back
from teleop_drake.assist.collision.types import Boxes, CandidatePoses, SnapSet
from teleop_drake.assist.pointing import cast_ray
from teleop_drake.frames import BETA, nearest_frame_with_z
from teleop_drake.messages import (
    NO_SUGGESTION,
    TABLE_ID,
    RayHit,
    Suggestion,
    SuggestionDiagnostics,
    SuggestionKind,
)


@dataclass
class GraspConfig:
    # How far the gripper centre goes inside the face (the fingers straddle it).
    grasp_depth: float = field(default=0.015, metadata={"range": "[0, 0.05] m"})
    # Back along the approach axis, where assist starts its straight-in.
    standoff: float = field(default=0.10, metadata={"range": "(0, 0.5] m"})
    # Added around the hand boxes in collision checks.
    hand_margin: float = field(default=0.002, metadata={"range": "[0, 0.02] m"})
    # Per finger, the open hand the checks assume.
    finger_opening: float = field(default=0.04, metadata={"range": "(0, 0.04] m"})
    # Snap when a snap pose lies within this pose distance.
    snap_distance: float = field(default=0.05, metadata={"range": "[0, 1] m"})
    # Across the table from the last hit on a block: keep its grasp.
    table_hysteresis: float = field(default=0.03, metadata={"range": "[0, 0.2] m"})
    # A kept grasp goes when its block has moved: the face it was offered on has turned by more
    # than this, or the point it was offered at lies farther than `kept_offset` off that face.
    kept_tilt_deg: float = field(default=2.0, metadata={"range": "[0, 45] deg"})
    kept_offset: float = field(default=0.002, metadata={"range": "[0, 0.05] m"})
    beta: float = field(default=BETA, metadata={"range": "(0, 1] m"})
    max_ray_distance: float = field(default=1.5, metadata={"range": "(0, 10] m"})
    pattern: PatternConfig = field(default_factory=PatternConfig)


def grasp_anchor(hit: RayHit, R_WG: np.ndarray, depth: float) -> tuple[np.ndarray, np.ndarray]:
    """The anchor X_WA: approach axis exactly -n (orthogonal to the surface however obliquely the
    operator points), the rotation about it nearest the current gripper, `depth` inside the face."""
    z = -hit.n_W
    R_WA = nearest_frame_with_z(z, R_WG)
    return R_WA, hit.p_WT + depth * z


def pattern_distances(pattern: CandidatePattern, beta: float = BETA) -> np.ndarray:
    """d(X_WC, X_WA) for every candidate. It depends only on X_AC (|p_AC| and tr(R_AC)), so the
    selection order is a property of the pattern, computed once."""
    trace = np.trace(pattern.rotations, axis1=1, axis2=2)[pattern.rotation_index]
    rotation = 2 * beta**2 * np.maximum(0.0, 1 - trace / 3)
    return np.sqrt(np.sum(pattern.positions**2, axis=1) + rotation)


def pose_distances(R_WX, p_WX, R_WY, p_WY, beta: float = BETA) -> np.ndarray:
    """d between pose arrays X (n, ...) and one pose Y."""
    trace = np.einsum("nij,ij->n", R_WX, R_WY)
    return np.sqrt(np.sum((p_WX - p_WY) ** 2, axis=-1) + 2 * beta**2 * np.maximum(0, 1 - trace / 3))


def _axis_aligned_grasp_frames():
    """The 24 rotations R_BG of the axis-aligned grasps of a cuboid, with the face axis of each:
    approach z_G = -(outward normal of a face), closing axis y_G along another box axis, both signs.
    Constant: computed once."""
    frames, face_axes = [], []
    for a in range(3):
        for sign in (1.0, -1.0):
            z = -sign * np.eye(3)[a]  # approach into the face whose outward normal is sign * e_a
            for f in (b for b in range(3) if b != a):
                for fsign in (1.0, -1.0):
                    y = fsign * np.eye(3)[f]
                    frames.append(np.column_stack([np.cross(y, z), y, z]))
                    face_axes.append(a)
    return np.array(frames), np.array(face_axes)


R_BG_SNAP, SNAP_FACE_AXIS = _axis_aligned_grasp_frames()


def snap_grasp(block: int, scene: Boxes, depth: float, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Snap grasp k of `snap_grasps` alone, (R_WG, p_WG)."""
    R_WB = scene.rotations[block]
    R_BG = R_BG_SNAP[k]
    p_BG = -R_BG[:, 2] * (scene.half_extents[block][SNAP_FACE_AXIS[k]] - depth)
    return R_WB @ R_BG, scene.centers[block] + R_WB @ p_BG


def snap_grasps(block: int, scene: Boxes, depth: float) -> CandidatePoses:
    """The 24 axis-aligned grasps of a cuboid: for each face (approach = -its normal), each of the
    two other axes as closing axis, in both signs; `depth` inside the face centre."""
    R_WB, c, h = scene.rotations[block], scene.centers[block], scene.half_extents[block]
    # The gripper centre sits on the approach axis, `depth` inside the face: p_B = -z_B (h_a - d).
    p_BG = -R_BG_SNAP[:, :, 2] * (h[SNAP_FACE_AXIS] - depth)[:, None]
    return CandidatePoses(np.einsum("ij,kjl->kil", R_WB, R_BG_SNAP), c + p_BG @ R_WB.T)


def first_reachable(reach, poses, scene: Boxes, q_seed, standoff, approach_W=None, held_ids=()):
    """The first of `poses` [(R_WG, p_WG)] whose pose and standoff have collision-free IK
    solutions: (index, q, checks made, IK solves made), or (None, None, checks, solves) when none
    has. `held_ids`: boxes the arm carries (not obstacles). `scene` None: IK within the limits only,
    no arm collision check."""
    ik_calls = 0
    for k, (R, p) in enumerate(poses):
        found = reach.check(R, p, scene, q_seed, standoff=standoff, approach_W=approach_W,
                            held_ids=held_ids)
        ik_calls += found.ik_calls
        if found.q is not None:
            return k, found.q, k + 1, ik_calls
    return None, None, len(poses), ik_calls


class GraspPlanner:
    """Holds the pattern, the hand model and a collision filter; `suggest` runs one update.

    With a `reach` checker (see assist/reach.py), the offered grasp is also reachable: the snap
    pose or the best `max_reach_checks` free candidates are checked in order, and the first whose
    pose and standoff have collision-free IK is offered, with its joint configuration.

    `filter_collisions` False (the study's negative control, `AssistConfig.collision_filter`): the
    filter still runs, so the diagnostics count the free candidates, but its verdicts are ignored:
    the snap pose or the candidate nearest the anchor is offered whether it collides or not, and
    the reach check solves IK within the limits without the arm's collision check.

    `fused_selection`: whether the filter's `point_and_select` casts the ray, places the anchor and
    picks the best free candidate and the snap pose on the device, so that an update is one GPU
    round trip reading back a few numbers instead of the verdicts (None: where the filter offers
    it and runs on a GPU; on the CPU numpy does the same as fast). Only without `reach` and with
    `filter_collisions`. The answer is the same either way, up to float64 rounding of the ray and
    anchor and float32 rounding of the snap distances at `snap_distance` or between equal ones."""

    def __init__(self, collision_filter, config: GraspConfig | None = None, reach=None,
                 max_reach_checks: int = 6, filter_collisions: bool = True,
                 fused_selection: bool | None = None):
        self.config = config or GraspConfig()
        self.filter = collision_filter
        self.filter_collisions = filter_collisions
        self.reach = reach
        self.max_reach_checks = max_reach_checks
        self.pattern = make_pattern(self.config.pattern)
        distances = pattern_distances(self.pattern, self.config.beta)
        self.order = np.argsort(distances, kind="stable")  # nearest first, ties by pattern index
        hand = panda_hand_boxes(self.config.finger_opening, self.config.hand_margin)
        # The hand swept back to the standoff contains the hand itself: one set of three boxes
        # checks both the grasp pose and the straight approach to it.
        self.hand_with_corridor = swept_back(hand, self.config.standoff)
        offered = hasattr(collision_filter, "point_and_select")
        if fused_selection is None:
            fused_selection = offered and getattr(collision_filter, "device", "cpu") != "cpu"
        elif fused_selection and not offered:
            raise ValueError(f"fused_selection needs a filter with point_and_select; "
                             f"{type(collision_filter).__name__} has none: pass fused_selection=False")
        self.fused_selection = fused_selection and reach is None and filter_collisions
        self._snaps = SnapSet(R_BG_SNAP, self.config.grasp_depth, self.config.beta, self.config.snap_distance)

    def suggest(self, R_WG, p_WG, scene: Boxes, ignore_ids=(), previous: Suggestion = NO_SUGGESTION,
                q_seed=None):
        start = time.perf_counter()
        c = self.config
        if self.fused_selection:  # the ray, the anchor and the selection in one GPU round trip
            self.filter.set_scene(scene)
            pointed = self.filter.point_and_select(R_WG, p_WG, c.grasp_depth, c.max_ray_distance,
                                                   self.pattern, self.order, self.hand_with_corridor,
                                                   ignore_ids, self._snaps)
            if pointed is None:
                return NO_SUGGESTION
            (t, p_WT, n_W, box), R_WA, p_WA, chosen = pointed
            hit = RayHit(t, p_WT, n_W, box, int(scene.ids[box]))
        else:
            hit = cast_ray(p_WG, R_WG[:, 2], scene, ignore_ids, c.max_ray_distance)
            if hit is None:
                return NO_SUGGESTION
        if hit.box_id == TABLE_ID:
            # Pointing at the table just past a block's edge keeps the block's suggestion, so the
            # ghost does not flicker off while the operator sweeps the ray across a block.
            # Measured across the table: the block's top is higher than the table by its height.
            last_hit = previous.diagnostics.hit
            moved = np.linalg.norm((hit.p_WT - last_hit.p_WT)[:2]) if last_hit else np.inf
            if (previous.kind != SuggestionKind.GRASP or moved >= c.table_hysteresis
                    or not self._still_sound(previous, scene, ignore_ids)):
                return Suggestion(diagnostics=SuggestionDiagnostics(hit=hit))
            # The same offer, its hit still the block's; this update made no reach checks (a kept
            # offer's would otherwise be counted again), only the collision check of `_still_sound`.
            kept = replace(previous.diagnostics, reach_checks=0, ik_calls=0,
                           compute_ms=(time.perf_counter() - start) * 1000)
            return replace(previous, diagnostics=kept)
        if self.fused_selection:
            poses = [] if chosen.best is None else [self._candidate_pose(R_WA, p_WA, chosen.best)]
            snapped = None if chosen.snap is None else snap_grasp(hit.box, scene, c.grasp_depth, chosen.snap)
            n_free, n_near = chosen.n_free, chosen.n_near
        else:
            self.filter.set_scene(scene)
            R_WA, p_WA = grasp_anchor(hit, R_WG, c.grasp_depth)
            poses, snapped, n_free, n_near = self._select(hit, R_WA, p_WA, scene, ignore_ids)
        if snapped is not None:
            poses.insert(0, snapped)
        best, q, checks, ik_calls = (0, None, 0, 0) if poses else (None, None, 0, 0)
        if poses and self.reach is not None:
            best, q, checks, ik_calls = first_reachable(self.reach, poses, self._reach_scene(scene), q_seed,
                                                        c.standoff)
        diagnostics = SuggestionDiagnostics(
            hit=hit, R_WA=R_WA, p_WA=p_WA, n_candidates=len(self.pattern), n_free=n_free, n_near=n_near,
            compute_ms=(time.perf_counter() - start) * 1000, reach_checks=checks, ik_calls=ik_calls,
            unreachable=best is None and bool(poses))
        if best is None:
            return Suggestion(diagnostics=diagnostics)
        R_WG_best, p_WG_best = poses[best]
        return Suggestion(kind=SuggestionKind.GRASP, R_WG=R_WG_best, p_WG=p_WG_best,
                          snapped=snapped is not None and best == 0, target_id=hit.box_id,
                          standoff=c.standoff, q=q, diagnostics=diagnostics)

    def _candidate_pose(self, R_WA, p_WA, i: int):
        pattern = self.pattern
        return R_WA @ pattern.rotations[pattern.rotation_index[i]], p_WA + R_WA @ pattern.positions[i]

    def _select(self, hit: RayHit, R_WA, p_WA, scene: Boxes, ignore_ids):
        """The best free candidates (as many as the reach check may try) and the snap pose, from
        the filter's verdicts: (poses, snap pose or None, free count, near count)."""
        colliding, n_near = self.filter.collides_pattern(R_WA, p_WA, self.pattern, self.hand_with_corridor,
                                                         ignore_ids, return_near_count=True)
        n_free = int(np.count_nonzero(~colliding))
        free = self.order[~self._verdict(colliding)[self.order]]  # nearest first
        count = min(len(free), 1 if self.reach is None else self.max_reach_checks)
        poses = [self._candidate_pose(R_WA, p_WA, i) for i in free[:count]]
        snapped = self._snap(hit.box, scene, ignore_ids, poses[0] if poses else (R_WA, p_WA))
        return poses, snapped, n_free, n_near

    def _still_sound(self, previous: Suggestion, scene: Boxes, ignore_ids) -> bool:
        """Whether a grasp offered in an earlier update still holds in `scene`: its block has not
        moved (the point it was offered at still lies on the same face, within `kept_offset`, that
        face turned by under `kept_tilt_deg`) and its hand and approach corridor are still free.
        The Assistance keeps driving to the suggestion on offer, so a stale one must not stay."""
        c = self.config
        hit = previous.diagnostics.hit
        index = np.flatnonzero(scene.ids == previous.target_id)
        if len(index) == 0:
            return False
        R_WB, p_WB, h = scene.rotations[index[0]], scene.centers[index[0]], scene.half_extents[index[0]]
        n_B = R_WB.T @ hit.n_W
        axis = int(np.argmax(np.abs(n_B)))
        p_B = R_WB.T @ (hit.p_WT - p_WB)
        in_plane = np.arange(3) != axis
        on_face = (abs(n_B[axis]) >= np.cos(np.deg2rad(c.kept_tilt_deg))
                   and abs(np.sign(n_B[axis]) * p_B[axis] - h[axis]) <= c.kept_offset
                   and np.all(np.abs(p_B[in_plane]) <= h[in_plane] + c.kept_offset))
        if not on_face:
            return False
        self.filter.set_scene(scene)
        pose = CandidatePoses(previous.R_WG[None], previous.p_WG[None])
        return not self._verdict(self.filter.collides(pose, self.hand_with_corridor, ignore_ids))[0]

    def _verdict(self, colliding: np.ndarray) -> np.ndarray:
        """The filter's verdicts, or none colliding with `filter_collisions` off."""
        return colliding if self.filter_collisions else np.zeros_like(colliding)

    def _reach_scene(self, scene: Boxes) -> Boxes | None:
        """The scene the reach check tests the arm against; None (IK only) with the filter off."""
        return scene if self.filter_collisions else None

    def _snap(self, box: int, scene: Boxes, ignore_ids, reference):
        """The feasible axis-aligned grasp of the hit block nearest `reference`, if within reach."""
        c = self.config
        snaps = snap_grasps(box, scene, c.grasp_depth)
        d = pose_distances(snaps.rotations, snaps.positions, *reference, c.beta)
        near = np.flatnonzero(d < c.snap_distance)
        if len(near) == 0:
            return None
        near = near[np.argsort(d[near], kind="stable")]
        candidates = CandidatePoses(snaps.rotations[near], snaps.positions[near])
        colliding = self._verdict(self.filter.collides(candidates, self.hand_with_corridor, ignore_ids))
        if np.all(colliding):
            return None
        k = near[int(np.argmin(colliding))]  # the first free one, nearest first
        return snaps.rotations[k], snaps.positions[k]

