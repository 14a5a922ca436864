"""A synthetic operator: does the stacking task through the same input port a person uses.

It sees what a person sees: the blocks' poses, the gripper and the ghost on offer (its pose, kind,
and for placements the ghost block), never the planner's internals. It drives like a person with
a device: a servo on a pose it has in mind, with reaction delay (it acts on what it saw `delay`
seconds ago, so a high gain overshoots), velocity noise (a slowly varying multiplicative error per
axis), pointing noise (each attempt aims at a slightly wrong spot and yaw) and limited patience.

Per condition it uses what the condition offers:
- con: it aligns over the block, goes down, closes, lifts; carries the block over the tower, goes
  down until the block is just above it, opens. Its failures come from its noise and the clutter.
- exp: it hovers above the block pointing at it, waits for a ghost on that block, holds assist
  until the gripper has arrived, closes, lifts; placing likewise, pointing at the tower's top, and
  letting go when the block is down on its ghost.
- imp: it heads toward the block; once the ghost sits on that block it holds assist; if it is
  nearly there without one, it finishes by itself as in con.

The plan: for each tower colour, the most isolated block of that colour is the base, the others
are brought to it one by one, most isolated first. A failed pick is retried, a block that fell is
picked again from where it lies, and a block is given up after three failed attempts.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.messages import NO_SUGGESTION, NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource
from teleop_drake.se3 import rotation_log, workspace_device_rotation

R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper approach axis pointing down, fingers along y


@dataclass(frozen=True)
class Skill:
    speed: float  # fraction of full deflection it uses
    gain: float  # deflection per metre of error (and per radian)
    delay: float  # s between seeing and acting
    velocity_noise: float  # relative, per axis, slowly varying
    pointing_noise: float  # m, per attempt, horizontal
    yaw_noise: float  # rad, per attempt
    patience: float  # s it waits for a ghost on its target before going on alone
    place_clearance: float  # m above the tower it opens the gripper at (con)


SKILLS = {
    "novice": Skill(0.6, 10.0, 0.35, 0.35, 0.006, np.deg2rad(8), 4.0, 0.008),
    "intermediate": Skill(0.75, 8.0, 0.25, 0.2, 0.0035, np.deg2rad(5), 3.0, 0.005),
    "expert": Skill(0.9, 7.0, 0.18, 0.1, 0.002, np.deg2rad(3), 2.5, 0.003),
}
HOVER = 0.15  # m above the target's top while lining up
GRASP_DEPTH = 0.015  # m the gripper centre goes below a block's top
ARRIVED = 0.006  # m: close enough to a pose the operator had in mind
ARRIVED_ANGLE = np.deg2rad(4)
ON_GHOST = 0.01  # m between a held block and its ghost when the operator lets go of it
HOVER_ANGLE = np.deg2rad(15)  # lining up above a target: the yaw is fixed on the way down
MAX_ATTEMPTS = 4  # failed attempts on a block before it is given up (for this round)
ROUNDS = 2  # rounds over the given-up blocks (the clutter changes as others are taken)
OPEN_FINGER = 0.04  # m from the gripper centre to an open finger, along y_G
PUSH = 0.04  # m a nudge pushes a block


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
    stacked: dict = field(default_factory=dict)  # colour -> blocks on its base, bottom up
    phase: str = "choose"
    phase_since: float = 0.0
    block: int = -1
    colour: str = ""
    aim: np.ndarray = field(default_factory=lambda: np.zeros(3))  # pointing error (x, y, yaw)
    goal: RigidTransform | None = None
    assist: bool = False
    closed: bool = False  # what it has commanded
    press_until: float = -1.0
    history: list = field(default_factory=list)  # (t, X_WG) seen, for the reaction delay
    noise: np.ndarray = field(default_factory=lambda: np.zeros(6))
    rounds: int = 1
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
        new.aim, new.noise = self.aim.copy(), self.noise.copy()
        new.rng = None
        return new

    def next(self) -> Mind:
        """The state for the next update (the old one stays as it was), with a generator for this
        step's draws."""
        new = copy.deepcopy(self)
        new.step = self.step + 1
        new.rng = np.random.default_rng((self.seed, new.step))
        return new


