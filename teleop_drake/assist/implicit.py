"""Implicit, inference-based assistance (the study's `imp` condition, after Dragan & Srinivasa).

    goals G    = the snap set: the 24 axis-aligned grasps of every block while empty-handed, the
                 axis-aligned placements of the held block (on each block's top face, on a grid
                 over the table) while holding one
    free goals = G through the same hand (and held block) vs scene collision filter as the explicit
                 planners use
    scores     = P(G | S->U) ∝ exp(-C(S->U) - C(U->G)) / exp(-C(S->G)) · exp(-d(U, G)),
                 C(X->Y) = d(X, Y)^2, d the pose distance of the project (beta in frames.py)
    offer      = the most probable free goal (the first reachable of the best few with `reach`)

S is the gripper pose at the start of the current motion window, U the current one. The window
restarts (S := U) at the first update, when the held state changes (pick, release), and while the
operator has given no input for `reset_after` seconds. The planner keeps no window itself: each
update takes the current `MotionWindow` and returns the next (the Assistance keeps it in its
Context), so one planner serves any number of contexts.

No Drake systems here: `teleop_drake.assist.system` adapts this to the diagram.
"""

# No `from __future__ import annotations`: yaml_load_typed reads the config field types at run time.

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from teleop_drake.assist.collision.hand import panda_hand_boxes, swept_back
from teleop_drake.assist.collision.types import Boxes, CandidatePoses
from teleop_drake.assist.grasp import R_BG_SNAP, SNAP_FACE_AXIS, GraspConfig, first_reachable, pose_distances
from teleop_drake.assist.place import PlaceConfig, PlacementPlanner, facet_frame
from teleop_drake.frames import BETA
from teleop_drake.messages import (
    NO_SUGGESTION,
    TABLE_ID,
    Held,
    Suggestion,
    SuggestionDiagnostics,
    SuggestionKind,
)


@dataclass
class ImplicitConfig:
    reset_after: float = 2.0  # s without input after which the motion window restarts at U
    input_threshold: float = 0.01  # |twist| (normalised device units) that counts as input
    beta: float = BETA
    max_reach_checks: int = 6  # with `reach`: the best goals checked, in score order
    table_spacing: float = 0.05  # m between table placements (a grid aligned with the world axes)
    table_reach: list[float] = field(default_factory=lambda: [0.25, 0.75])  # m, radii from the base
    support_tilt_deg: float = 10.0  # a block's top face supports placements when this near level


@dataclass(frozen=True)
class MotionWindow:
    """What the implicit planner remembers between updates: the pose S the current motion window
    started at (None before the first update), the time of the last input or of the window's start,
    and the box held when it started (None: empty-handed). The arrays are read-only."""

    R_WS: np.ndarray | None = None
    p_WS: np.ndarray | None = None
    last_input: float = 0.0
    held_box: int | None = None

    @property
    def started(self) -> bool:
        return self.R_WS is not None


