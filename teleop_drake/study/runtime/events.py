"""Automatic labels for a trial: the events the paper's authors coded by hand (its Appendix B),
detected from simulation state, plus task success.

`EventDetector.update(memory, observation)` is called at a fixed rate (the trial log's) and returns
the detector's new memory and the events that happened since the last call, each a dict
`{"t", "code", "block", ...evidence}` whose evidence says why it fired (heights, supports,
distances), so a surprising label can be checked. The detector itself holds only the task and the
blocks; its memory (`DetectorMemory`) belongs to the caller, e.g. a System's state in a Context.

Codes: pickt / picko (a pick that lifted a task block / another block), erair (the fingers closed
on nothing), release (opened while the block was supported) / drop (opened in the air), place (the
released block came to rest and stayed 1 s), erpmi (a place meant for a block or tower that ended
off it without touching it), erfal (one that touched it but fell off), erpop (the block slipped
out of the closed gripper in free space), ercon (it was lost while touching the scene), erkno (a
block resting on another was knocked off while nobody held it), tower (a tower of the task's
height in one colour stood still for 1 s), success (every tower the task asks for stands), and
from the assistance: assist_on / assist_off, suggestion (a new target offered), snap.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from teleop_drake.assist.collision.reference import obbs_within
from teleop_drake.robot.geometry import HELD_OPENING, PAD_REGION

# Held: see panda_geometry.HELD_OPENING and PAD_REGION; below the lower opening the fingers
# shut on air.
LIFT = 0.01  # m above its height at the grasp: the pick succeeded
REST_SPEED = 0.01  # m/s: a block slower than this is at rest
STACK_GAP = 0.006  # m between a block's bottom and a support's top for "resting on it"
TOUCH_GAP = 0.003  # m: boxes closer than this touch
STABLE_TIME = 1.0  # s a place or a tower must stand still
SETTLE_TIMEOUT = 4.0  # s after a release: judge the outcome whatever its state
LOSS_TIME = 0.1  # s the block must be gone from the closed fingers to count as lost
INTENT_MARGIN = 0.02  # m: released over a block's top face (widened by this) = meant for it


@dataclass(frozen=True)
class TaskSpec:
    """Towers to build: one per colour in `colors`, each `height` blocks of that colour."""

    colors: tuple[str, ...] = ("blue", "pink")
    height: int = 3


STACKING = TaskSpec(colors=("blue", "pink"), height=3)  # the trial
WARMUP = TaskSpec(colors=("blue",), height=3)  # the single-stack warm-up


@dataclass(frozen=True)
class BlockInfo:
    name: str
    color: str
    half_extents: np.ndarray  # along the block's own axes


@dataclass
class Observation:
    """What the detector sees at one instant (all in the world frame W)."""

    t: float
    p_WB: np.ndarray  # (n, 3) block centres
    R_WB: np.ndarray  # (n, 3, 3) block orientations
    speed: np.ndarray  # (n,) block linear speeds, m/s
    R_WG: np.ndarray  # gripper orientation
    p_WG: np.ndarray  # gripper position
    finger_opening: float  # m per finger
    closed: bool  # gripper commanded closed
    assist_engaged: bool = False
    suggestion_target: int = -1  # block offered (-1: none, or the table)
    suggestion_valid: bool = False
    suggestion_snapped: bool = False
    suggestion_kind: str = ""


@dataclass
class _Pending:
    """A released block whose outcome is not judged yet."""

    block: int
    t_release: float
    intended: int | None  # the block it was released over, if any
    touched_intended: bool = False
    rest_since: float | None = None


@dataclass
class DetectorMemory:
    """What the detector remembers between observations. `EventDetector.update` never changes the
    one it is given: it returns a changed copy, so a memory held in a Context is never shared."""

    closed: bool = False
    assist: bool = False
    held: int | None = None
    held_since_z: float = 0.0  # the held block's bottom height when grasped
    picked: bool = False  # the held block has lifted
    shut_reported: bool = False
    missing_since: float | None = None
    touching: bool = False  # the held block touched the scene in the last update
    pending: list[_Pending] = field(default_factory=list)
    rested_on: dict[int, int] = field(default_factory=dict)  # block -> block it rests on
    towers_since: dict[str, float] = field(default_factory=dict)
    towers_done: set[str] = field(default_factory=set)
    suggestion: tuple = (False, -1, False)
    success: bool = False


class EventDetector:
    """Turns a stream of Observations into labelled events (see the module docstring)."""

    def __init__(self, blocks: list[BlockInfo], task: TaskSpec = STACKING, table_z: float = 0.0):
        self.blocks = blocks
        self.task = task
        self.table_z = table_z
        self.h = np.array([b.half_extents for b in blocks], dtype=float)

    # Geometry of one observation -------------------------------------------------------------
    def _vertical_half(self, R_WB) -> np.ndarray:
        """Half height of each block in the world (its extent along z)."""
        return np.einsum("nk,nk->n", np.abs(R_WB[:, 2, :]), self.h)

    def supports(self, obs: Observation) -> np.ndarray:
        """For each block: the block it rests on (>= 0), -1 for the table, -2 for neither."""
        n = len(self.blocks)
        half_z = self._vertical_half(obs.R_WB)
        bottom, top = obs.p_WB[:, 2] - half_z, obs.p_WB[:, 2] + half_z
        result = np.full(n, -2)
        result[bottom < self.table_z + STACK_GAP] = -1
        for i in np.flatnonzero(result == -2):
            gap = bottom[i] - top
            candidates = np.flatnonzero((np.abs(gap) < STACK_GAP) & (np.arange(n) != i))
            for j in candidates:
                if self._over_top_face(obs, i, j, margin=0.0):
                    result[i] = j
                    break
        return result

    def _over_top_face(self, obs: Observation, i: int, j: int, margin: float) -> bool:
        """Whether block i's centre is above block j's top face (widened by `margin`)."""
        d = obs.R_WB[j].T @ (obs.p_WB[i] - obs.p_WB[j])
        up = int(np.argmax(np.abs(obs.R_WB[j][2, :])))
        across = [a for a in range(3) if a != up]
        return bool(np.all(np.abs(d[across]) <= self.h[j][across] + margin))

    def held_block(self, obs: Observation) -> int | None:
        """The block between the closed fingers, or None."""
        if not (obs.closed and HELD_OPENING[0] < obs.finger_opening < HELD_OPENING[1]):
            return None
        p_GB = (obs.p_WB - obs.p_WG) @ obs.R_WG
        between = np.flatnonzero(np.all(np.abs(p_GB) < PAD_REGION, axis=1))
        if len(between) == 0:
            return None
        return int(between[np.argmin(np.linalg.norm(p_GB[between], axis=1))])

    def _touching(self, obs: Observation, i: int, others) -> np.ndarray:
        """Which of `others` (block indices) block i touches, or -1 for the table."""
        others = np.asarray([k for k in others if k != i], dtype=int)
        if len(others) == 0:
            return others
        near = obbs_within(obs.p_WB[i], obs.R_WB[i], self.h[i], obs.p_WB[others], obs.R_WB[others],
                           self.h[others], TOUCH_GAP)
        return others[near]

    def _on_table(self, obs: Observation, i: int) -> bool:
        return bool(obs.p_WB[i, 2] - self._vertical_half(obs.R_WB[i:i + 1])[0]
                    < self.table_z + TOUCH_GAP)

    # The update --------------------------------------------------------------------------------
    def update(self, memory: DetectorMemory, obs: Observation) -> tuple[DetectorMemory, list[dict]]:
        """The memory after `obs` (a new object; `memory` is left as it was) and the events."""
        s = copy.deepcopy(memory)
        events: list[dict] = []

        def emit(code: str, block: int | None = None, **data):
            name = None if block is None else self.blocks[block].name
            events.append({"t": round(float(obs.t), 4), "code": code, "block": name, **data})

        supports = self.supports(obs)
        self._assistance_events(s, obs, emit)
        self._gripper_events(s, obs, supports, emit)
        self._pending_events(s, obs, supports, emit)
        self._knock_events(s, obs, supports, emit)
        self._tower_events(s, obs, supports, emit)
        return s, events

    def _assistance_events(self, s: DetectorMemory, obs: Observation, emit) -> None:
        if obs.assist_engaged != s.assist:
            emit("assist_on" if obs.assist_engaged else "assist_off")
            s.assist = obs.assist_engaged
        now = (obs.suggestion_valid, obs.suggestion_target, obs.suggestion_snapped)
        if obs.suggestion_valid:
            target = obs.suggestion_target if obs.suggestion_target >= 0 else None
            if not s.suggestion[0] or s.suggestion[1] != obs.suggestion_target:
                emit("suggestion", target, kind=obs.suggestion_kind, snapped=obs.suggestion_snapped)
            if obs.suggestion_snapped and not (s.suggestion[0] and s.suggestion[2]):
                emit("snap", target, kind=obs.suggestion_kind)
        s.suggestion = now

    def _gripper_events(self, s: DetectorMemory, obs: Observation, supports, emit) -> None:
        half_z = self._vertical_half(obs.R_WB)
        bottom = obs.p_WB[:, 2] - half_z
        if obs.closed and not s.closed:  # a new grasp attempt
            s.shut_reported, s.held, s.picked, s.missing_since = False, None, False, None
        if obs.closed:
            held = self.held_block(obs)
            if s.held is None and held is not None:
                s.held, s.held_since_z = held, float(bottom[held])
            if s.held is None and obs.finger_opening <= HELD_OPENING[0] and not s.shut_reported:
                emit("erair", opening=round(float(obs.finger_opening), 4))
                s.shut_reported = True
            if s.held is not None and not s.picked and held == s.held \
                    and bottom[s.held] > s.held_since_z + LIFT:
                s.picked = True
                code = "pickt" if self.blocks[s.held].color in self.task.colors else "picko"
                emit(code, s.held, lift=round(float(bottom[s.held] - s.held_since_z), 4))
            if s.picked:
                self._loss_events(s, obs, held, emit)
        elif s.closed:  # opened
            if s.picked and s.held is not None:
                self._released(s, obs, s.held, supports, emit)
            s.held, s.picked, s.missing_since = None, False, None
        s.closed = obs.closed

    def _loss_events(self, s: DetectorMemory, obs: Observation, held: int | None, emit) -> None:
        """The picked block left the closed fingers: slipped (erpop) or lost in contact (ercon)."""
        if held == s.held:
            s.missing_since = None
            others = range(len(self.blocks))
            s.touching = bool(len(self._touching(obs, s.held, others))) or self._on_table(obs, s.held)
            return
        if s.missing_since is None:
            s.missing_since = obs.t
            return
        if obs.t - s.missing_since >= LOSS_TIME:
            emit("ercon" if s.touching else "erpop", s.held,
                 gripper_to_block=round(float(np.linalg.norm(obs.p_WB[s.held] - obs.p_WG)), 4))
            s.pending.append(_Pending(s.held, obs.t, None))
            s.held, s.picked, s.missing_since = None, False, None

    def _released(self, s: DetectorMemory, obs: Observation, block: int, supports, emit) -> None:
        supported = supports[block] != -2
        height = obs.p_WB[block, 2] - self._vertical_half(obs.R_WB[block:block + 1])[0]
        emit("release" if supported else "drop", block, bottom=round(float(height), 4),
             support=self._support_name(supports[block]))
        intended = None
        for j in range(len(self.blocks)):
            if j != block and self._over_top_face(obs, block, j, INTENT_MARGIN):
                top_j = obs.p_WB[j, 2] + self._vertical_half(obs.R_WB[j:j + 1])[0]
                if top_j < height + STACK_GAP:  # j is below it, not beside it
                    intended = j if intended is None or top_j > obs.p_WB[intended, 2] else intended
        s.pending.append(_Pending(block, obs.t, intended))

    def _support_name(self, support: int) -> str | None:
        return {-1: "table", -2: None}.get(int(support), self.blocks[int(support)].name
                                           if support >= 0 else None)

    def _tower_of(self, supports, j: int) -> list[int]:
        """Block j and the blocks under it down to the table (j first), or [] if not grounded."""
        chain, k = [j], j
        while supports[k] >= 0 and len(chain) <= len(supports):
            k = int(supports[k])
            chain.append(k)
        return chain if supports[k] == -1 else []

    def _pending_events(self, s: DetectorMemory, obs: Observation, supports, emit) -> None:
        for p in list(s.pending):
            b = p.block
            if p.intended is not None and p.intended in self._touching(obs, b, [p.intended]):
                p.touched_intended = True
            if s.held == b:  # grasped again before it settled
                s.pending.remove(p)
                continue
            at_rest = obs.speed[b] < REST_SPEED
            p.rest_since = (p.rest_since if p.rest_since is not None else obs.t) if at_rest else None
            stable = p.rest_since is not None and obs.t - p.rest_since >= STABLE_TIME
            if not stable and obs.t - p.t_release < SETTLE_TIMEOUT:
                continue
            s.pending.remove(p)
            on = int(supports[b])
            if p.intended is not None and on != p.intended:
                emit("erfal" if p.touched_intended else "erpmi", b,
                     meant_for=self.blocks[p.intended].name, support=self._support_name(on))
            elif on != -2 and stable:
                tower = self._tower_of(supports, b)
                emit("place", b, support=self._support_name(on), tower_height=len(tower))
                if on >= 0:
                    s.rested_on[b] = on

    def _knock_events(self, s: DetectorMemory, obs: Observation, supports, emit) -> None:
        """A block that rested on another and now does not, with nobody holding or placing it."""
        pending = {p.block for p in s.pending}
        for i in range(len(self.blocks)):
            if i == s.held or i in pending:
                s.rested_on.pop(i, None)
                continue
            on = int(supports[i])
            if obs.speed[i] < REST_SPEED and on >= 0:
                s.rested_on[i] = on
            elif i in s.rested_on and on != s.rested_on[i] and obs.speed[i] >= REST_SPEED:
                was_on = s.rested_on.pop(i)
                emit("erkno", i, was_on=self.blocks[was_on].name, support=self._support_name(on))

    def _tower_events(self, s: DetectorMemory, obs: Observation, supports, emit) -> None:
        for color in self.task.colors:
            if color in s.towers_done:
                continue
            if self._tower_standing(s, obs, supports, color):
                since = s.towers_since.setdefault(color, obs.t)
                if obs.t - since >= STABLE_TIME:
                    s.towers_done.add(color)
                    emit("tower", None, color=color, height=self.task.height)
            else:
                s.towers_since.pop(color, None)
        if not s.success and s.towers_done >= set(self.task.colors):
            s.success = True
            emit("success", None, towers=list(self.task.colors))

    def _tower_standing(self, s: DetectorMemory, obs: Observation, supports, color: str) -> bool:
        """A chain of at least `height` blocks of `color` standing on the table, all still, none
        held."""
        for top in range(len(self.blocks)):
            chain = self._tower_of(supports, top)
            if len(chain) >= self.task.height and s.held not in chain \
                    and all(self.blocks[k].color == color for k in chain) \
                    and all(obs.speed[k] < REST_SPEED for k in chain):
                return True
        return False
