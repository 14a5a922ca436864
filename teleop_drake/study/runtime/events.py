"""Automatic labels for a trial: the events the paper's authors coded by hand (its Appendix B),
detected from simulation state, plus task success.

`EventDetector.update(memory, observation)` is called at a fixed rate (the trial log's) and returns
the detector's new memory and the events that happened since the last call, each a dict
`{"t", "code", "block", ...evidence}` whose evidence says why it fired (heights, supports,
distances), so a surprising label can be checked. The detector itself holds only the task and the
blocks; its memory (`DetectorMemory`) belongs to the caller, e.g. a System's state in a Context.

Every code, the paper's wording (Appendix B) in quotes, then the rule this module applies. The
thresholds are the constants below; tests/corpus/ holds labelled episodes of each rule and its
near misses.

Pick attempts. An attempt starts when the gripper is commanded closed and ends when it opens. The
block is "held" while the fingers are neither open nor shut (`HELD_OPENING`) and its centre lies
between the pads (`PAD_REGION`); the attempt's block is the first block held once the fingers
stopped closing (their opening changed less than `FINGER_STOP` since the last update). An attempt
has at most one pick failure (erair or erpop) or loss (ercon): a block picked and then lost is one
pickt (or picko) and one erpop (or ercon), and the fingers shutting after the loss add nothing.

- pickt "Successful pick: task block." / picko "Successful pick: other block.": the attempt's block,
  still held, rose `LIFT` (1 cm) above its height when first held. pickt if its colour is one the
  task builds with, else picko.
- erair "Unsuccessful pick attempt, air grasp.": the fingers shut (opening at or below the lower
  `HELD_OPENING`) in an attempt that never held a block. Once per attempt.
- erpop "Unsuccessful pick attempt, pop or slip out of gripper.": the attempt's block left the
  closed fingers for `LOSS_TIME` (or before they opened) either before it was lifted 1 cm (it
  popped out as the fingers closed or slipped on the way up), or after, not touching the scene.
- ercon "Object lost from gripper due to contact with scene.": it left the fingers after the lift
  while it touched another block or the table (`TOUCH_GAP`) in the last update it was held.
  A lost block (erpop, ercon) is not released: it gets no outcome, and no place.

Releases. The gripper opens on a lifted block.

- release "Release with support." / drop "Drop (the block in the gripper).": release if, as the
  fingers open, the block's bottom is within `STACK_GAP` of the table or of a block under it, else
  drop. "Code moment of release, then code outcome when it is clear": each carries `meant_for`,
  the intended target, and gets exactly one outcome below within `SETTLE_TIMEOUT` + `STABLE_TIME`.
- The intended target, from where the block was released: the placement suggestion on offer at the
  release (a block to place on) if the block's centre is within one block width plus
  `INTENT_MARGIN`, horizontally, of where the suggestion would have put it; else the nearest top of
  a tower of the block's own colour (a single block on the table is a tower of one) whose centre
  is within one block width plus `INTENT_MARGIN` horizontally and whose top is not above the
  block's bottom (over it or beside it, not below it on the table).
- erbut "Unintentional drop, likely due to accidental button press.": a drop with no intended
  target and nothing (table or block) within `DROP_GAP` (2 cm) below the block's bottom. The drop
  event says `erbut: true` and an erbut event follows it at the same time.
- place "Successful place: Stable place (of object in gripper). Code moment object stable at
  rest.": the released block at rest (slower than `REST_SPEED`) for `STABLE_TIME` (1 s), resting on
  its intended target (after a release or a drop: the paper codes the outcome of both); or, with
  no target, after a release (not a drop) resting on anything.
- erfal "Unsuccessful place attempt, contacted tower but fell.": it has an intended target, came to
  rest (or `SETTLE_TIMEOUT` passed) off it, and touched a block of the target's tower after the
  release.
- erpmi "Unsuccessful place attempt, missed tower.": the same without touching it.
- unresolved (not a paper code): the outcome could not be told; `reason` says why: "grasped again"
  before it settled, "dropped with no target" (a drop, the block at rest off any tower),
  "not at rest" when `SETTLE_TIMEOUT` passed, "at rest on no support" (leaning on something).

Towers. A standing tower is a chain of at least two blocks of one task colour, each resting on the
one below, the lowest on the table, none held, every block at rest for `STABLE_TIME` when it
formed. It keeps standing while each block stays within `KNOCK_DISTANCE` of where it stood relative
to the block under it, so a nudge of the whole tower or a bounce of a few millimetres changes
nothing; it loses the blocks above one that is lifted out by the gripper (no error) or knocked.

- erkno "Deconstructed ("knocked over") existing tower.": a block of a standing tower, not the
  one the gripper holds, moved more than `KNOCK_DISTANCE` (1 cm) from where it stood on the block
  under it (struck by the arm, the hand, a carried or a falling block). One event per collapse: the
  event names the lowest block knocked and lists those knocked in that update (`blocks`); the
  blocks above them leave the tower with them, and further knocks of the same tower within
  `COLLAPSE_TIME` are the same collapse. A block knocked off is no longer part of a tower, so it is
  counted again only after it stands in one again. Clutter (grey blocks, mixed colours) never
  stands, so pushing it apart is no knock.
- blue1..3 / pink1..3 (milestones; "blue1: Assumed at start. Code after errors that cause
  deconstruction."): the height of a colour's tallest standing tower (1 with none) changed to the
  number in the code; height 1 is assumed at the start and not coded then.
- tower (not a paper code): a colour's tallest standing tower reached the task's height.
- success (not a paper code): every tower the task asks for stands at once, all its blocks at
  rest for `STABLE_TIME`. Once.

From the assistance: assist_on / assist_off (the assist button's edges), suggestion (a new target
offered), snap (the offer snapped to an axis-aligned pose).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from teleop_drake.assist.collision.reference import obbs_within
from teleop_drake.robot.geometry import HELD_OPENING, PAD_REGION

# Held: see robot/geometry.py's HELD_OPENING and PAD_REGION; below the lower opening the fingers
# shut on air.
LIFT = 0.01  # m above its height when first held: the pick succeeded
REST_SPEED = 0.01  # m/s: a block slower than this is at rest
STACK_GAP = 0.006  # m between a block's bottom and a support's top for "resting on it"
TOUCH_GAP = 0.003  # m: boxes closer than this touch
STABLE_TIME = 1.0  # s a place or a tower must stand still
SETTLE_TIMEOUT = 4.0  # s after a release: judge the outcome whatever its state
LOSS_TIME = 0.1  # s the block must be gone from the closed fingers to count as lost
# The fingers closed on a block once their opening changed less than this since the last update:
# fingers sweeping past a block high between the pads on their way shut are no pick.
FINGER_STOP = 0.001
# Released within one block width plus this of a tower top, horizontally: meant for it. A cube put
# down 2 cm beside a tower was meant for it; 4 cm beside, not necessarily.
INTENT_MARGIN = 0.025
DROP_GAP = 0.02  # m: a drop with more than this under the block, over no tower, is erbut
KNOCK_DISTANCE = 0.01  # m a standing block must move off its support to be knocked
COLLAPSE_TIME = 1.0  # s: knocks of one tower within this of its first are one collapse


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
    suggestion_p_WO: np.ndarray | None = None  # a placement's: where the held block would go


@dataclass
class _Pending:
    """A released block whose outcome is not judged yet."""

    block: int
    t_release: float
    kind: str  # "release" or "drop"
    intended: int | None  # the block it was meant to go on, if any
    tower: tuple[int, ...] = ()  # the intended block's tower (it and the blocks under it)
    touched_intended: bool = False
    rest_since: float | None = None


@dataclass
class _Standing:
    """A block of a standing tower: what it rests on (-1: the table), how high in the tower (0 on
    the table), and its offset from its support's centre when the tower formed."""

    support: int
    level: int
    offset: tuple[float, float, float]


