"""A gamepad, read by the browser's Gamepad API on the operator's page (`--input gamepad`).

The page sends the pad's axes and buttons as the API gives them (`operators.browser_input`); the
mapping to the twist is here, for the W3C "standard" mapping (Xbox layout; a PlayStation pad's
cross, circle, square and triangle are A, B, X and Y):

  left stick          move right/left (vx) and forward/back (vy)
  right trigger/left  up (vz) / down
  right stick         yaw left/right (wz, stick x) and pitch down/up (wx, stick forward/back)
  right/left bumper   roll right/left (wy)
  A                   gripper: open / close
  B, hold             assist: drive to the ghost
  X or Y              swap view
  Start or Back       home

Each axis has a dead band (sticks rarely rest at exactly 0), rescaled so the output is continuous.
"""

from __future__ import annotations

import numpy as np

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource
from teleop_drake.operators.browser_input import BrowserInput, Gamepad

# Standard-mapping indices (https://w3c.github.io/gamepad/#remapping).
LEFT_X, LEFT_Y, RIGHT_X, RIGHT_Y = 0, 1, 2, 3  # axes; y is +1 with the stick pulled back
A, B, X, Y, LB, RB, LT, RT, BACK, START = range(10)  # buttons
DEAD_BAND = 0.15
PRESSED = 0.5  # a button's value from which it counts as held

HELP = (
    ("left stick", "move right / left, forward / back"),
    ("right trigger / left trigger", "up / down"),
    ("right stick", "yaw (sideways), pitch (forward / back)"),
    ("right / left bumper", "roll right / left"),
    ("A", "gripper: open / close"),
    ("B, hold", "assist: drive to the ghost"),
    ("X or Y", "swap view"),
    ("Start or Back", "home"),
    ("no gamepad?", "press any of its buttons with this page in front"),
)


def gamepad_sample(pad: Gamepad) -> tuple[np.ndarray, np.ndarray]:
    """The standard mapping (module docstring): a pad -> (twist [wx, wy, wz, vx, vy, vz] in the
    device frame, x right, y forward, z up; buttons), before the dead band."""

    def axis(i):
        return pad.axes[i] if i < len(pad.axes) else 0.0

    def value(i):
        return pad.buttons[i] if i < len(pad.buttons) else 0.0

    twist = np.array([-axis(RIGHT_Y), value(RB) - value(LB), -axis(RIGHT_X),
                      axis(LEFT_X), -axis(LEFT_Y), value(RT) - value(LT)])
    buttons = np.zeros(NUM_BUTTONS)
    buttons[Button.GRIPPER] = value(A) > PRESSED
    buttons[Button.ASSIST] = value(B) > PRESSED
    buttons[Button.VIEW] = max(value(X), value(Y)) > PRESSED
    buttons[Button.HOME] = max(value(BACK), value(START)) > PRESSED
    return twist, buttons


class GamepadSource(OperatorSource):
    """The page's gamepad as an operator source (standard mapping, dead band, sensitivity).

    Output ports: ``twist`` (6), ``buttons`` (4), ``input_lost`` (1) — the operator contract.
        The input is lost while the page is silent (closed, hidden) or has no gamepad.
    State: the base's (the latest sample and its time). `browser_input` is the device, outside the
        simulator: each update drains it, so every context of a diagram drains the same page.
    """

    def __init__(self, browser_input: BrowserInput, period: float = 0.01,
                 dead_band: float = DEAD_BAND, linear_sensitivity: float = 1.0,
                 angular_sensitivity: float = 1.0):
        super().__init__(period, dead_band)
        self._input = browser_input
        self._gain = np.array([angular_sensitivity] * 3 + [linear_sensitivity] * 3)

    @property
    def browser_input(self) -> BrowserInput:
        return self._input

    def read(self, context, state):
        sample = self._input.drain()
        if sample.gamepad is None:
            return np.zeros(6), np.zeros(NUM_BUTTONS), np.inf
        twist, buttons = gamepad_sample(sample.gamepad)
        return self._gain * twist, buttons, sample.age

    def help_rows(self):
        return HELP
