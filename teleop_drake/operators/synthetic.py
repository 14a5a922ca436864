"""A synthetic operator: does the stacking task through the same input port a person uses.

It sees what a person sees: the blocks' poses, the gripper and the ghost on offer (its pose, kind,
and for placements the ghost block), never the planner's internals. It drives like a person with
a device: a servo on a pose it has in mind, with reaction delay (it acts on what it saw `delay`
seconds ago, so a high gain overshoots) and velocity noise, and it misjudges where things are
(`operators/person.py` holds its skill, perception and decisions).

One operator in every condition. The only thing it knows of the condition is whether anything is
ever offered (`expects_offers`: false in con), so that it does not wait for ghosts in con. In every
condition it lines up above its target; when a ghost is on the target (or, a slip, on another
block) it holds assist, and lets go once the arm has stopped (or, a slip, early); where nothing is
offered within its patience it does the job by hand. Whether to close the gripper, or to open it
over the tower, is decided by `person.decide` on its own noisy estimate of the alignment, never by
"the ghost has been reached": assist only moves the arm.

The plan: for each tower colour, the most isolated block of that colour is the base, the others
are brought to it one by one, most isolated first. A failed pick is retried, a block that fell is
picked again from where it lies, a block is nudged out of its neighbours' way after its first
failed pick and every second one after that (a pick given up, or one that ran out of time), and
set aside after `MAX_ATTEMPTS` until the others have had their turn; then every block set aside is
tried again, round after round, for as long as the trial lasts. A placement given up with the block
still high above the tower (the hand stopped on a tall neighbour) is tried again with the hand
turned an eighth of a turn further. A placement that runs out of time is tried once more, the
block still in hand, before it lets go where it is. It keeps looking at its towers: a block that
no longer sits where it was stacked (knocked off, or the tower below it fell) goes back on the
list, with every block above it, to be brought again. When it cannot line the gripper up over its
target within `PHASE_LIMIT` (the arm will not point where it wants: a wrist wound against its
limits), it gives the attempt up and presses Home, and waits for the arm to come back to its start
posture before it chooses again.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.messages import NO_SUGGESTION, NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource
from teleop_drake.operators.person import (
    GRASP_DEPTH,
    STILL_SPEED,
    Decision,
    Skill,
    Slips,
    away_from_neighbour,
    block_top,
    block_yaw,
    clear_finger_yaw,
    decide,
    grasp_error,
    isolation,
    nearest_yaw,
    parse_skill,
    place_error,
)
from teleop_drake.se3 import rotation_log, workspace_device_rotation

R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper approach axis pointing down, fingers along y
HOVER = 0.15  # m above the target's top while lining up
LINED_UP = 0.02  # m (and HOVER_ANGLE): close enough to the hover pose to look for a ghost
HOVER_ANGLE = np.deg2rad(15)
GHOST_ON_BLOCK = 0.025  # m, horizontally: a grasp ghost this near a block is on it
GHOST_ON_TOWER = 0.015  # m, horizontally: a placement ghost this near the tower's top is on it
TOUCHING = 0.002  # m: a held block this near its support is seen touching it (let go, no settling)
BLOCKED_ABOVE = 0.015  # m: a placement given up with the held block this far above the tower's top
# was stopped on its way down (the hand on a tall neighbour): it turns its hand before trying again
LOST_TARGET = 0.03  # m: a correction larger than this goes back up and lines up again
IN_HAND = 0.04  # m between the gripper centre and a held block's centre
IDLE_PRESS = 0.5  # s an idle assist press lasts
MAX_ATTEMPTS = 4  # failed attempts on a block before it is set aside (until the others have had a turn)
STACKED_XY = 0.015  # m: a block's centre this near (horizontally) above its support's top is on it
STACKED_Z = 0.006  # m: and its bottom this near the support's top
OPEN_FINGER = 0.04  # m from the gripper centre to an open finger, along y_G
PUSH = 0.04  # m a nudge pushes a block
TRAVEL = 3.0  # s a move down to a grasp or a placement may take before its patience runs
PHASE_LIMIT = 12.0  # s in any one phase before it gives that attempt up
ATTEMPT_LIMIT = 30.0  # s in one attempt (a pick, or a placement) before it gives it up: phases that
# hand over to each other (lowering onto an unreachable tower, backing up, lowering again) never
# meet PHASE_LIMIT, and once looped for minutes
COMFORTABLE_REACH = 0.65  # m from the robot's base, horizontally: where it will build a tower (the
# wrist cannot point straight down much farther out, and lowering there drove the arm onto its
# elbow's singularity)
NEUTRAL_YAW = 0.0  # rad: the gripper's yaw in the start pose (R_DOWN)
LINING_UP = ("to_block", "hover", "to_tower", "hover_tower")  # phases that line the gripper up
PICKING = ("to_block", "hover", "assist_grasp", "grasp")  # phases of a pick before it closes
PLACING = ("to_tower", "hover_tower", "assist_place", "lower")  # phases of a placement before it opens
# Phases after the gripper has closed on a block, or opened over the tower, each a second or two:
# what is decided is done, and no attempt runs out of time in them (a pick that closed at 29 s
# into its attempt once opened mid-lift at 30 s, dropping the block from 12 cm).
COMMITTED = ("closing", "lift", "releasing", "check_place")
HOME_PRESS = 0.2  # s the Home button is held
HOME_WAIT = (1.0, 8.0)  # s: after pressing Home it waits at least, and at most, this long


@dataclass
class Seen:
    """One look at the screen."""

    p_WB: np.ndarray  # (n, 3) block centres
    R_WB: np.ndarray  # (n, 3, 3)
    X_WG: RigidTransform
    ghost_kind: str  # "none", "grasp" or "place"
    ghost_p_WG: np.ndarray | None
    ghost_p_WO: np.ndarray | None  # the ghost block of a placement
    closed: bool


@dataclass
class Mind:
    """What the operator is doing and remembers (abstract state). Its randomness is drawn from a
    generator seeded by (seed, step), so the state holds no generator to mutate."""

    seed: int
    bases: dict  # colour -> base block
    todo: list  # [(colour, block)] still to bring to their towers, in order
    attempts: dict = field(default_factory=dict)  # block -> failed attempts
    attempt_since: float = 0.0  # when this attempt (a pick, or a placement) began
    place_retried: bool = False  # whether this carry's placement has run out of time once
    stacked: dict = field(default_factory=dict)  # colour -> blocks on its base, bottom up
    phase: str = "choose"
    phase_since: float = 0.0
    block: int = -1
    colour: str = ""
    bias: np.ndarray = field(default_factory=lambda: np.zeros(4))  # misjudged (x, y, z, yaw)
    slips: Slips = field(default_factory=Slips)
    release_at: float = 0.0  # m from the ghost where an early releaser lets go of assist
    goal: RigidTransform | None = None
    assist: bool = False
    closed: bool = False  # what it has commanded
    press_until: float = -1.0
    home_until: float = -1.0  # a press of Home
    assist_until: float = -1.0  # an idle press of assist
    idle_pressed: bool = False
    ghost_since: float | None = None  # since when a ghost it would take has been on offer
    assisted: bool = False  # whether it has taken a ghost in this attempt (it takes one at most)
    yaw: float | None = None  # the gripper yaw it chose for this attempt (None: not yet)
    turns: int = 0  # eighth turns of the hand from that yaw, over a tower the hand stopped above
    still_since: float = 0.0  # since when the gripper has seemed still
    settled_at: float | None = None  # when the gripper first settled in this phase
    history: list = field(default_factory=list)  # (t, X_WG) seen, for the reaction delay
    noise: np.ndarray = field(default_factory=lambda: np.zeros(6))
    push: tuple | None = None  # a nudge: (start point, unit direction) in the world
    step: int = 0
    rng: np.random.Generator | None = None  # this update's draws; not carried between updates

    def __deepcopy__(self, memo) -> Mind:
        """Drake clones abstract state with deepcopy at every update; copying the containers is
        enough (the poses in them are never mutated) and ~20x cheaper than a generic deepcopy."""
        new = copy.copy(self)
        new.todo, new.history = list(self.todo), list(self.history)
        new.attempts = dict(self.attempts)
        new.stacked = {c: list(v) for c, v in self.stacked.items()}
        new.bias, new.noise = self.bias.copy(), self.noise.copy()
        new.rng = None
        return new

    def next(self) -> Mind:
        """The state for the next update (the old one stays as it was), with a generator for this
        step's draws."""
        new = copy.deepcopy(self)
        new.step = self.step + 1
        new.rng = np.random.default_rng((self.seed, new.step))
        return new


