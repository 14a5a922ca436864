"""A 3Dconnexion SpaceMouse through pyspacemouse, read on a background thread.

The reader thread owns the HID device: it polls it, keeps the latest axes, and ORs every button press
since the last drain into the next sample (so a tap shorter than a control tick is never lost). The
`SpaceMouseSource` system drains that sample in its periodic update. When the device is unplugged
the sample goes to zero (the robot holds still), the session goes on, and the thread reopens the
device when it returns.

Each sample carries its age, for the stop on silence (`operators.base`). pyspacemouse returns its
last state whenever no new HID report came, stamping each report in ``state.t``; a deflected
SpaceMouse sends reports continuously, one at rest only on a change. So a read is fresh when
``state.t`` moved on, or when the axes are at rest (nothing to resend; held buttons are not
repeated either). A driver that keeps returning a deflected report with a stale ``t``, or a read
that blocks, ages the sample until the source holds still.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource

log = logging.getLogger(__name__)

# pyspacemouse button names -> our buttons. Two-button models: left toggles the gripper, right is
# assist (hold). The SpaceMouse Pro: keys 1-4 are assist, gripper, swap view, home.
BUTTON_MAP = {
    "LEFT": Button.GRIPPER,
    "RIGHT": Button.ASSIST,
    "BTN_1": Button.ASSIST,
    "BTN_2": Button.GRIPPER,
    "BTN_3": Button.VIEW,
    "BTN_4": Button.HOME,
}

HELP = (
    "No SpaceMouse could be opened. Check that it is plugged in; install the HID library with "
    "`sudo apt-get install libhidapi-hidraw0`; and give your user access to the device with the "
    "udev rule in the README (then unplug and replug it). Or drive with `--input keyboard`."
)


class SpaceMouseUnavailableError(RuntimeError):
    pass


def open_spacemouse():
    """Opens the first SpaceMouse with the HID_Z_UP axis convention (x right, y forward, z up)."""
    try:
        import pyspacemouse
    except (ImportError, OSError) as e:  # OSError: libhidapi missing
        raise SpaceMouseUnavailableError(f"{HELP} ({e})") from None
    try:
        return pyspacemouse.open(axis_convention=pyspacemouse.AxisConvention.HID_Z_UP)
    except Exception as e:  # pyspacemouse raises RuntimeError, easyhid may raise others
        raise SpaceMouseUnavailableError(f"{HELP} ({e})") from None


def sample_from_state(state, button_names) -> tuple[np.ndarray, np.ndarray]:
    """A pyspacemouse state -> (twist [roll, pitch, yaw, x, y, z], buttons)."""
    twist = np.array([state.roll, state.pitch, state.yaw, state.x, state.y, state.z], dtype=float)
    buttons = np.zeros(NUM_BUTTONS)
    for name, value in zip(button_names, state.buttons):
        if value and name in BUTTON_MAP:
            buttons[BUTTON_MAP[name]] = 1.0
    return twist, buttons


class SpaceMouseReader:
    """Background thread that owns the device; `drain()` returns the latest sample."""

    def __init__(self, opener=open_spacemouse, poll_period: float = 0.005, retry_period: float = 1.0,
                 clock=time.monotonic):
        self._opener = opener
        self._clock = clock  # of the samples' ages (a test passes its own)
        self._poll_period = poll_period
        self._retry_period = retry_period
        self._lock = threading.Lock()
        self._twist = np.zeros(6)
        self._buttons_held = np.zeros(NUM_BUTTONS)
        self._buttons_pressed = np.zeros(NUM_BUTTONS)
        self._connected = False
        self._fresh_at = -np.inf  # clock time of the last fresh read
        self._report_t = None  # the last report's state.t
        self._stop = threading.Event()
        self._device = None
        self._thread = threading.Thread(target=self._run, name="spacemouse", daemon=True)

    def start(self, device=None):
        """Starts the thread; `device` is an already opened device (from `open_spacemouse`)."""
        self._device = device
        self._connected = device is not None
        if device is not None:
            self._fresh_at = self._clock()  # it just answered when it was opened
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._close()

    @property
    def connected(self) -> bool:
        with self._lock:
            return self._connected

    def drain(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(twist, buttons, age): the latest sample, every button pressed since the last drain,
        and the seconds since the device last gave a fresh read."""
        with self._lock:
            buttons = np.maximum(self._buttons_held, self._buttons_pressed)
            self._buttons_pressed = np.zeros(NUM_BUTTONS)
            return self._twist.copy(), buttons, self._clock() - self._fresh_at

    def _run(self):
        while not self._stop.is_set():
            if self._device is None:
                try:
                    self._device = self._opener()
                    log.warning("SpaceMouse connected again.")
                    self._set_connected(True)
                except SpaceMouseUnavailableError:
                    self._stop.wait(self._retry_period)
                    continue
            try:
                state = self._device.read()
                names = [self._device.get_button_name(i) for i in range(len(state.buttons))]
                twist, buttons = sample_from_state(state, names)
                report_t = float(state.t)
            except Exception as e:  # unplugged: HID read errors surface as various exceptions
                log.warning("SpaceMouse lost (%s); holding still until it is back.", e)
                self._close()
                self._set_connected(False)
                continue
            with self._lock:
                if report_t != self._report_t or not np.any(twist):
                    self._fresh_at = self._clock()
                self._report_t = report_t
                self._twist = twist
                self._buttons_held = buttons
                self._buttons_pressed = np.maximum(self._buttons_pressed, buttons)
            time.sleep(self._poll_period)

    def _set_connected(self, connected: bool):
        with self._lock:
            self._connected = connected
            if not connected:
                self._twist = np.zeros(6)
                self._buttons_held = np.zeros(NUM_BUTTONS)
                self._buttons_pressed = np.zeros(NUM_BUTTONS)

    def _close(self):
        device, self._device = self._device, None
        if device is not None:
            try:
                device.close()
            except Exception:
                pass


class SpaceMouseSource(OperatorSource):
    """A SpaceMouse as an operator source (HID_Z_UP axes, dead band, clipping, sensitivity).

    Output ports: ``twist`` (6), ``buttons`` (4), ``input_lost`` (1) — the operator contract.
    State: the base's (the latest sample and its time). The reader is the device, outside the
        simulator: each update drains it, so every context of a diagram drains the same device;
        simulate one.
    """

    def __init__(
        self,
        reader: SpaceMouseReader,
        period: float = 0.01,
        dead_band: float = 0.08,
        linear_sensitivity: float = 1.0,
        angular_sensitivity: float = 1.0,
    ):
        super().__init__(period, dead_band)
        self._reader = reader
        self._gain = np.array([angular_sensitivity] * 3 + [linear_sensitivity] * 3)

    @property
    def reader(self) -> SpaceMouseReader:
        return self._reader

    def read(self, context, state):
        twist, buttons, age = self._reader.drain()
        return self._gain * twist, buttons, age

    def help_rows(self):
        return (("push, pull, tilt, twist the cap", "move and turn the gripper"),
                ("left button (or key 2)", "gripper: open / close"),
                ("right button (or key 1), hold", "assist: drive to the ghost"),
                ("key 3 / key 4 (SpaceMouse Pro)", "swap view / home"))