@dataclass
class DetectorMemory:
    """What the detector remembers between observations. `EventDetector.update` never changes the
    one it is given: it returns a changed copy, so a memory held in a Context is never shared."""

    closed: bool = False
    assist: bool = False
    attempt_block: int | None = None  # the first block held in this pick attempt
    held: int | None = None  # the attempt's block while the fingers still have it
    held_since_z: float = 0.0  # the held block's bottom height when first held
    picked: bool = False  # the held block has lifted
    shut_reported: bool = False
    opening: float = 0.0  # the finger opening at the last update
    missing_since: float | None = None
    touching: bool = False  # the held block touched the scene in the last update
    pending: list[_Pending] = field(default_factory=list)
    rest_since: dict[int, float] = field(default_factory=dict)  # block -> at rest since
    standing: dict[int, _Standing] = field(default_factory=dict)
    heights: dict[str, int] = field(default_factory=dict)  # colour -> tallest standing tower
    collapses: dict[int, float] = field(default_factory=dict)  # tower base -> its last erkno's t
    suggestion: tuple = (False, -1, False)
    place_offer: tuple | None = None  # (target, p_WO or None) of the last placement on offer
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

    def _horizontal_half(self, obs: Observation, i: int) -> float:
        """Half of block i's larger horizontal extent in the world."""
        return float(np.max(np.abs(obs.R_WB[i][:2, :]) @ self.h[i]))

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
        """Which of `others` (block indices) block i touches."""
        others = np.asarray([k for k in others if k != i], dtype=int)
        if len(others) == 0:
            return others
        near = obbs_within(obs.p_WB[i], obs.R_WB[i], self.h[i], obs.p_WB[others], obs.R_WB[others],
                           self.h[others], TOUCH_GAP)
        return others[near]

    def _on_table(self, obs: Observation, i: int) -> bool:
        return bool(obs.p_WB[i, 2] - self._vertical_half(obs.R_WB[i:i + 1])[0]
                    < self.table_z + TOUCH_GAP)

    def _tower_of(self, supports, j: int) -> list[int]:
        """Block j and the blocks under it down to the table (j first), or [] if not grounded."""
        chain, k = [j], j
        while supports[k] >= 0 and len(chain) <= len(supports):
            k = int(supports[k])
            chain.append(k)
        return chain if supports[k] == -1 else []

    def _support_name(self, support: int) -> str | None:
        if support == -1:
            return "table"
        return self.blocks[int(support)].name if support >= 0 else None

    # The update --------------------------------------------------------------------------------
    def update(self, memory: DetectorMemory, obs: Observation) -> tuple[DetectorMemory, list[dict]]:
        """The memory after `obs` (a new object; `memory` is left as it was) and the events."""
        s = copy.deepcopy(memory)
        events: list[dict] = []

        def emit(code: str, block: int | None = None, **data):
            name = None if block is None else self.blocks[block].name
            events.append({"t": round(float(obs.t), 4), "code": code, "block": name, **data})

        supports = self.supports(obs)
        for i in range(len(self.blocks)):
            if obs.speed[i] < REST_SPEED:
                s.rest_since.setdefault(i, float(obs.t))
            else:
                s.rest_since.pop(i, None)
        offer_before = s.place_offer
        self._assistance_events(s, obs, emit)
        self._gripper_events(s, obs, supports, (s.place_offer, offer_before), emit)
        self._pending_events(s, obs, supports, emit)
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
        placing = obs.suggestion_valid and obs.suggestion_kind == "place" \
            and obs.suggestion_target >= 0
        p_WO = None if obs.suggestion_p_WO is None else tuple(float(x) for x in obs.suggestion_p_WO)
        s.place_offer = (int(obs.suggestion_target), p_WO) if placing else None

    # Pick attempts and releases ----------------------------------------------------------------
    def _gripper_events(self, s: DetectorMemory, obs: Observation, supports, offers, emit) -> None:
        bottom = obs.p_WB[:, 2] - self._vertical_half(obs.R_WB)
        if obs.closed and not s.closed:  # a new pick attempt
            s.attempt_block, s.held, s.picked, s.missing_since = None, None, False, None
            s.shut_reported = False
        if obs.closed:
            held = self.held_block(obs)
            stopped = abs(obs.finger_opening - s.opening) < FINGER_STOP
            if s.attempt_block is None and held is not None and stopped:
                s.attempt_block = s.held = held
                s.held_since_z = float(bottom[held])
            if s.attempt_block is None and obs.finger_opening <= HELD_OPENING[0] \
                    and not s.shut_reported:
                emit("erair", opening=round(float(obs.finger_opening), 4))
                s.shut_reported = True
            if s.held is not None:
                s.rest_since.pop(s.held, None)  # in the hand is not at rest on anything
                if held == s.held:
                    s.missing_since = None
                    s.touching = bool(len(self._touching(obs, s.held, range(len(self.blocks))))) \
                        or self._on_table(obs, s.held)
                    if not s.picked and bottom[s.held] > s.held_since_z + LIFT:
                        s.picked = True
                        code = "pickt" if self.blocks[s.held].color in self.task.colors else "picko"
                        emit(code, s.held, lift=round(float(bottom[s.held] - s.held_since_z), 4))
                elif s.missing_since is None:
                    s.missing_since = float(obs.t)
                if s.missing_since is not None and obs.t - s.missing_since >= LOSS_TIME - 1e-9:
                    self._lost(s, obs, emit)
        elif s.closed:  # opened
            if s.held is not None and s.missing_since is not None:  # gone before the fingers opened
                self._lost(s, obs, emit)
            elif s.held is not None and s.picked:
                self._released(s, obs, s.held, supports, offers, emit)
            s.held, s.picked, s.missing_since = None, False, None
        s.closed, s.opening = obs.closed, float(obs.finger_opening)

    def _lost(self, s: DetectorMemory, obs: Observation, emit) -> None:
        """The attempt's block left the fingers: it popped or slipped out (erpop), or was lost in
        contact after the lift (ercon)."""
        code = "ercon" if s.picked and s.touching else "erpop"
        emit(code, s.held, lifted=s.picked,
             gripper_to_block=round(float(np.linalg.norm(obs.p_WB[s.held] - obs.p_WG)), 4))
        s.held, s.picked, s.missing_since = None, False, None

    def _released(self, s: DetectorMemory, obs: Observation, block: int, supports, offers,
                  emit) -> None:
        supported = supports[block] != -2
        bottom = float(obs.p_WB[block, 2] - self._vertical_half(obs.R_WB[block:block + 1])[0])
        intended = self._intended(obs, block, supports, offers)
        gap = self._gap_below(obs, block, bottom)
        erbut = not supported and intended is None and gap > DROP_GAP
        kind = "release" if supported else "drop"
        extra = {"erbut": True} if erbut else {}
        emit(kind, block, bottom=round(bottom, 4), support=self._support_name(supports[block]),
             meant_for=None if intended is None else self.blocks[intended].name,
             gap_below=round(gap, 4), **extra)
        if erbut:
            emit("erbut", block, gap_below=round(gap, 4))
        tower = () if intended is None else tuple(self._tower_of(supports, intended)) or (intended,)
        s.pending.append(_Pending(block, float(obs.t), kind, intended, tower))

    def _intended(self, obs: Observation, i: int, supports, offers) -> int | None:
        """The block a block released at `obs` was meant to go on (see the module docstring)."""
        half_z = self._vertical_half(obs.R_WB)
        bottom_i = obs.p_WB[i, 2] - half_z[i]
        tops = obs.p_WB[:, 2] + half_z

        def near(j: int, p_xy) -> float | None:
            """Horizontal distance if block i is over or beside j (by p_xy, where it would go)."""
            if j == i or tops[j] > bottom_i + STACK_GAP:
                return None
            reach = self._horizontal_half(obs, i) + self._horizontal_half(obs, j) + INTENT_MARGIN
            d = float(np.linalg.norm(obs.p_WB[i, :2] - np.asarray(p_xy)[:2]))
            return d if d <= reach else None

        for offer in offers:
            if offer is not None and offer[0] < len(self.blocks):
                target, p_WO = offer
                if near(target, obs.p_WB[target] if p_WO is None else p_WO) is not None:
                    return int(target)
        color = self.blocks[i].color
        if color not in self.task.colors:
            return None
        best, best_d = None, np.inf
        for j in range(len(self.blocks)):
            covered = any(int(supports[k]) == j for k in range(len(self.blocks)) if k != i)
            chain = self._tower_of(supports, j)
            if covered or not chain or any(self.blocks[k].color != color for k in chain):
                continue
            d = near(j, obs.p_WB[j])
            if d is not None and d < best_d:
                best, best_d = j, d
        return best

    def _gap_below(self, obs: Observation, i: int, bottom: float) -> float:
        """How far block i's bottom is above the table or the highest block top under it."""
        tops = obs.p_WB[:, 2] + self._vertical_half(obs.R_WB)
        under = [tops[j] for j in range(len(self.blocks))
                 if j != i and tops[j] <= bottom + STACK_GAP
                 and self._over_top_face(obs, i, j, margin=self._horizontal_half(obs, i))]
        return float(bottom - max([self.table_z, *under]))

    def _pending_events(self, s: DetectorMemory, obs: Observation, supports, emit) -> None:
        for p in list(s.pending):
            b = p.block
            if s.held == b:
                s.pending.remove(p)
                emit("unresolved", b, reason="grasped again")
                continue
            if p.tower and len(self._touching(obs, b, p.tower)):
                p.touched_intended = True
            at_rest = obs.speed[b] < REST_SPEED
            p.rest_since = (p.rest_since if p.rest_since is not None else obs.t) if at_rest else None
            stable = p.rest_since is not None and obs.t - p.rest_since >= STABLE_TIME - 1e-9
            if not stable and obs.t - p.t_release < SETTLE_TIMEOUT - 1e-9:
                continue
            s.pending.remove(p)
            on = int(supports[b])
            support = self._support_name(on)
            if p.intended is not None and on != p.intended:
                emit("erfal" if p.touched_intended else "erpmi", b,
                     meant_for=self.blocks[p.intended].name, support=support)
            elif not stable:
                emit("unresolved", b, reason="not at rest", support=support)
            elif on == -2:
                emit("unresolved", b, reason="at rest on no support")
            elif p.intended is None and p.kind == "drop":
                emit("unresolved", b, reason="dropped with no target", support=support)
            else:
                emit("place", b, support=support, tower_height=len(self._tower_of(supports, b)))

    # Towers ------------------------------------------------------------------------------------
    def _tower_events(self, s: DetectorMemory, obs: Observation, supports, emit) -> None:
        self._break_towers(s, obs, emit)
        self._form_towers(s, obs, supports)
        for color in self.task.colors:
            height = max([st.level + 1 for k, st in s.standing.items()
                          if self.blocks[k].color == color], default=1)
            before = s.heights.get(color, 1)
            if height != before:
                s.heights[color] = height
                emit(f"{color}{height}", None, color=color, height=height, was=before)
                if height >= self.task.height > before:
                    emit("tower", None, color=color, height=height)
        if not s.success and all(self._tower_still(s, obs, c) for c in self.task.colors):
            s.success = True
            emit("success", None, towers=list(self.task.colors))

    def _break_towers(self, s: DetectorMemory, obs: Observation, emit) -> None:
        """Blocks leave standing towers: lifted out by the gripper (no event), knocked (erkno),
        or left without the block under them."""
        base = {}
        for k in sorted(s.standing, key=lambda k: s.standing[k].level):
            st = s.standing[k]
            base[k] = k if st.support < 0 else base.get(st.support, st.support)
        knocked: dict[int, list[int]] = {}
        for k in sorted(s.standing, key=lambda k: s.standing[k].level):
            st = s.standing[k]
            if k == s.held:
                del s.standing[k]
            elif st.support >= 0:
                moved = np.linalg.norm(obs.p_WB[k] - obs.p_WB[st.support] - st.offset)
                if moved > KNOCK_DISTANCE:
                    knocked.setdefault(base[k], []).append(k)
                    del s.standing[k]
                elif st.support not in s.standing:
                    del s.standing[k]
        for b, blocks in knocked.items():
            last = s.collapses.get(b)
            if last is None or obs.t - last > COLLAPSE_TIME:
                s.collapses[b] = float(obs.t)
                emit("erkno", blocks[0], tower=self.blocks[b].name,
                     blocks=[self.blocks[k].name for k in blocks])
        for k in [k for k, st in s.standing.items() if st.support < 0]:
            if not any(st.support == k for st in s.standing.values()):
                del s.standing[k]  # a single block is no tower

    def _form_towers(self, s: DetectorMemory, obs: Observation, supports) -> None:
        """Chains of one task colour, grounded, none held, all at rest for STABLE_TIME, stand."""
        def still(k: int) -> bool:
            since = s.rest_since.get(k)
            return since is not None and obs.t - since >= STABLE_TIME - 1e-9

        for top in range(len(self.blocks)):
            chain = self._tower_of(supports, top)[::-1]  # from the table up
            if len(chain) < 2 or self.blocks[chain[0]].color not in self.task.colors \
                    or any(self.blocks[k].color != self.blocks[chain[0]].color for k in chain) \
                    or s.held in chain or not all(still(k) for k in chain):
                continue
            for level, k in enumerate(chain):
                under = chain[level - 1] if level else -1
                offset = obs.p_WB[k] - obs.p_WB[under] if level else np.zeros(3)
                s.standing[k] = _Standing(under, level, tuple(float(x) for x in offset))

    def _tower_still(self, s: DetectorMemory, obs: Observation, color: str) -> bool:
        """A standing tower of `color` of the task's height, every block at rest STABLE_TIME."""
        for k, st in s.standing.items():
            if self.blocks[k].color != color or st.level + 1 < self.task.height:
                continue
            chain = [k]
            while s.standing[chain[-1]].support >= 0:
                chain.append(s.standing[chain[-1]].support)
            if all(j in s.rest_since and obs.t - s.rest_since[j] >= STABLE_TIME - 1e-9
                   for j in chain):
                return True
        return False
