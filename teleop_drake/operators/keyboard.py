"""Driving from the browser's keyboard, two ways.

On the operator's page (`viz.operator_page`, the URL `run` prints) the page captures ``keydown``
and ``keyup`` and reports the keys held (`operators.browser_input`): a key drives exactly while it
is held, and stops at the first control tick after its release. Once the page has reported, its
heartbeat is the keyboard's: a page closed or hidden is silence, and the arm holds still
(`operators.base`).

In Meshcat's own page (its URL opened directly, or its view clicked so that it has the keyboard
focus), Meshcat's key bindings are the fallback. Meshcat reports key *presses* only (a click count
per bound key, which the browser's key repeat keeps incrementing while a key is held), not
releases. So a press makes its axis or button active for `hold_time` seconds, and each repeat
extends it; `hold_time` covers the OS's initial repeat delay (about 0.5 s) so a held key drives
continuously, and also bounds how long a key drives once the presses stop. Each binding also
appears as a button in the Meshcat control panel, which can be clicked with the mouse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource
from teleop_drake.operators.browser_input import BrowserInput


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


def _help_rows(keys) -> tuple[tuple[str, str], ...]:
    """("W / S", "forward / back")-style rows: an axis's two keys share one."""

    def split(key):  # "forward (W)" -> ("W", "forward")
        what, name = key.label[:-1].rsplit(" (", 1)
        return name, what

    rows, i = [], 0
    while i < len(keys):
        name, what = split(keys[i])
        if keys[i].axis is not None and i + 1 < len(keys) and keys[i + 1].axis == keys[i].axis:
            other, other_what = split(keys[i + 1])
            prefix = what.split(" ")[0] + " " if " " in what else ""  # "pitch down / up"
            rows.append((f"{name} / {other}", f"{what} / {other_what.removeprefix(prefix)}"))
            i += 2
        else:
            rows.append((name, what))
            i += 1
    return tuple(rows)


HELP = _help_rows(KEYS)
# A press of a toggle button counts once, however long the key repeats.
TOGGLE_HOLD_TIME = 0.05


class KeyboardSource(OperatorSource):
    """The keys of `KEYS`, at `speed` of full deflection: held on the operator's page
    (`browser_input`), or pressed in Meshcat (its bindings, the fallback). `meshcat` may be a list
    (the two views): Meshcat's keys count in whichever view has the keyboard focus. A key counts
    as held when either says so.

    Output ports: ``twist`` (6), ``buttons`` (4), ``input_lost`` (1) — the operator contract.
        Until the page first reports, the input counts as fresh (Meshcat's presses each drive
        `hold_time` at most); from then on it is lost while the page is silent.
    State (discrete, besides the base's): the Meshcat click count last seen per key (len(KEYS));
        until when each key counts as held after its last Meshcat press (len(KEYS), s). The page
        is the device, outside the simulator: each update drains it.
    A key is on or off, so a twist falling to zero is a release: `stops_on_release`.
    """

    stops_on_release = True

    def __init__(self, meshcat, period: float = 0.01, hold_time: float = 0.55, speed: float = 0.7,
                 browser_input: BrowserInput | None = None):
        super().__init__(period, dead_band=0.0)
        self._meshcats = list(meshcat) if isinstance(meshcat, list | tuple) else [meshcat]
        self._hold_time = hold_time
        self._speed = speed
        self._input = BrowserInput() if browser_input is None else browser_input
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
        page = self._input.drain()
        twist = np.zeros(6)
        buttons = np.zeros(NUM_BUTTONS)
        for i, key in enumerate(KEYS):
            if held_until[i] > t or key.code in page.keys:
                if key.axis is not None:
                    twist[key.axis] += key.sign * self._speed
                else:
                    buttons[key.button] = 1.0
        return twist, buttons, page.age if page.heard else 0.0

    @property
    def browser_input(self) -> BrowserInput:
        """Where the operator's page reports its keys."""
        return self._input

    def help_rows(self):
        return HELP

    def remove_bindings(self):
        for m in self._meshcats:
            for key in KEYS:
                m.DeleteButton(key.label)
