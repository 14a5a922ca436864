"""What the operator's page reports: the keys held on it and its gamepad, as a device.

The page (`viz.operator_page`) captures ``keydown``/``keyup`` and reads the browser's Gamepad API,
and POSTs its whole input on every change plus a heartbeat every `HEARTBEAT_S` (see the page's
script). The page server's thread hands each report to `BrowserInput.report`; the keyboard and
gamepad sources `drain` it in their periodic update, as the SpaceMouse source drains its reader.
A report stamps the input fresh; a page that closes or hides stops reporting (a hidden one says
so first), so its input ages and the source holds still (`operators.base`).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

# The page reports at least this often while it is open and visible (s): well inside the silence
# timeout (0.1 s), so one late heartbeat is not silence.
HEARTBEAT_S = 0.04
MAX_KEYS = 32  # more at once is not a keyboard
MAX_AXES, MAX_BUTTONS = 16, 32  # the Gamepad API's standard mapping has 4 and 17


@dataclass(frozen=True)
class Gamepad:
    """A gamepad's state as the Gamepad API gives it: axes in [-1, 1], button values in [0, 1]
    (triggers are analog), and its mapping ("standard" when the browser knows the pad)."""

    axes: tuple[float, ...]
    buttons: tuple[float, ...]
    mapping: str = "standard"


@dataclass(frozen=True)
class BrowserSample:
    """What the page reported since the last drain: the keys held (or pressed and released
    since), the gamepad (None: none connected), whether the page has ever reported, and the
    seconds since it last did (inf: never, or it said it was hidden)."""

    keys: frozenset[str]
    gamepad: Gamepad | None
    heard: bool
    age: float


def _numbers(values, limit: int, what: str) -> tuple[float, ...]:
    if not isinstance(values, list) or len(values) > limit:
        raise ValueError(f"{what} must be a list of at most {limit} numbers")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{what} must hold finite numbers, not {v!r}")
        out.append(float(v))
    return tuple(out)


def parse_report(payload: dict) -> tuple[frozenset[str], Gamepad | None, bool]:
    """(keys, gamepad, visible) from a page report ``{"keys": [KeyboardEvent.code, ...],
    "gamepad": {"axes": [...], "buttons": [...], "mapping": str} or null, "visible": bool}``;
    ValueError naming what is wrong."""
    keys = payload.get("keys", [])
    if (not isinstance(keys, list) or len(keys) > MAX_KEYS
            or not all(isinstance(k, str) and 0 < len(k) <= 32 for k in keys)):
        raise ValueError(f"keys must be a list of at most {MAX_KEYS} KeyboardEvent.code strings")
    pad = payload.get("gamepad")
    gamepad = None
    if pad is not None:
        if not isinstance(pad, dict):
            raise ValueError("gamepad must be an object {axes, buttons, mapping} or null")
        gamepad = Gamepad(_numbers(pad.get("axes", []), MAX_AXES, "gamepad axes"),
                          _numbers(pad.get("buttons", []), MAX_BUTTONS, "gamepad buttons"),
                          str(pad.get("mapping", "")))
    visible = payload.get("visible", True)
    if not isinstance(visible, bool):
        raise ValueError("visible must be true or false")
    return frozenset(keys), gamepad, visible


class BrowserInput:
    """The page's input, shared between the page server's thread (`report`) and the simulator's
    (`drain`). Outside the simulator like the SpaceMouse reader: every context draining it sees
    the one page. `clock` stamps the reports (a test passes its own)."""

    def __init__(self, clock=time.monotonic):
        self._clock = clock
        self._lock = threading.Lock()
        self._keys: frozenset[str] = frozenset()
        self._pressed: set[str] = set()  # keys that went down since the last drain
        self._gamepad: Gamepad | None = None
        self._pad_pressed = np.zeros(0)  # the highest button values since the last drain
        self._heard_at: float | None = None

    def report(self, payload: dict) -> None:
        """A report from the page (see `parse_report`; ValueError when malformed). A hidden page
        releases everything and counts as silent at once."""
        keys, gamepad, visible = parse_report(payload)
        if not visible:
            keys, gamepad = frozenset(), None
        with self._lock:
            self._heard_at = self._clock() if visible else -math.inf
            self._pressed |= keys - self._keys  # a key held on does not outlast its keyup
            self._keys = keys
            self._gamepad = gamepad
            if gamepad is not None:
                values = np.asarray(gamepad.buttons)
                if len(self._pad_pressed) != len(values):  # another pad since the last drain
                    self._pad_pressed = np.zeros(len(values))
                self._pad_pressed = np.maximum(self._pad_pressed, values)

    def drain(self) -> BrowserSample:
        """The latest report, with every key and gamepad button pressed since the last drain (so
        a tap between two control ticks is never lost; a key released since then, pressed
        before, is not held any more)."""
        with self._lock:
            keys = self._keys | self._pressed
            self._pressed = set()
            gamepad = self._gamepad
            if gamepad is not None and len(self._pad_pressed) == len(gamepad.buttons):
                gamepad = Gamepad(gamepad.axes, tuple(self._pad_pressed.tolist()), gamepad.mapping)
            self._pad_pressed = np.zeros(0)
            heard = self._heard_at is not None
            age = self._clock() - self._heard_at if heard else math.inf
            return BrowserSample(keys, gamepad, heard, age)