def block_top(p_WB, R_WB, size) -> np.ndarray:
    """The centre of a block's top face (world z up)."""
    return p_WB + [0.0, 0.0, (np.abs(R_WB) @ size)[2] / 2]


def block_yaw(R_WB: np.ndarray) -> float:
    """The yaw of a block's horizontal face axes (mod 90 degrees)."""
    up = int(np.argmax(np.abs(R_WB[2, :])))
    side = R_WB[:, (up + 1) % 3]
    return float(np.arctan2(side[1], side[0]))


def nearest_yaw(target: float, current: float, period: float = np.pi / 2) -> float:
    return current + (target - current + period / 2) % period - period / 2


def nearest_neighbour_offset(p_WB: np.ndarray, k: int) -> np.ndarray:
    """Block k's horizontal offset (x, y) from the nearest other block."""
    d = p_WB[k, :2] - np.delete(p_WB[:, :2], k, axis=0)
    return d[np.argmin(np.linalg.norm(d, axis=1))]


def isolation(p_WB: np.ndarray, k: int) -> float:
    """How far block k is from its nearest neighbour, horizontally."""
    return float(np.linalg.norm(nearest_neighbour_offset(p_WB, k)))


def away_from_neighbour(p_WB: np.ndarray, k: int) -> np.ndarray:
    """The horizontal unit vector (3,) from block k's nearest neighbour toward block k."""
    away = nearest_neighbour_offset(p_WB, k)
    return np.r_[away / max(np.linalg.norm(away), 1e-9), 0.0]