class SyntheticOperator(OperatorSource):
    """A simulated person at the device (see the module docstring).

    Input ports (the `SCENE_INPUTS` of operators/base.py): X_WG (AbstractValue[RigidTransform]);
        block_poses (AbstractValue[list[RigidTransform]]); suggestion (AbstractValue[Suggestion],
        only its ghost is looked at; unconnected in con); gripper_closed (1).
    Output ports: ``twist`` (6), ``buttons`` (4) — the shared operator contract.
    State: the base's (discrete); the Mind (abstract; None until the first update), set with the
        sample by the base's periodic unrestricted update.
    """

    def __init__(self, blocks, skill: Skill, R_WD, expects_offers: bool, seed: int = 0,
                 period: float = 0.01, colours=("blue", "pink")):
        super().__init__(period, dead_band=0.0)  # its twist is already a clean deflection
        self._blocks = blocks
        self._sizes = np.array([b.size for b in blocks], dtype=float)
        self._skill = skill
        self._expects_offers = bool(expects_offers)
        self._R_DW = np.asarray(R_WD.inverse().matrix() if hasattr(R_WD, "inverse") else R_WD.T)
        self._period = period
        self._colours = colours
        self._seed = seed
        self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractInputPort("block_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractInputPort("suggestion", AbstractValue.Make(NO_SUGGESTION))
        self.DeclareVectorInputPort("gripper_closed", 1)
        self._mind = self.DeclareAbstractState(AbstractValue.Make(None))

    def phase(self, context) -> str:
        mind = context.get_abstract_state(self._mind).get_value()
        return "choose" if mind is None else mind.phase

    # Perception -------------------------------------------------------------------------------
    def _look(self, context) -> Seen:
        poses = self.GetInputPort("block_poses").Eval(context)
        port = self.GetInputPort("suggestion")
        s = port.Eval(context) if port.HasValue(context) else NO_SUGGESTION
        # A copy of X_WG: Eval returns the upstream cache entry's value, which is overwritten when
        # the scene changes, and the Mind keeps what it saw for the reaction delay.
        return Seen(np.array([X.translation() for X in poses]),
                    np.array([X.rotation().matrix() for X in poses]),
                    RigidTransform(self.GetInputPort("X_WG").Eval(context)), s.kind,
                    None if not s.valid else np.asarray(s.p_WG),
                    None if s.p_WO is None else np.asarray(s.p_WO),
                    self.GetInputPort("gripper_closed").Eval(context)[0] > 0.5)

    def _believed(self, mind: Mind, point: np.ndarray) -> np.ndarray:
        """Where it believes `point` (on its current target) is: its bias of this attempt plus
        this look's jitter."""
        return point + mind.bias[:3] + mind.rng.normal(0.0, self._skill.look_noise, 3)

    def _grasp_error(self, mind: Mind, seen: Seen) -> np.ndarray:
        """Its estimate of how far the gripper is from grasping its target (`person.grasp_error`)."""
        k = mind.block
        R_GW = seen.X_WG.rotation().matrix().T
        p_GB = R_GW @ (self._believed(mind, seen.p_WB[k]) - seen.X_WG.translation())
        return grasp_error(p_GB, np.abs(R_GW @ seen.R_WB[k]) @ self._sizes[k])

    def _place_error(self, mind: Mind, seen: Seen) -> tuple[np.ndarray, float]:
        """Its estimate of how far the held block is from where it lets go of it over the tower,
        and of the gap between the block's bottom and the tower's top."""
        k = mind.block
        bottom = seen.p_WB[k][2] - (np.abs(seen.R_WB[k]) @ self._sizes[k])[2] / 2
        top = self._believed(mind, self._tower_top(mind, seen))
        return place_error(seen.p_WB[k], bottom, top, self._skill.place_clearance), bottom - top[2]

    def _first_mind(self, seen: Seen) -> Mind:
        """The plan: per colour, the base is the most isolated block within COMFORTABLE_REACH (the
        nearest one if none is); the others follow, those within that reach first, each group most
        isolated first (one out at the edge of reach took the first two minutes of a trial)."""
        bases, todo = {}, []
        for colour in self._colours:
            mine = [k for k, b in enumerate(self._blocks) if b.color == colour]
            if not mine:
                continue
            mine.sort(key=lambda k: -isolation(seen.p_WB, k))
            reach = {k: float(np.linalg.norm(seen.p_WB[k, :2])) for k in mine}
            within = [k for k in mine if reach[k] <= COMFORTABLE_REACH]
            bases[colour] = within[0] if within else min(mine, key=reach.get)
            others = sorted((k for k in mine if k != bases[colour]),
                            key=lambda k: reach[k] > COMFORTABLE_REACH)  # stable: isolation order kept
            todo += [(colour, k) for k in others]
        return Mind(self._seed, bases, todo, stacked={c: [] for c in bases})

    def _tower_top(self, mind: Mind, seen: Seen) -> np.ndarray:
        top = [mind.bases[mind.colour], *mind.stacked[mind.colour]][-1]
        return block_top(seen.p_WB[top], seen.R_WB[top], self._sizes[top])

    def _new_attempt(self, mind: Mind, t: float, placing: bool = False) -> None:
        """A fresh misjudgement of the target (of the tower's top, `placing`) and this attempt's
        slips."""
        s = self._skill
        noise = s.place_noise if placing else s.perception_noise
        mind.attempt_since = t
        mind.bias = np.r_[mind.rng.normal(0.0, noise, 2), mind.rng.normal(0.0, noise / 2),
                          mind.rng.normal(0.0, s.yaw_noise)]
        mind.slips = Slips.draw(s, mind.rng)
        mind.release_at = mind.rng.uniform(0.01, 0.04)
        mind.idle_pressed = False
        mind.ghost_since = None
        mind.assisted = False
        mind.yaw = None
        if not placing:  # (a placement tried once more keeps the hand as it had turned it)
            mind.turns = 0

    def _goal_above(self, mind: Mind, seen: Seen, point: np.ndarray, yaw_of: int, height: float):
        """A gripper pose pointing down at where it believes `point` is, `height` above it, yawed
        to block `yaw_of`'s faces (as it judges them), its fingers where the neighbours leave them
        room (`person.clear_finger_yaw`, chosen once per attempt)."""
        if mind.yaw is None:
            skip = {mind.block, yaw_of, *mind.stacked.get(mind.colour, [])}
            others = [j for j in range(len(seen.p_WB)) if j not in skip]
            radius = [float(np.max(np.abs(seen.R_WB[j][:2]) @ self._sizes[j])) / 2 for j in others]
            mind.yaw = clear_finger_yaw(block_yaw(seen.R_WB[yaw_of]), seen.p_WB[yaw_of],
                                        seen.p_WB[others], radius,
                                        self._sizes[mind.block].max() / 2 + OPEN_FINGER, NEUTRAL_YAW)
        yaw = mind.yaw + mind.bias[3]
        if mind.turns:  # the hand is symmetric under a half turn: the wrist takes the nearer
            yaw = nearest_yaw(yaw + mind.turns * np.pi / 4, NEUTRAL_YAW, period=np.pi)
        p = point + mind.bias[:3] + [0.0, 0.0, height]
        return RigidTransform(RotationMatrix.MakeZRotation(yaw) @ RotationMatrix(R_DOWN), p)

    # The update -------------------------------------------------------------------------------
    def read(self, context, state):
        t = context.get_time()
        seen = self._look(context)
        mind = context.get_abstract_state(self._mind).get_value()
        mind = (self._first_mind(seen) if mind is None else mind).next()
        # Still: it moved less than STILL_SPEED would over its reaction delay (a jitter in place
        # counts as still, as it does to a person watching).
        if mind.history and np.linalg.norm(seen.X_WG.translation() - mind.history[0][1].translation()) \
                > STILL_SPEED * max(t - mind.history[0][0], self._skill.delay):
            mind.still_since = t
        if mind.settled_at is None and self._still_for(mind, t) >= self._skill.settle:
            mind.settled_at = t
        mind.history.append((t, seen.X_WG))
        while len(mind.history) > 1 and mind.history[1][0] <= t - self._skill.delay:
            mind.history.pop(0)
        self._decide(mind, seen, t)
        assisted = mind.assist or t < mind.assist_until
        twist = self._servo(mind) if mind.goal is not None and not assisted else np.zeros(6)
        buttons = np.zeros(NUM_BUTTONS)
        buttons[Button.ASSIST] = float(assisted)
        buttons[Button.GRIPPER] = float(t < mind.press_until)
        buttons[Button.HOME] = float(t < mind.home_until)
        state.get_mutable_abstract_state(self._mind).set_value(mind)
        return twist, buttons

    def _servo(self, mind: Mind) -> np.ndarray:
        """A proportional move toward the goal from the pose seen `delay` ago, with slowly varying
        multiplicative noise, saturating at the operator's `speed`."""
        s = self._skill
        X_seen = mind.history[0][1]
        dp = mind.goal.translation() - X_seen.translation()
        dtheta = rotation_log(mind.goal.rotation() @ X_seen.rotation().inverse())
        a = np.exp(-self._period / 0.5)  # the noise drifts over about half a second
        mind.noise = a * mind.noise + np.sqrt(1 - a * a) * mind.rng.normal(0.0, s.velocity_noise, 6)
        twist = np.r_[self._R_DW @ dtheta, self._R_DW @ dp] * s.gain * (1.0 + mind.noise)
        return np.clip(twist, -s.speed, s.speed)

    def _lined_up(self, mind: Mind, seen: Seen) -> bool:
        X = seen.X_WG
        return (np.linalg.norm(X.translation() - mind.goal.translation()) < LINED_UP
                and np.linalg.norm(rotation_log(mind.goal.rotation() @ X.rotation().inverse()))
                < HOVER_ANGLE)

    def _go(self, mind: Mind, phase: str, t: float) -> None:
        mind.phase, mind.phase_since, mind.settled_at = phase, t, None

    def _toggle_gripper(self, mind: Mind, t: float) -> None:
        mind.closed = not mind.closed
        mind.press_until = t + 0.1

    def _grasp_ghost_block(self, seen: Seen) -> int | None:
        """The block the grasp ghost on offer is on, if any."""
        if seen.ghost_kind != "grasp" or seen.ghost_p_WG is None:
            return None
        d = seen.ghost_p_WG - seen.p_WB
        on = (np.linalg.norm(d[:, :2], axis=1) < GHOST_ON_BLOCK) & (np.abs(d[:, 2]) < self._sizes.max(1))
        return int(np.argmin(np.linalg.norm(d, axis=1))) if np.any(on) else None

    def _ghost_on_tower(self, mind: Mind, seen: Seen) -> bool:
        if seen.ghost_kind != "place" or seen.ghost_p_WO is None:
            return False
        d = seen.ghost_p_WO - self._tower_top(mind, seen)
        return np.linalg.norm(d[:2]) < GHOST_ON_TOWER and 0.0 < d[2] < self._sizes[mind.block].max()

    def _ghost_taken(self, mind: Mind, offered: bool, t: float) -> bool:
        """Whether it presses assist now: a ghost it would take has been on offer for longer than
        its reaction delay, and it has not taken one in this attempt yet (where the arm went it
        judged not to be aligned, or it let go early: it finishes by hand, instead of taking the
        same ghost over and over)."""
        if not offered or mind.assisted:
            mind.ghost_since = None
            return False
        if mind.ghost_since is None:
            mind.ghost_since = t
        return t - mind.ghost_since >= self._skill.delay

    def _idle_press(self, mind: Mind, t: float) -> None:
        """The slip of pressing assist with nothing on offer (once per attempt)."""
        if mind.slips.idle_assist and not mind.idle_pressed:
            mind.idle_pressed = True
            mind.assist_until = t + IDLE_PRESS

    def _still_for(self, mind: Mind, t: float) -> float:
        return t - max(mind.still_since, mind.phase_since)

    def _decide(self, mind: Mind, seen: Seen, t: float) -> None:  # noqa: C901 (a state machine)
        k = mind.block
        elapsed = t - mind.phase_since
        out_of_time = elapsed > PHASE_LIMIT or (t - mind.attempt_since > ATTEMPT_LIMIT
                                                and mind.phase not in COMMITTED)
        if mind.phase not in ("choose", "done", "homing") and not mind.phase.startswith("nudge") and \
                out_of_time:
            could_not_line_up = mind.phase in LINING_UP and elapsed > PHASE_LIMIT
            if (mind.phase in PLACING and not could_not_line_up and not mind.place_retried
                    and self._in_hand(seen, k)):
                # Out of time over the tower, the block in hand: it tries once more, judging
                # afresh, before it lets go where it is (which drops the block from up there).
                mind.place_retried = True
                self._new_attempt(mind, t, placing=True)
                self._go(mind, "to_tower", t)
                return
            # A pick that ran out of time failed like one given up, and is nudged like one: a
            # block boxed in by its neighbours stops the fingers above it, the correction is too
            # large, it lines up again and again, and without a nudge each new attempt was the
            # same (the noise-free operator looped so on one block for the last 245 s of a trial).
            timed_out_pick = mind.phase in PICKING and not could_not_line_up
            self._fail(mind, t, seen if timed_out_pick else None)
            if could_not_line_up:  # the arm will not point where it wants: start again from home
                mind.goal = None  # a twist would cancel the homing
                mind.home_until = t + HOME_PRESS
                self._go(mind, "homing", t)
            return
        if mind.phase == "homing":
            still = self._still_for(mind, t) >= self._skill.settle
            if elapsed > HOME_WAIT[1] or (elapsed > HOME_WAIT[0] and still):
                self._go(mind, "choose", t)
            return
        if mind.phase not in ("releasing", "check_place"):  # (a release jostles the tower)
            self._review_towers(mind, seen)
        if mind.phase == "done" and mind.todo:  # a tower it had finished has come down
            self._go(mind, "choose", t)
        if mind.phase == "choose":
            mind.assist = False
            todo = [(c, b) for c, b in mind.todo if mind.attempts.get(b, 0) < MAX_ATTEMPTS]
            if not todo and mind.todo:  # every one left was set aside: another round for them all
                mind.attempts = {}
                todo = list(mind.todo)
            if not todo:
                mind.goal = None
                self._go(mind, "done", t)
                return
            mind.colour, mind.block = todo[0]
            self._new_attempt(mind, t)
            self._go(mind, "to_block", t)
        elif mind.phase.startswith("nudge"):
            self._nudge(mind, seen, t, elapsed)
        elif mind.phase in ("to_block", "hover"):  # lining up above it, looking for a ghost
            top = block_top(seen.p_WB[k], seen.R_WB[k], self._sizes[k])
            mind.goal = self._goal_above(mind, seen, top, k, HOVER)
            on = self._grasp_ghost_block(seen)
            if self._ghost_taken(mind, on == k or (on is not None and mind.slips.wrong_ghost), t):
                mind.assist = mind.assisted = True
                self._go(mind, "assist_grasp", t)
            elif mind.phase == "to_block" and self._lined_up(mind, seen):
                self._go(mind, "hover" if self._expects_offers else "grasp", t)
            elif mind.phase == "hover":
                if on is None:
                    self._idle_press(mind, t)
                if elapsed > self._skill.patience:  # nothing for it: by hand
                    self._go(mind, "grasp", t)
            if mind.phase == "grasp":
                mind.goal = self._goal_above(mind, seen, top, k, -GRASP_DEPTH)
        elif mind.phase == "assist_grasp":  # the arm drives; it watches
            to_ghost = (np.inf if seen.ghost_p_WG is None
                        else np.linalg.norm(seen.X_WG.translation() - seen.ghost_p_WG))
            early = mind.slips.early_release and to_ghost < mind.release_at
            if early or (elapsed > 0.5 and self._still_for(mind, t) >= self._skill.settle):
                mind.assist = False
                mind.goal = RigidTransform(seen.X_WG)  # from here on by hand
                self._go(mind, "grasp", t)
        elif mind.phase == "grasp":  # by hand, or where assist stopped: close when aligned
            error = self._grasp_error(mind, seen)
            decision = decide(error, self._still_for(mind, t), self._waited(mind, t), self._skill,
                              mind.slips)
            if decision == Decision.ACT:
                self._toggle_gripper(mind, t)
                mind.goal = None
                self._go(mind, "closing", t)
            elif decision == Decision.ADJUST:
                self._correct(mind, seen, t, np.r_[error[:2], -error[2]], "to_block")
            elif decision == Decision.GIVE_UP:
                self._fail(mind, t, seen)
        elif mind.phase == "closing":
            if elapsed > 1.0:
                X = seen.X_WG
                mind.goal = RigidTransform(X.rotation(), X.translation() + [0, 0, HOVER])
                self._go(mind, "lift", t)
        elif mind.phase == "lift":
            if elapsed > 1.5:
                if self._in_hand(seen, k):
                    self._new_attempt(mind, t, placing=True)
                    mind.place_retried = False
                    self._go(mind, "to_tower", t)
                else:
                    self._fail(mind, t, seen)
        elif mind.phase in ("to_tower", "hover_tower"):
            if not self._in_hand(seen, k):  # dropped on the way: pick it again
                self._fail(mind, t)
                return
            top = self._tower_top(mind, seen)
            base = mind.bases[mind.colour]
            mind.goal = self._goal_above(mind, seen, top, base, HOVER + self._sizes[k].max())
            if self._ghost_taken(mind, self._ghost_on_tower(mind, seen), t):
                if mind.slips.wrong_button:  # meant assist, pressed the gripper: it drops
                    self._toggle_gripper(mind, t)
                    mind.slips = dataclasses.replace(mind.slips, wrong_button=False)
                    mind.ghost_since = None
                else:
                    mind.assist = mind.assisted = True
                    self._go(mind, "assist_place", t)
            elif mind.phase == "to_tower" and self._lined_up(mind, seen):
                self._go(mind, "hover_tower" if self._expects_offers else "lower", t)
            elif mind.phase == "hover_tower":
                if seen.ghost_kind != "place":
                    self._idle_press(mind, t)
                if elapsed > self._skill.patience:
                    self._go(mind, "lower", t)
            if mind.phase == "lower":
                mind.goal = self._lowered_goal(mind, seen)
        elif mind.phase == "assist_place":
            to_ghost = (np.inf if seen.ghost_p_WO is None
                        else np.linalg.norm(seen.p_WB[k] - seen.ghost_p_WO))
            if mind.slips.early_release and to_ghost < mind.release_at:
                mind.assist = False
                mind.goal = self._lowered_goal(mind, seen)
                self._go(mind, "lower", t)
            else:
                self._place_decision(mind, seen, t, elapsed > 0.5)
        elif mind.phase == "lower":  # by hand: down until the block is just above the tower
            self._place_decision(mind, seen, t, True)
        elif mind.phase == "releasing":
            mind.goal = None
            if elapsed > 1.0:
                X = seen.X_WG
                mind.goal = RigidTransform(X.rotation(), X.translation() + [0, 0, 0.08])
                self._go(mind, "check_place", t)
        elif mind.phase == "check_place":
            if elapsed > 1.5:
                support = [mind.bases[mind.colour], *mind.stacked[mind.colour]][-1]
                if self._sits_on(seen, k, support):
                    mind.stacked[mind.colour].append(k)
                    mind.todo.remove((mind.colour, k))
                    self._go(mind, "choose", t)
                else:
                    self._fail(mind, t)

    def _sits_on(self, seen: Seen, k: int, support: int) -> bool:
        """Whether it sees block `k` resting on block `support`'s top."""
        top = block_top(seen.p_WB[support], seen.R_WB[support], self._sizes[support])
        d = seen.p_WB[k] - (top + [0, 0, self._sizes[k].min() / 2])
        return bool(np.linalg.norm(d[:2]) < STACKED_XY and abs(d[2]) < STACKED_Z)

    def _review_towers(self, mind: Mind, seen: Seen) -> None:
        """Looks at its towers from the base up: the first block that no longer sits on the one
        below it, and every block above, go back to the front of the list (bottom first). Without
        this, a tower knocked over after its last block was placed left the operator believing it
        had finished: all 27 of 48 study trials that timed out ended with it sitting still for
        47 s to 6 minutes."""
        for colour, stacked in mind.stacked.items():
            support = mind.bases[colour]
            for i, k in enumerate(stacked):
                if not self._sits_on(seen, k, support):
                    fallen = [(colour, j) for j in stacked[i:]]
                    del stacked[i:]
                    mind.todo = fallen + [item for item in mind.todo if item not in fallen]
                    break
                support = k

    def _waited(self, mind: Mind, t: float) -> float:
        """How long it has been trying to get aligned: since the gripper first settled in this
        phase, or, if it has not, since `TRAVEL` after it began (the way there does not count
        against its patience; an arm that will not settle does not hold it for ever)."""
        since = mind.phase_since + TRAVEL if mind.settled_at is None else mind.settled_at
        return max(t - since, 0.0)

    def _place_decision(self, mind: Mind, seen: Seen, t: float, settling_counts: bool) -> None:
        """The same `decide` as for a grasp, on the held block over the tower; a block seen touching
        its support is let go of without waiting for the arm to settle."""
        error, gap = self._place_error(mind, seen)
        still_for = self._still_for(mind, t) if settling_counts else 0.0
        if settling_counts and gap < TOUCHING:
            still_for = max(still_for, self._skill.settle)
        decision = decide(error, still_for, self._waited(mind, t), self._skill, mind.slips, placing=True)
        if decision == Decision.ACT:
            mind.assist = False
            self._toggle_gripper(mind, t)
            self._go(mind, "releasing", t)
        elif decision == Decision.ADJUST:
            mind.assist = False
            self._correct(mind, seen, t, -error, "to_tower", world=True)
        elif decision == Decision.GIVE_UP:  # back up and line up over the tower again
            mind.assist = False
            if gap > BLOCKED_ABOVE:
                # Lowering onto a tower among tall blocks, the hand (longer along its fingers
                # than across) or a finger can stop on one with the held block centimetres up
                # (the noise-free operator hovered so for 58 s, then let the block drop). A person
                # turns the hand; here an eighth of a turn at a time, the block going down at 45
                # degrees on the tower at the odd turns.
                mind.turns += 1
            self._go(mind, "to_tower", t)

    def _lowered_goal(self, mind: Mind, seen: Seen) -> RigidTransform:
        """The gripper pose that brings the held block's bottom `place_clearance` above where it
        believes the tower's top is."""
        k = mind.block
        top = self._tower_top(mind, seen)
        bottom_in_G = (seen.p_WB[k] - seen.X_WG.translation())[2] \
            - (np.abs(seen.R_WB[k]) @ self._sizes[k])[2] / 2
        return self._goal_above(mind, seen, top, mind.bases[mind.colour],
                                self._skill.place_clearance - bottom_in_G)

    def _correct(self, mind: Mind, seen: Seen, t: float, move: np.ndarray, too_far: str,
                 world: bool = False) -> None:
        """Still but not aligned: move by `move` (gripper frame, or world), keeping the orientation;
        a large miss goes back up to line up again (phase `too_far`)."""
        if np.linalg.norm(move[:2]) > LOST_TARGET:
            mind.assist = False
            self._go(mind, too_far, t)
            return
        X = seen.X_WG
        delta = move if world else X.rotation().matrix() @ move
        mind.goal = RigidTransform(X.rotation(), X.translation() + delta)
        mind.still_since = t  # it is moving again; its patience runs on
        by_hand = "grasp" if too_far == "to_block" else "lower"
        if mind.phase != by_hand:
            self._go(mind, by_hand, t)

    def _in_hand(self, seen: Seen, k: int) -> bool:
        return bool(np.linalg.norm(seen.p_WB[k] - seen.X_WG.translation()) < IN_HAND)

    def _fail(self, mind: Mind, t: float, seen: Seen | None = None) -> None:
        """This attempt failed: count it; the block stays on the list (picked from where it lies).
        Given what it sees (a failed pick), after the block's first failure and every second one
        after that, it nudges the block out of its neighbours' way first."""
        mind.assist = False
        mind.attempts[mind.block] = mind.attempts.get(mind.block, 0) + 1
        if mind.closed:  # opened in the same press as the retry
            self._toggle_gripper(mind, t)
        X = mind.history[-1][1]
        mind.goal = RigidTransform(X.rotation(), X.translation() + [0, 0, 0.05])
        if seen is not None and mind.attempts[mind.block] % 2 == 1:
            self._plan_nudge(mind, seen)
            self._go(mind, "nudge_above", t)
        else:
            self._go(mind, "choose", t)

    def _plan_nudge(self, mind: Mind, seen: Seen) -> None:
        """Push the block away from its nearest neighbour: a finger leads (y_G along the push)."""
        k = mind.block
        direction = away_from_neighbour(seen.p_WB, k)
        reach = self._sizes[k].max() / 2 + OPEN_FINGER + 0.015
        mind.push = (seen.p_WB[k] - reach * direction, direction)

    def _nudge(self, mind: Mind, seen: Seen, t: float, elapsed: float) -> None:
        start, direction = mind.push
        yaw = float(np.arctan2(direction[1], direction[0])) - np.pi / 2  # y_G along the push
        R = RotationMatrix.MakeZRotation(yaw) @ RotationMatrix(R_DOWN)
        top = block_top(seen.p_WB[mind.block], seen.R_WB[mind.block], self._sizes[mind.block])
        low = start  # the gripper centre level with the block's centre
        steps = {"nudge_above": (low + [0, 0, top[2] - low[2] + 0.08], "nudge_down"),
                 "nudge_down": (low, "nudge_push"),
                 "nudge_push": (low + PUSH * direction, "nudge_up"),
                 "nudge_up": (low + PUSH * direction + [0, 0, 0.12], "choose")}
        goal, after = steps[mind.phase]
        mind.goal = RigidTransform(R, goal)
        if (np.linalg.norm(seen.X_WG.translation() - goal) < 0.01) or elapsed > 6.0:
            self._go(mind, after, t)


def make_synthetic_factory(blocks, condition: str, skill: str | Skill = "intermediate", seed: int = 0,
                           practice: int = 0):
    """A SourceFactory for build_teleop: the synthetic operator for these blocks, driving in the
    device axes of the workspace view. `skill`: a `Skill` or a spec for `person.parse_skill`;
    `practice`: how many trials this person has done before (its errors shrink with them). Of the
    condition the operator learns only whether anything is ever offered (not in con)."""
    skill = (skill if isinstance(skill, Skill) else parse_skill(skill)).practised(practice)

    def factory(scenario, meshcat):
        m = scenario.meshcat
        R_WD = workspace_device_rotation(m.workspace_camera_position, m.workspace_camera_target)
        return SyntheticOperator(blocks, skill, R_WD, expects_offers=condition != "con", seed=seed,
                                 period=scenario.control.period)

    return factory
