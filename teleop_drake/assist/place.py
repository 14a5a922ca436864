"""Explicit placement assistance as plain functions: the held object's support facet, the
placement anchor, a placement sampler with a support check, and snapping onto block tops.

Frames: O is the held object (a block), F its support facet frame (origin at the facet's centre,
z_F along the facet's outward normal, which points down onto the support at placement), G the
gripper. A placement is a pose X_WF with z_F = -n_t (the facet lies on the target surface); the
gripper then goes to X_WG = X_WF X_FG. Candidates are X_WF X_FC with the pattern's yaws about z_F
and offsets in the support plane; the hand and the object, expressed in F, are checked together.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from teleop_drake.assist.candidates import PatternConfig, make_pattern
from teleop_drake.assist.collision.hand import SweptBoxes, panda_hand_boxes
from teleop_drake.assist.collision.types import Boxes, CandidatePoses
from teleop_drake.assist.grasp import first_reachable, pattern_distances, pose_distances
from teleop_drake.assist.pointing import cast_ray
from teleop_drake.frames import BETA, nearest_frame_with_z
from teleop_drake.messages import (
    NO_SUGGESTION,
    TABLE_ID,
    Held,
    Suggestion,
    SuggestionDiagnostics,
    SuggestionKind,
)


def default_placement_pattern() -> PatternConfig:
    # 15 yaws about the support normal x 469 positions (12 hexagonal rings, 4 mm apart, to 4.8 cm):
    # 7035 placements, about the grasp search's 7125. No tilts: blocks rest flat.
    return PatternConfig(yaw_count=15, tilt_cones_deg=[], ring_radii=[0.004 * k for k in range(1, 13)],
                         depths=[0.0])


@dataclass
class PlaceConfig:
    # How far above the support the object is placed (it then settles).
    clearance: float = field(default=0.002, metadata={"range": "[0, 0.05] m"})
    # Above the placement, along the support normal, where assist starts.
    standoff: float = field(default=0.10, metadata={"range": "(0, 0.5] m"})
    # How far the object's centre must lie inside the support face.
    support_margin: float = field(default=0.006, metadata={"range": "[0, 0.05] m"})
    # A face supports placements only when its outward normal lies this near straight up (as the
    # implicit planner's `support_tilt_deg`): a block placed against a side face falls.
    support_tilt_deg: float = field(default=10.0, metadata={"range": "[0, 90) deg"})
    snap_distance: float = field(default=0.05, metadata={"range": "[0, 1] m"})
    hand_margin: float = field(default=0.002, metadata={"range": "[0, 0.02] m"})
    beta: float = field(default=BETA, metadata={"range": "(0, 1] m"})
    max_ray_distance: float = field(default=1.5, metadata={"range": "(0, 10] m"})
    pattern: PatternConfig = field(default_factory=default_placement_pattern)


def support_facet(R_WO: np.ndarray) -> tuple[int, float]:
    """The face of a box whose outward normal points most nearly down (the one it rests on)."""
    axis = int(np.argmax(np.abs(R_WO[2])))
    return axis, float(-np.sign(R_WO[2, axis]))


def facet_frame(held: Held, half_extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X_OF: the facet frame in the object frame (z_F = the facet's outward normal)."""
    n_O = np.zeros(3)
    n_O[held.facet_axis] = held.facet_sign
    R_OF = nearest_frame_with_z(n_O, np.eye(3))
    return R_OF, n_O * half_extents[held.facet_axis]