class SyntheticOperator(OperatorSource):
    """A simulated person at the device (see the module docstring).

    Input ports (the `SCENE_INPUTS` of operators/base.py): X_WG (AbstractValue[RigidTransform]);
        block_poses (AbstractValue[list[RigidTransform]]); suggestion (AbstractValue[Suggestion],
        only its ghost is looked at; unconnected in con); gripper_closed (1).
    Output ports: ``twist`` (6), ``buttons`` (4) — the shared operator contract.
    State: the base's (discrete); the Mind (abstract; None until the first update), set with the
        sample by the base's periodic unrestricted update.
    """

    def __init__(self, blocks, condition: str, skill: Skill, R_WD, seed: int = 0,
                 period: float = 0.01, colours=("blue", "pink")):
        super().__init__(period, dead_band=0.0)  # its twist is already a clean deflection
        self._blocks = blocks
        self._sizes = np.array([b.size for b in blocks], dtype=float)
        self._condition = condition
        self._skill = skill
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

    # Perception and planning --------------------------------------------------------------------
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

    def _first_mind(self, seen: Seen) -> Mind:
        bases, todo = {}, []
        for colour in self._colours:
            mine = [k for k, b in enumerate(self._blocks) if b.color == colour]
            mine.sort(key=lambda k: -isolation(seen.p_WB, k))
            if mine:
                bases[colour] = mine[0]
                todo += [(colour, k) for k in mine[1:]]
        return Mind(self._seed, bases, todo, stacked={c: [] for c in bases})

    def _tower_top(self, mind: Mind, seen: Seen, colour: str) -> np.ndarray:
        top = [mind.bases[colour], *mind.stacked[colour]][-1]
        return block_top(seen.p_WB[top], seen.R_WB[top], self._sizes[top])

    def _new_aim(self, mind: Mind) -> None:
        s = self._skill
        mind.aim = np.r_[mind.rng.normal(0.0, s.pointing_noise, 2), mind.rng.normal(0.0, s.yaw_noise)]

    def _goal_above(self, mind: Mind, seen: Seen, point: np.ndarray, yaw_of: int, height: float):
        """A gripper pose pointing down at `point` (+ the aim error), `height` above it, yawed to
        block `yaw_of`'s faces."""
        yaw_now = float(np.arctan2(seen.X_WG.rotation().matrix()[1, 0],
                                   seen.X_WG.rotation().matrix()[0, 0]))
        yaw = nearest_yaw(block_yaw(seen.R_WB[yaw_of]), yaw_now) + mind.aim[2]
        p = point + [mind.aim[0], mind.aim[1], height]
        return RigidTransform(RotationMatrix.MakeZRotation(yaw) @ RotationMatrix(R_DOWN), p)

    # The update -------------------------------------------------------------------------------
    def read(self, context, state):
        t = context.get_time()
        seen = self._look(context)
        mind = context.get_abstract_state(self._mind).get_value()
        mind = (self._first_mind(seen) if mind is None else mind).next()
        mind.history.append((t, seen.X_WG))
        while len(mind.history) > 1 and mind.history[1][0] <= t - self._skill.delay:
            mind.history.pop(0)
        self._decide(mind, seen, t)
        twist = self._servo(mind, seen) if mind.goal is not None and not mind.assist else np.zeros(6)
        buttons = np.zeros(NUM_BUTTONS)
        buttons[Button.ASSIST] = float(mind.assist)
        buttons[Button.GRIPPER] = float(t < mind.press_until)
        state.get_mutable_abstract_state(self._mind).set_value(mind)
        return twist, buttons

    def _servo(self, mind: Mind, seen: Seen) -> np.ndarray:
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

    def _arrived(self, mind: Mind, seen: Seen, tolerance: float = ARRIVED,
                 angle: float = ARRIVED_ANGLE) -> bool:
        X = seen.X_WG
        return (np.linalg.norm(X.translation() - mind.goal.translation()) < tolerance
                and np.linalg.norm(rotation_log(mind.goal.rotation() @ X.rotation().inverse()))
                < angle)

    def _still(self, mind: Mind, seen: Seen) -> bool:
        """The gripper has (nearly) stopped: under 1 mm of motion over the reaction delay."""
        return np.linalg.norm(seen.X_WG.translation() - mind.history[0][1].translation()) < 0.001

    def _go(self, mind: Mind, phase: str, t: float) -> None:
        mind.phase, mind.phase_since = phase, t

    def _toggle_gripper(self, mind: Mind, t: float) -> None:
        mind.closed = not mind.closed
        mind.press_until = t + 0.1

    def _ghost_on_block(self, seen: Seen, k: int) -> bool:
        if seen.ghost_kind != "grasp" or seen.ghost_p_WG is None:
            return False
        d = seen.ghost_p_WG - seen.p_WB[k]
        return np.linalg.norm(d[:2]) < 0.025 and abs(d[2]) < self._sizes[k].max()

    def _ghost_on_tower(self, mind: Mind, seen: Seen) -> bool:
        if seen.ghost_kind != "place" or seen.ghost_p_WO is None:
            return False
        top = self._tower_top(mind, seen, mind.colour)
        d = seen.ghost_p_WO - top
        return np.linalg.norm(d[:2]) < 0.015 and 0.0 < d[2] < self._sizes[mind.block].max()

    def _decide(self, mind: Mind, seen: Seen, t: float) -> None:  # noqa: C901 (a state machine)
        s = self._skill
        elapsed = t - mind.phase_since
        k = mind.block
        if mind.phase == "choose":
            mind.assist = False
            todo = [(c, b) for c, b in mind.todo if mind.attempts.get(b, 0) < MAX_ATTEMPTS]
            if not todo and mind.todo and mind.rounds < ROUNDS:  # try the hard ones again
                mind.rounds += 1
                mind.attempts = {}
                todo = list(mind.todo)
            if not todo:
                mind.goal = None
                self._go(mind, "done", t)
                return
            mind.colour, mind.block = todo[0]
            self._new_aim(mind)
            self._go(mind, "to_block", t)
        elif mind.phase == "to_block":
            top = block_top(seen.p_WB[k], seen.R_WB[k], self._sizes[k])
            mind.goal = self._goal_above(mind, seen, top, k, HOVER)
            if self._condition == "imp" and self._ghost_on_block(seen, k) and elapsed > 0.5:
                self._go(mind, "assist_grasp", t)
            elif self._arrived(mind, seen, 0.02, HOVER_ANGLE) or elapsed > 15.0:
                self._go(mind, "point_grasp" if self._condition == "exp" else "descend", t)
        elif mind.phase.startswith("nudge"):
            self._nudge(mind, seen, t, elapsed)
        elif mind.phase == "point_grasp":  # exp: pointing at it, waiting for its ghost
            if self._ghost_on_block(seen, k) and elapsed > s.delay:
                self._go(mind, "assist_grasp", t)
            elif elapsed > s.patience and mind.attempts.get(k, 0) % 2 == 0:
                self._go(mind, "point_side", t)  # nothing from above: try its most open side
            elif elapsed > s.patience:  # nothing offered there: nudge it, aim again, give up
                self._fail(mind, t, seen)
        elif mind.phase == "point_side":
            mind.goal = self._side_pointing(seen, k)
            if self._ghost_on_block(seen, k) and elapsed > 1.0:
                self._go(mind, "assist_grasp", t)
            elif elapsed > s.patience + 4.0:  # the way there, then waiting
                self._fail(mind, t, seen)
        elif mind.phase == "assist_grasp":  # until the robot has stopped at the block
            mind.assist = True
            to_ghost = (np.inf if seen.ghost_p_WG is None
                        else np.linalg.norm(seen.X_WG.translation() - seen.ghost_p_WG))
            # There when at the ghost, or stopped next to it (the ghost shifts a little as the
            # pointing gripper comes closer).
            if (to_ghost < ARRIVED or (to_ghost < 0.02 and self._still(mind, seen))) \
                    and elapsed > 1.5:
                mind.assist = False
                self._toggle_gripper(mind, t)
                self._go(mind, "closing", t)
            elif elapsed > 12.0:
                self._fail(mind, t)
        elif mind.phase == "descend":  # con (and imp without a ghost): down to the grasp itself
            top = block_top(seen.p_WB[k], seen.R_WB[k], self._sizes[k])
            mind.goal = self._goal_above(mind, seen, top, k, -GRASP_DEPTH)
            if self._condition == "imp" and self._ghost_on_block(seen, k):
                self._go(mind, "assist_grasp", t)
            elif self._arrived(mind, seen) or elapsed > 8.0:
                self._toggle_gripper(mind, t)
                self._go(mind, "closing", t)
        elif mind.phase == "closing":
            mind.goal = None
            if elapsed > 1.0:
                X = seen.X_WG
                mind.goal = RigidTransform(X.rotation(), X.translation() + [0, 0, HOVER])
                self._go(mind, "lift", t)
        elif mind.phase == "lift":
            if elapsed > 1.5:
                in_hand = np.linalg.norm(seen.p_WB[k] - seen.X_WG.translation()) < 0.04
                if in_hand:
                    self._new_aim(mind)
                    self._go(mind, "to_tower", t)
                else:
                    self._toggle_gripper(mind, t)  # open again and retry
                    self._fail(mind, t, seen)
        elif mind.phase == "to_tower":
            top = self._tower_top(mind, seen, mind.colour)
            base = mind.bases[mind.colour]
            mind.goal = self._goal_above(mind, seen, top, base, HOVER + self._sizes[k].max())
            if self._condition == "imp" and self._ghost_on_tower(mind, seen) and elapsed > 0.5:
                self._go(mind, "assist_place", t)
            elif self._arrived(mind, seen, 0.02, HOVER_ANGLE) or elapsed > 15.0:
                self._go(mind, "point_place" if self._condition == "exp" else "lower", t)
        elif mind.phase == "point_place":
            if self._ghost_on_tower(mind, seen) and elapsed > s.delay:
                self._go(mind, "assist_place", t)
            elif elapsed > s.patience:
                self._go(mind, "lower", t)  # no ghost there: place it by hand
        elif mind.phase == "assist_place":
            mind.assist = True
            # It lets go once it sees the block down on its ghost, as a person watching the block
            # would (waiting for the arm to stop there presses the block onto the tower, which then
            # slides as the fingers open), or once the arm has stopped short of it.
            on_ghost = (seen.ghost_p_WO is not None
                        and np.linalg.norm(seen.p_WB[k] - seen.ghost_p_WO) < ON_GHOST)
            if (on_ghost and elapsed > s.delay) or (self._still(mind, seen) and elapsed > 1.5) \
                    or elapsed > 12.0:
                mind.assist = False
                self._toggle_gripper(mind, t)
                self._go(mind, "releasing", t)
        elif mind.phase == "lower":  # carry the block down until it is just above the tower
            top = self._tower_top(mind, seen, mind.colour)
            base = mind.bases[mind.colour]
            bottom_in_G = (seen.p_WB[k] - seen.X_WG.translation())[2] - self._sizes[k].min() / 2
            mind.goal = self._goal_above(mind, seen, top, base, s.place_clearance - bottom_in_G)
            if self._condition == "imp" and self._ghost_on_tower(mind, seen):
                self._go(mind, "assist_place", t)
            elif self._arrived(mind, seen) or elapsed > 8.0:
                self._toggle_gripper(mind, t)
                self._go(mind, "releasing", t)
        elif mind.phase == "releasing":
            mind.goal = None
            if elapsed > 1.0:
                X = seen.X_WG
                mind.goal = RigidTransform(X.rotation(), X.translation() + [0, 0, 0.08])
                self._go(mind, "check_place", t)
        elif mind.phase == "check_place":
            if elapsed > 1.5:
                top = self._tower_top(mind, seen, mind.colour)
                d = seen.p_WB[k] - (top + [0, 0, self._sizes[k].min() / 2])
                if np.linalg.norm(d[:2]) < 0.015 and abs(d[2]) < 0.006:
                    mind.stacked[mind.colour].append(k)
                    mind.todo.remove((mind.colour, k))
                    self._go(mind, "choose", t)
                else:
                    self._fail(mind, t)

    def _fail(self, mind: Mind, t: float, seen: Seen | None = None) -> None:
        """This attempt failed: count it; the block stays on the list (picked from where it lies).
        After every second failure on a block it is nudged out of its neighbours' way first."""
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

    def _side_pointing(self, seen: Seen, k: int) -> RigidTransform:
        """Pointing at block k's side that faces away from its nearest neighbour, from 20 cm out
        and a little above (the approach tilted 30 degrees down), fingers closing horizontally."""
        out = away_from_neighbour(seen.p_WB, k)
        tilt = np.deg2rad(30)
        z = -np.cos(tilt) * out + np.sin(tilt) * np.array([0.0, 0.0, -1.0])
        y = np.cross([0.0, 0.0, 1.0], out)
        R = np.column_stack([np.cross(y, z), y, z])
        target = seen.p_WB[k] + out * self._sizes[k].min() / 2
        return RigidTransform(RotationMatrix(R), target - 0.20 * z)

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
        if self._arrived(mind, seen, 0.01, HOVER_ANGLE) or elapsed > 6.0:
            self._go(mind, after, t)


def make_synthetic_factory(blocks, condition: str, skill: str = "intermediate", seed: int = 0):
    """A SourceFactory for build_teleop: the synthetic operator for these blocks and condition,
    driving in the device axes of the workspace view."""
    if skill not in SKILLS:
        raise ValueError(f"unknown skill '{skill}'; use one of {', '.join(SKILLS)}")

    def factory(scenario, meshcat):
        m = scenario.meshcat
        R_WD = workspace_device_rotation(m.workspace_camera_position, m.workspace_camera_target)
        return SyntheticOperator(blocks, condition, SKILLS[skill], R_WD, seed, scenario.control.period)

    return factory