def _read_only(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Goals:
    """A goal set. Row i: the gripper pose (R_WG, p_WG), the block it grasps or the support it
    places on (`target_ids`, TABLE_ID for the table), and the pose the collision filter checks
    (`R_WC`, `p_WC`: the gripper itself for grasps, the held block's facet frame for placements).
    Placements also carry the held block's pose there (R_WO, p_WO) and the approach direction."""

    kind: str  # "grasp" or "place"
    R_WG: np.ndarray  # (n, 3, 3)
    p_WG: np.ndarray  # (n, 3)
    target_ids: np.ndarray  # (n,)
    R_WC: np.ndarray
    p_WC: np.ndarray
    R_WO: np.ndarray | None = None
    p_WO: np.ndarray | None = None
    approach_W: np.ndarray | None = None  # (n, 3), placements: down onto the support

    def __len__(self) -> int:
        return len(self.p_WG)


@dataclass(frozen=True)
class Inference:
    """One update's inference, for tests and logs. `log_scores` and `probabilities` cover every
    goal; collided goals get -inf and 0 (the probabilities are normalised over the free ones)."""

    goals: Goals
    free: np.ndarray  # (n,) bool
    log_scores: np.ndarray  # (n,)
    probabilities: np.ndarray  # (n,)
    best: int | None  # the offered goal's row, None when none
    R_WS: np.ndarray  # the window's start S
    p_WS: np.ndarray
    R_WU: np.ndarray  # the current pose U
    p_WU: np.ndarray


def goal_log_scores(R_WS, p_WS, R_WU, p_WU, R_WG, p_WG, beta: float = BETA) -> np.ndarray:
    """log of exp(-C(S->U) - C(U->G)) / exp(-C(S->G)) · exp(-d(U, G)) for goals (n, ...),
    C = d^2. Unnormalised: the C(S->U) term is common to all goals."""
    d_SU = pose_distances(np.asarray(R_WS)[None], np.asarray(p_WS)[None], R_WU, p_WU, beta)[0]
    d_UG = pose_distances(R_WG, p_WG, R_WU, p_WU, beta)
    d_SG = pose_distances(R_WG, p_WG, R_WS, p_WS, beta)
    return -d_SU**2 - d_UG**2 + d_SG**2 - d_UG


def goal_probabilities(log_scores: np.ndarray) -> np.ndarray:
    """Normalised exp(log_scores); -inf entries (excluded goals) get 0. All zero if all are -inf."""
    finite = np.isfinite(log_scores)
    p = np.zeros(len(log_scores))
    if finite.any():
        w = np.exp(log_scores[finite] - log_scores[finite].max())  # shifted: no overflow
        p[finite] = w / w.sum()
    return p


def grasp_goals(scene: Boxes, depth: float, exclude=()) -> Goals:
    """`snap_grasps` of every block (not the table, nor the boxes in `exclude`), all at once:
    24 per block, block after block."""
    blocks = np.flatnonzero((scene.ids != TABLE_ID) & ~np.isin(np.arange(len(scene)), exclude))
    R_WB, c, h = scene.rotations[blocks], scene.centers[blocks], scene.half_extents[blocks]
    R_WG = np.einsum("bij,kjl->bkil", R_WB, R_BG_SNAP).reshape(-1, 3, 3)
    # As snap_grasps: the gripper centre `depth` inside the face, p_B = -z_B (h_a - depth).
    p_BG = -R_BG_SNAP[None, :, :, 2] * (h[:, SNAP_FACE_AXIS] - depth)[:, :, None]  # (b, 24, 3)
    p_WG = (c[:, None] + np.einsum("bij,bkj->bki", R_WB, p_BG)).reshape(-1, 3)
    ids = np.repeat(scene.ids[blocks], len(R_BG_SNAP))
    return Goals("grasp", R_WG, p_WG, ids, R_WG, p_WG)


def _face_frames(R_WS: np.ndarray, up_axis: np.ndarray, up_sign: np.ndarray) -> np.ndarray:
    """(m, 4, 3, 3): for each box m, the 4 facet frames R_WF on its face along `up_axis[m]`
    (outward normal n = up_sign[m] times that axis): z_F = -n (into the face), x_F along +- each
    of the face's two other axes (the axis-aligned yaws of place.py's snap)."""
    m = np.arange(len(R_WS))
    others = np.array([[1, 2], [0, 2], [0, 1]])[up_axis]  # (m, 2)
    z = -up_sign[:, None] * R_WS[m, :, up_axis]  # (m, 3)
    in_face = np.stack([R_WS[m, :, others[:, 0]], R_WS[m, :, others[:, 1]]], axis=1)  # (m, 2, 3)
    x = np.stack([in_face[:, 0], -in_face[:, 0], in_face[:, 1], -in_face[:, 1]], axis=1)  # (m, 4, 3)
    z = np.broadcast_to(z[:, None], x.shape)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def support_faces(scene: Boxes, held_box: int, config: ImplicitConfig, clearance: float):
    """Facet frames (R_WF (n, 3, 3), p_WF (n, 3)) and support ids of the placements: centred on
    the top face of every block (but the held one) that lies within `support_tilt_deg` of level,
    and on the world-aligned grid over the table within `table_reach` of the robot base; all
    `clearance` above the surface."""
    blocks = np.flatnonzero(scene.ids != TABLE_ID)
    blocks = blocks[blocks != held_box]
    R_WS = scene.rotations[blocks]
    up = np.argmax(np.abs(R_WS[:, 2]), axis=1)  # the box axis nearest the world's z
    z_up = R_WS[np.arange(len(blocks)), 2, up]
    level = np.abs(z_up) >= np.cos(np.deg2rad(config.support_tilt_deg))
    blocks, R_WS, up, sign = blocks[level], R_WS[level], up[level], np.sign(z_up[level])
    R_WF = _face_frames(R_WS, up, sign).reshape(-1, 3, 3)
    # The face centre, `clearance` out along n = -z_F.
    depth = scene.half_extents[blocks, up] + clearance
    p_WF = np.repeat(scene.centers[blocks] - depth[:, None] * R_WF[::4, :, 2], 4, axis=0)
    ids = np.repeat(scene.ids[blocks], 4)
    points = table_grid(scene, config.table_spacing, config.table_reach)
    R_table = _face_frames(np.eye(3)[None], np.array([2]), np.array([1.0]))[0]
    R_WF = np.concatenate([R_WF, np.tile(R_table, (len(points), 1, 1))])
    p_WF = np.concatenate([p_WF, np.repeat(points + [0.0, 0.0, clearance], 4, axis=0)])
    return R_WF, p_WF, np.concatenate([ids, np.full(4 * len(points), TABLE_ID)]).astype(int)


def table_grid(scene: Boxes, spacing: float, reach) -> np.ndarray:
    """Points (k, 3) on the table's top face at world x, y multiples of `spacing` (a grid that does
    not move with anything), at horizontal radii `reach` from the robot base (the origin), a
    spacing inside the table's edge. The table is the box with id TABLE_ID, level."""
    table = np.flatnonzero(scene.ids == TABLE_ID)
    if len(table) == 0 or spacing <= 0:
        return np.zeros((0, 3))
    c, h = scene.centers[table[0]], scene.half_extents[table[0]]
    lo, hi = c[:2] - h[:2] + spacing / 2, c[:2] + h[:2] - spacing / 2
    x, y = (np.arange(np.ceil(a / spacing), np.floor(b / spacing) + 1) * spacing for a, b in zip(lo, hi))
    X, Y = np.meshgrid(x, y, indexing="ij")
    r = np.hypot(X, Y).ravel()
    keep = (r >= reach[0]) & (r <= reach[1])
    return np.column_stack([X.ravel()[keep], Y.ravel()[keep], np.full(keep.sum(), c[2] + h[2])])


class Step(NamedTuple):
    """One update of the implicit planner: the offer, the motion window to pass to the next
    update, and the inference behind the offer."""

    suggestion: Suggestion
    window: MotionWindow
    inference: Inference


class ImplicitPlanner:
    """Holds the goal models and the collision filter; `update` runs one step from a motion window
    to the next. Nothing on the planner changes after construction (its collision filter keeps
    device buffers and the scene last given, which every update sets before it asks).

    With a `reach` checker (assist/reach.py), the best `max_reach_checks` free goals are checked in
    score order and the first with collision-free IK for its pose and standoff is offered, with
    its joint configuration (as the explicit planners do)."""

    def __init__(self, collision_filter, grasp_config: GraspConfig | None = None,
                 place_config: PlaceConfig | None = None, reach=None,
                 config: ImplicitConfig | None = None):
        self.grasp_config = grasp_config or GraspConfig()
        self.place_config = place_config or PlaceConfig()
        self.config = config or ImplicitConfig()
        self.filter = collision_filter
        self.reach = reach
        g = self.grasp_config
        # The same checked volume as GraspPlanner: the open hand swept back to the standoff.
        self.hand_with_corridor = swept_back(panda_hand_boxes(g.finger_opening, g.hand_margin), g.standoff)
        self._placement = PlacementPlanner(collision_filter, self.place_config)  # for its assembly

    def track(self, window: MotionWindow, t: float, R_WG, p_WG, active: bool,
              held: Held | None) -> MotionWindow:
        """The motion window after the current pose U at time t: restarted at U on the first
        update, when the held block changes, and while idle for `reset_after` seconds."""
        held_box = None if held is None else held.box
        new_window = not window.started or held_box != window.held_box
        last_input = t if active or new_window else window.last_input
        # While idle past `reset_after`, S follows U: the window starts where input resumes.
        if new_window or t - last_input >= self.config.reset_after:
            return MotionWindow(_read_only(R_WG), _read_only(p_WG), last_input, held_box)
        return MotionWindow(window.R_WS, window.p_WS, last_input, held_box)

    def goals(self, scene: Boxes, held: Held | None) -> tuple[Goals, Boxes, tuple]:
        """The goal set for the held state, the boxes checked at each goal's `R_WC, p_WC`, and the
        scene ids they ignore."""
        if held is None:
            return grasp_goals(scene, self.grasp_config.grasp_depth), self.hand_with_corridor, ()
        half = scene.half_extents[held.box]
        boxes, R_FG, p_FG = self._placement.assembly(held, half)
        R_OF, p_OF = facet_frame(held, half)
        R_WF, p_WF, ids = support_faces(scene, held.box, self.config, self.place_config.clearance)
        R_WG = R_WF @ R_FG
        R_WO = R_WF @ R_OF.T
        goals = Goals("place", R_WG, p_WF + R_WF @ p_FG, ids, R_WF, p_WF, R_WO,
                      p_WF - R_WO @ p_OF, R_WF[:, :, 2])
        return goals, boxes, (int(scene.ids[held.box]),)

    def update(self, window: MotionWindow, t: float, R_WG, p_WG, active: bool, scene: Boxes,
               held: Held | None = None, q_seed=None) -> Step:
        """One step at time t from the current gripper pose (R_WG, p_WG) and the motion window so
        far: `active` says whether the operator gave input since the last update, `held` what the
        gripper holds."""
        start = time.perf_counter()
        window = self.track(window, t, R_WG, p_WG, active, held)
        goals, boxes, ignore = self.goals(scene, held)
        self.filter.set_scene(scene)
        colliding, n_near = self.filter.collides(CandidatePoses(goals.R_WC, goals.p_WC), boxes, ignore,
                                                 return_near_count=True)
        free = ~colliding
        log_scores = np.full(len(goals), -np.inf)
        log_scores[free] = goal_log_scores(window.R_WS, window.p_WS, R_WG, p_WG, goals.R_WG[free],
                                           goals.p_WG[free], self.config.beta)
        order = np.flatnonzero(free)[np.argsort(-log_scores[free], kind="stable")]
        best, q, checks, ik_calls = self._choose(goals, order, scene, ignore, q_seed)
        inference = Inference(goals, free, log_scores, goal_probabilities(log_scores), best,
                              window.R_WS, window.p_WS, np.array(R_WG, dtype=float),
                              np.array(p_WG, dtype=float))
        if best is None and len(order) == 0:
            return Step(NO_SUGGESTION, window, inference)
        # A placement's anchor is its facet frame, as the explicit planner's.
        anchor = {} if best is None or goals.kind == "grasp" else {"R_WA": goals.R_WC[best],
                                                                  "p_WA": goals.p_WC[best]}
        diagnostics = SuggestionDiagnostics(
            n_candidates=len(goals), n_free=len(order), n_near=n_near,
            compute_ms=(time.perf_counter() - start) * 1000, reach_checks=checks, ik_calls=ik_calls,
            unreachable=best is None, **anchor)
        if best is None:
            return Step(Suggestion(diagnostics=diagnostics), window, inference)
        return Step(self._suggestion(goals, best, scene, held, q, diagnostics), window, inference)

    def _choose(self, goals: Goals, order: np.ndarray, scene: Boxes, ignore, q_seed):
        """(row, q, checks, IK solves): the best free goal, or with `reach` the first reachable of
        the best few; (None, None, checks, solves) when none is."""
        if len(order) == 0:
            return None, None, 0, 0
        if self.reach is None:
            return int(order[0]), None, 0, 0
        top = order[: self.config.max_reach_checks]
        if goals.kind == "grasp":
            poses = [(goals.R_WG[i], goals.p_WG[i]) for i in top]
            k, q, checks, ik_calls = first_reachable(self.reach, poses, scene, q_seed,
                                                     self.grasp_config.standoff)
            return (None if k is None else int(top[k])), q, checks, ik_calls
        ik_calls = 0
        for k, i in enumerate(top):  # placements: each comes down along its own support normal
            found = self.reach.check(goals.R_WG[i], goals.p_WG[i], scene, q_seed,
                                     standoff=self.place_config.standoff,
                                     approach_W=goals.approach_W[i], held_ids=ignore)
            ik_calls += found.ik_calls
            if found.q is not None:
                return int(i), found.q, k + 1, ik_calls
        return None, None, len(top), ik_calls

    def _suggestion(self, goals: Goals, i: int, scene: Boxes, held, q, diagnostics) -> Suggestion:
        common = dict(R_WG=goals.R_WG[i], p_WG=goals.p_WG[i], snapped=True,
                      target_id=int(goals.target_ids[i]), q=q, diagnostics=diagnostics)
        if goals.kind == "grasp":
            return Suggestion(kind=SuggestionKind.GRASP, standoff=self.grasp_config.standoff, **common)
        return Suggestion(kind=SuggestionKind.PLACE, approach_W=goals.approach_W[i],
                          standoff=self.place_config.standoff, R_WO=goals.R_WO[i], p_WO=goals.p_WO[i],
                          held_id=int(scene.ids[held.box]), **common)