class PlacementPlanner:
    """`suggest` runs one placement update for a held block: placements on level faces only (the
    hit face within `support_tilt_deg` of level), their object centred over that face, the hand and
    the object free along the whole approach. With a `reach` checker, the offered placement's
    gripper pose and standoff are reachable (see GraspPlanner). `filter_collisions` False (the
    study's negative control): the collision verdicts are ignored as in GraspPlanner; the support
    check still holds (a block placed off an edge falls, whatever the filter says)."""

    def __init__(self, collision_filter, config: PlaceConfig | None = None, reach=None,
                 max_reach_checks: int = 6, filter_collisions: bool = True):
        self.config = config or PlaceConfig()
        self.filter = collision_filter
        self.filter_collisions = filter_collisions
        self.reach = reach
        self.max_reach_checks = max_reach_checks
        self.pattern = make_pattern(self.config.pattern)
        d = pattern_distances(self.pattern, self.config.beta)
        self.order = np.argsort(d, kind="stable")

    def assembly(self, held: Held, half_extents) -> tuple[SweptBoxes, np.ndarray, np.ndarray]:
        """The hand and the object as boxes in F, swept back along -z_F (the approach) to the
        standoff, exactly (the hand's boxes lie along G, which is tilted in F as the object sits
        in the fingers, so stretching them along their own axes would not be the approach); and
        X_FG, the gripper in the facet frame."""
        # The hand closed on the object: each finger at the object's half width along y_G.
        opening = float((np.abs(held.R_GO) @ half_extents)[1])
        hand = panda_hand_boxes(opening, self.config.hand_margin)
        R_OF, p_OF = facet_frame(held, half_extents)
        R_GF = held.R_GO @ R_OF
        p_GF = held.R_GO @ p_OF + held.p_GO
        R_FG, p_FG = R_GF.T, -R_GF.T @ p_GF
        centers = np.vstack([hand.centers @ R_FG.T + p_FG, -R_OF.T @ p_OF])
        rotations = np.concatenate([np.einsum("ij,kjl->kil", R_FG, hand.rotations), R_OF.T[None]])
        half = np.vstack([hand.half_extents, half_extents])
        ids = np.append(hand.ids, 3)  # 0-2: palm and fingers, 3: the held object
        boxes = SweptBoxes(centers, rotations, half, ids, sweep=np.array([0.0, 0.0, -self.config.standoff]))
        return boxes, R_FG, p_FG

    def suggest(self, held: Held, R_WG, p_WG, scene: Boxes, q_seed=None) -> Suggestion:
        start = time.perf_counter()
        c = self.config
        half = scene.half_extents[held.box]
        ignore = (int(scene.ids[held.box]),)
        # The ray leaves the gripper along its approach axis, past the held object.
        hit = cast_ray(p_WG, R_WG[:, 2], scene, ignore, c.max_ray_distance)
        if hit is None:
            return NO_SUGGESTION
        if hit.n_W[2] < np.cos(np.deg2rad(c.support_tilt_deg)):
            # A side face (or an underside) holds nothing up: no placement against it.
            return Suggestion(diagnostics=SuggestionDiagnostics(hit=hit))
        boxes, R_FG, p_FG = self.assembly(held, half)
        # The anchor: facet on the target point, facet normal against the surface normal, the yaw
        # about it nearest the object's current orientation, `clearance` above the surface.
        R_WO = R_WG @ held.R_GO
        R_OF, p_OF = facet_frame(held, half)
        R_WF = nearest_frame_with_z(-hit.n_W, R_WO @ R_OF)
        p_WF = hit.p_WT + c.clearance * hit.n_W
        self.filter.set_scene(scene)
        colliding, n_near = self.filter.collides_pattern(R_WF, p_WF, self.pattern, boxes, ignore,
                                                         return_near_count=True)
        supported = self._supported(R_WF, p_WF, R_OF, p_OF, hit.box, scene)
        n_free = int(np.count_nonzero(~colliding & supported))
        if not self.filter_collisions:
            colliding = np.zeros_like(colliding)
        ok = self.order[~colliding[self.order] & supported[self.order]]  # nearest first
        count = min(len(ok), 1 if self.reach is None else self.max_reach_checks)
        frames = [(R_WF @ self.pattern.rotations[self.pattern.rotation_index[i]],
                   p_WF + R_WF @ self.pattern.positions[i]) for i in ok[:count]]
        snapped = self._snap(hit, scene, boxes, ignore, R_OF, p_OF,
                             frames[0] if frames else (R_WF, p_WF))
        if snapped is not None:
            frames.insert(0, snapped)
        best, q, checks, ik_calls = (0, None, 0, 0) if frames else (None, None, 0, 0)
        if frames and self.reach is not None:
            grippers = [(R @ R_FG, R @ p_FG + p) for R, p in frames]
            # With the filter off, IK only: no arm collision check either (scene None).
            best, q, checks, ik_calls = first_reachable(self.reach, grippers,
                                                        scene if self.filter_collisions else None,
                                                        q_seed, c.standoff, approach_W=-hit.n_W,
                                                        held_ids=ignore)
        diagnostics = SuggestionDiagnostics(
            hit=hit, R_WA=R_WF, p_WA=p_WF, n_candidates=len(self.pattern), n_free=n_free, n_near=n_near,
            compute_ms=(time.perf_counter() - start) * 1000, reach_checks=checks, ik_calls=ik_calls,
            unreachable=best is None and bool(frames))
        if best is None:
            return Suggestion(diagnostics=diagnostics)
        R_WF_best, p_WF_best = frames[best]
        R_WO_best = R_WF_best @ R_OF.T
        return Suggestion(kind=SuggestionKind.PLACE, R_WG=R_WF_best @ R_FG, p_WG=R_WF_best @ p_FG + p_WF_best,
                          snapped=snapped is not None and best == 0, target_id=hit.box_id,
                          approach_W=-hit.n_W, standoff=c.standoff, R_WO=R_WO_best,
                          p_WO=p_WF_best - R_WO_best @ p_OF, held_id=int(scene.ids[held.box]), q=q,
                          diagnostics=diagnostics)

    def _supported(self, R_WF, p_WF, R_OF, p_OF, support: int, scene: Boxes) -> np.ndarray:
        """Whether each candidate's object centre lies over the support face (by the margin), so a
        block placed on the edge of a tower is not offered. The table supports everywhere on it.
        The support face is the hit one, which `suggest` has found level: the box axis along its
        normal is the one nearest z_F."""
        R_FC = self.pattern.rotations[self.pattern.rotation_index]  # (n, 3, 3)
        p_FO = -R_OF.T @ p_OF  # the object's centre in F
        centres = p_WF + (self.pattern.positions + R_FC @ p_FO) @ R_WF.T
        R_WS, c_S, h_S = scene.rotations[support], scene.centers[support], scene.half_extents[support]
        p_S = (centres - c_S) @ R_WS  # in the support box's frame
        normal_axis = int(np.argmax(np.abs(R_WS.T @ R_WF[:, 2])))
        inside = np.abs(p_S) <= h_S - self.config.support_margin
        inside[:, normal_axis] = True
        return inside.all(axis=1)

    def _snap(self, hit, scene: Boxes, boxes: Boxes, ignore, R_OF, p_OF, reference):
        """Axis-aligned placements centred on the hit block's face (towers), or on the table at the
        hit point aligned with the world axes, if one is feasible within `snap_distance`."""
        c = self.config
        if hit.box_id == TABLE_ID:
            R_WS, c_S = np.eye(3), hit.p_WT
        else:
            R_WS, c_S = scene.rotations[hit.box], scene.centers[hit.box]
        # Frames with z = -n_t and x along each support axis lying in the face: 4 yaws.
        z = -hit.n_W
        in_face = [R_WS[:, a] for a in range(3) if abs(R_WS[:, a] @ z) < 0.5]
        rotations = []
        for x in in_face:
            for s in (1.0, -1.0):
                rotations.append(np.column_stack([s * x, np.cross(z, s * x), z]))
        if not rotations:
            return None
        rotations = np.array(rotations)
        # Centred: on the face centre (blocks) or the hit point (table), `clearance` above it.
        face_centre = c_S + (hit.p_WT - c_S) @ hit.n_W * hit.n_W if hit.box_id != TABLE_ID else c_S
        p = np.repeat((face_centre + c.clearance * hit.n_W)[None], len(rotations), axis=0)
        d = pose_distances(rotations, p, *reference, c.beta)
        near = np.flatnonzero(d < c.snap_distance)
        if len(near) == 0:
            return None
        near = near[np.argsort(d[near], kind="stable")]
        colliding = self.filter.collides(CandidatePoses(rotations[near], p[near]), boxes, ignore)
        if not self.filter_collisions:
            colliding = np.zeros_like(colliding)
        if np.all(colliding):
            return None
        k = near[int(np.argmin(colliding))]
        return rotations[k], p[k]
