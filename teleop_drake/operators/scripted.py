"""Operator sources for tests and headless runs: a function of time, and a canned demo drive."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource
from teleop_drake.se3 import R_WD_WORKSPACE, rotation_log

Script = Callable[[float], tuple[Sequence[float], Sequence[float]]]


class ScriptedSource(OperatorSource):
    """Plays `script(t) -> (twist, buttons)`, sampled every `period`.

    With `closed_loop=True` the script is `script(t, X_WG) -> (twist, buttons)` and sees the
    measured gripper pose, like an operator watching the screen.

    Input ports (closed loop only): X_WG (AbstractValue[RigidTransform]).
    Output ports: ``twist`` (6), ``buttons`` (4) — the shared operator contract.
    State: the base's (the latest sample); `script` must be a pure function of its arguments.
    """

    def __init__(
        self, script, period: float = 0.01, dead_band: float = 0.0, closed_loop: bool = False
    ):
        super().__init__(period, dead_band)
        self._script = script
        self._closed_loop = closed_loop
        if closed_loop:
            self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))

    def read(self, context, state):
        if self._closed_loop:
            return self._script(context.get_time(), self.GetInputPort("X_WG").Eval(context))
        return self._script(context.get_time())


@dataclass
class Waypoint:
    """From time `start` on, servo the gripper to `X_WG` (or hold still when None) with the gripper
    `closed` or open; with `assist` the assist button is held instead of servoing."""

    start: float
    X_WG: RigidTransform | None
    closed: bool = False
    assist: bool = False


def waypoint_script(
    waypoints: Sequence[Waypoint],
    R_WD: RotationMatrix = R_WD_WORKSPACE,
    gain: float = 8.0,
    press_time: float = 0.1,
):
    """A closed-loop script (t, X_WG) -> (twist, buttons) in the device axes of the workspace view
    whose device frame is R_WD (see `Teleop.R_WD_workspace`): a
    proportional servo to the current waypoint, saturating at full deflection, and a gripper press
    at the start of each waypoint whose `closed` differs from the one before. A pure function of its
    inputs, so it needs no state of its own."""
    R_DW = R_WD.inverse()

    def script(t: float, X_WG: RigidTransform):
        buttons = np.zeros(NUM_BUTTONS)
        active = [w for w in waypoints if w.start <= t]
        if not active:
            return np.zeros(6), buttons
        target = active[-1]
        previous_closed = active[-2].closed if len(active) > 1 else False
        if target.closed != previous_closed and t < target.start + press_time:
            buttons[Button.GRIPPER] = 1.0
        if target.assist:
            buttons[Button.ASSIST] = 1.0
        if target.assist or target.X_WG is None:
            return np.zeros(6), buttons
        dp_W = target.X_WG.translation() - X_WG.translation()
        dtheta_W = rotation_log(target.X_WG.rotation() @ X_WG.rotation().inverse())
        twist = np.concatenate([R_DW @ (gain * dtheta_W), R_DW @ (gain * dp_W)])
        return np.clip(twist, -1.0, 1.0), buttons

    return script


@dataclass
class Segment:
    """From `start` to `end` seconds: hold `twist` (device frame) and the named buttons."""

    start: float
    end: float
    twist: tuple = (0, 0, 0, 0, 0, 0)
    buttons: tuple[Button, ...] = ()


def segment_script(segments: Sequence[Segment]) -> Script:
    """A script that is the sum of the segments active at time t (zero outside all of them)."""

    def script(t: float):
        twist = np.zeros(6)
        buttons = np.zeros(NUM_BUTTONS)
        for s in segments:
            if s.start <= t < s.end:
                twist += s.twist
                buttons[list(s.buttons)] = 1.0
        return twist, buttons

    return script


# The `--input scripted` drive, in device axes [wx, wy, wz, vx, vy, vz] (x right, y forward, z up):
# forward and down over the clutter, a yaw and a roll, sideways, close and open the gripper, then
# home. It repeats every 12 s so runs of any duration keep moving.
DEMO_PERIOD = 12.0
DEMO_SEGMENTS = [
    Segment(0.0, 1.5, twist=(0, 0, 0, 0, 0.8, -0.4)),
    Segment(1.5, 2.5, twist=(0, 0, 0.7, 0, 0, -0.5)),
    Segment(2.5, 3.5, twist=(0.5, 0, 0, 0.8, 0, 0)),
    Segment(3.5, 4.5, twist=(0, 0, -0.7, -0.8, 0, 0)),
    Segment(4.5, 4.7, buttons=(Button.GRIPPER,)),
    Segment(6.0, 6.2, buttons=(Button.GRIPPER,)),
    Segment(6.5, 8.0, twist=(0, 0.4, 0, 0, -0.5, 0.6)),
    Segment(8.5, 8.7, buttons=(Button.HOME,)),
]


def demo_script(t: float):
    return segment_script(DEMO_SEGMENTS)(t % DEMO_PERIOD)
