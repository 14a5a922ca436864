"""Driving from the browser: Meshcat key bindings as an operator source.

Meshcat reports key *presses* (a click count per bound key, which the browser's key repeat keeps
incrementing while a key is held), not key releases. So a press makes its axis or button active for
`hold_time` seconds, and each repeat extends it; `hold_time` covers the OS's initial repeat delay
(about 0.5 s) so a held key drives continuously. Each binding also appears as a button in the
Meshcat control panel, which can be clicked with the mouse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource


@dataclass(frozen=True)
class Key:
    label: str
    code: str  # JavaScript KeyboardEvent.code
    axis: int | None = None  # twist index [wx, wy, wz, vx, vy, vz]
    sign: float = 1.0
    button: Button | None = None


KEYS = (
    Key("forward (W)", "KeyW", axis=4),
    Key("back (S)", "KeyS", axis=4, sign=-1),
    Key("left (A)", "KeyA", axis=3, sign=-1),
    Key("right (D)", "KeyD", axis=3),
    Key("up (R)", "KeyR", axis=5),
    Key("down (F)", "KeyF", axis=5, sign=-1),
    Key("pitch down (I)", "KeyI", axis=0),
    Key("pitch up (K)", "KeyK", axis=0, sign=-1),
    Key("roll left (U)", "KeyU", axis=1, sign=-1),
    Key("roll right (O)", "KeyO", axis=1),
    Key("yaw left (J)", "KeyJ", axis=2),
    Key("yaw right (L)", "KeyL", axis=2, sign=-1),
    Key("assist, hold (Space)", "Space", button=Button.ASSIST),
    Key("gripper (G)", "KeyG", button=Button.GRIPPER),
    Key("swap view (V)", "KeyV", button=Button.VIEW),
    Key("home (H)", "KeyH", button=Button.HOME),
)
# A press of a toggle button counts once, however long the key repeats.
TOGGLE_HOLD_TIME = 0.05


class KeyboardSource(OperatorSource):
    """Keys bound in Meshcat (see `KEYS`), at `speed` of full deflection. `meshcat` may be a list
    (the two views): keys count in whichever view has the keyboard focus.

    Output ports: ``twist`` (6), ``buttons`` (4) — the shared operator contract.
    State (discrete, besides the base's): the click count last seen per key (len(KEYS)); until
        when each key counts as held (len(KEYS), s).
    """

    def __init__(self, meshcat, period: float = 0.01, hold_time: float = 0.55, speed: float = 0.7):
        super().__init__(period, dead_band=0.0)
        self._meshcats = list(meshcat) if isinstance(meshcat, list | tuple) else [meshcat]
        self._hold_time = hold_time
        self._speed = speed
        for m in self._meshcats:
            for key in KEYS:
                m.AddButton(key.label, key.code)
        # Declared state: the click counts last seen, and until when each key counts as held.
        self._clicks = self.DeclareDiscreteState(len(KEYS))
        self._held_until = self.DeclareDiscreteState(np.full(len(KEYS), -1.0))

    def read(self, context, state):
        t = context.get_time()
        seen = context.get_discrete_state(self._clicks).get_value()
        held_until = context.get_discrete_state(self._held_until).get_value().copy()
        clicks = np.array([sum(m.GetButtonClicks(k.label) for m in self._meshcats) for k in KEYS],
                          dtype=float)
        for i, key in enumerate(KEYS):
            if clicks[i] > seen[i]:
                hold = self._hold_time
                if key.button is not None and key.button != Button.ASSIST:
                    hold = TOGGLE_HOLD_TIME if held_until[i] < t else held_until[i] - t
                held_until[i] = t + hold
        state.get_mutable_discrete_state(self._clicks).SetFromVector(clicks)
        state.get_mutable_discrete_state(self._held_until).SetFromVector(held_until)
        twist = np.zeros(6)
        buttons = np.zeros(NUM_BUTTONS)
        for i, key in enumerate(KEYS):
            if held_until[i] > t:
                if key.axis is not None:
                    twist[key.axis] += key.sign * self._speed
                else:
                    buttons[key.button] = 1.0
        return twist, buttons

    def remove_bindings(self):
        for m in self._meshcats:
            for key in KEYS:
                m.DeleteButton(key.label)
