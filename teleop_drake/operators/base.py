"""The port contract every operator source shares, and the sample clean-up they all apply.

Every source outputs
  - ``twist``: 6 numbers [wx, wy, wz, vx, vy, vz] in the *device* frame (x right, y forward, z up, as
    pyspacemouse's HID_Z_UP), normalised to [-1, 1], dead band already applied;
  - ``buttons``: 4 levels (1 held, 0 released), indexed by `Button`;
  - ``input_lost``: 1 while the device has given no fresh sample for `SILENCE_TIMEOUT` (then the
    twist is zero and the buttons released), for the page ("input lost") and the recorders;
so nothing downstream knows which device is in use. Sources hold their latest sample in declared
discrete state, refreshed by a periodic unrestricted update (so a source may also keep abstract
state of its own); the output calcs only copy that state. Drake runs unrestricted updates before
discrete ones due at the same instant, so the control systems' updates at t see the sample read
at t.

Stop on silence: a device source says how old its sample is (the time since the device last gave
something new: a SpaceMouse report, a page heartbeat, a replayed line). A driver that keeps
returning the same report, a device that blocks, a browser tab closed or hidden, a replay file
that ends: after `SILENCE_TIMEOUT` without a fresh sample the source holds still, and moves again
on the next fresh one. The rule is here, once; the sources only stamp their samples.
"""

from __future__ import annotations

import logging

import numpy as np
from pydrake.systems.framework import LeafSystem

from teleop_drake.messages import NUM_BUTTONS

log = logging.getLogger(__name__)

# Without a fresh device sample for this long, a source holds still (as MoveIt Servo halts when
# commands stop arriving): s.
SILENCE_TIMEOUT = 0.1


def sanitize_twist(raw, dead_band: float) -> tuple[np.ndarray, bool]:
    """Returns (twist, ok). Non-finite samples give zeros and ok=False; values are clipped to
    [-1, 1]; each axis gets a dead band rescaled so the output is continuous at its edge."""
    twist = np.asarray(raw, dtype=float).reshape(6)
    if not np.all(np.isfinite(twist)):
        return np.zeros(6), False
    twist = np.clip(twist, -1.0, 1.0)
    magnitude = np.maximum(np.abs(twist) - dead_band, 0.0) / (1.0 - dead_band)
    return np.sign(twist) * magnitude, True


# Inputs a closed-loop operator may declare (a scripted or synthetic one watches the scene); the
# diagram connects each one a source declares, and no other.
SCENE_INPUTS = {
    "X_WG": "the measured gripper pose (AbstractValue[RigidTransform])",
    "block_poses": "the blocks' poses (AbstractValue[list[RigidTransform]]), in scene order",
    "gripper_closed": "1 while the gripper is commanded closed (1)",
    "suggestion": "the assistance's offer (AbstractValue[Suggestion]), in exp and imp only",
}


def scene_inputs(source: LeafSystem) -> dict:
    """{name: input port} of the `SCENE_INPUTS` that `source` declared."""
    return {name: source.GetInputPort(name) for name in SCENE_INPUTS if source.HasInputPort(name)}


class OperatorSource(LeafSystem):
    """Base of all operator sources.

    Output ports: ``twist`` (6), ``buttons`` (4), ``input_lost`` (1); see the module docstring.
    State (discrete): the latest sanitised twist (6) and buttons (4); the count of rejected
        samples (1); the time of the last fresh sample (1, s; -inf before the first); whether
        the input is lost (1; 1 until the first fresh sample); plus whatever a subclass declares.
    Subclasses implement `read(context, state)`, called every `period` from one unrestricted
    update: `context` is the current state, `state` the next one (it starts as a copy of the
    current one), where a subclass writes its own declared state, discrete or abstract. It returns
    ``(twist_raw, buttons)`` for a sample it computes (always fresh: scripted and synthetic
    operators), or ``(twist_raw, buttons, age)`` for a device's, `age` being the seconds since the
    device last gave a fresh sample. The result is sanitised (NaN rejected, clipped, dead band),
    zeroed when the input is lost, and stored in discrete state.

    `stops_on_release`: whether the twist falling to zero means the operator let go (a key
    released), so the diagram stops the arm at once (`control.stop.StopOnRelease`); False for
    sources that pass through zero on their way.
    """

    stops_on_release = False

    def __init__(self, period: float, dead_band: float):
        super().__init__()
        self._dead_band = dead_band
        self._twist = self.DeclareDiscreteState(6)
        self._buttons = self.DeclareDiscreteState(NUM_BUTTONS)
        self._rejected = self.DeclareDiscreteState(1)  # count of non-finite samples
        self._sample_time = self.DeclareDiscreteState([-np.inf])
        # Lost until the first fresh sample: a session waiting for its page warns of nothing.
        self._lost = self.DeclareDiscreteState([1.0])
        self.DeclareStateOutputPort("twist", self._twist)
        self.DeclareStateOutputPort("buttons", self._buttons)
        self.DeclareStateOutputPort("input_lost", self._lost)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def read(self, context, state) -> tuple:
        raise NotImplementedError(
            f"{type(self).__name__} must implement read(context, state) -> (twist, buttons) or "
            "(twist, buttons, age)")

    def help_rows(self) -> tuple[tuple[str, str], ...]:
        """(control, what it does) rows for the page's help panel; none for a computed operator."""
        return ()

    def _update(self, context, state):
        raw, buttons, *age = self.read(context, state)
        t = context.get_time()
        age = float(age[0]) if age else 0.0
        # An age of exactly the timeout is silence; ages are differences of clock readings, so
        # allow for their rounding. NaN counts as lost.
        lost = not age < SILENCE_TIMEOUT - 1e-9
        was_lost = context.get_discrete_state(self._lost).GetAtIndex(0) > 0.5
        if lost and not was_lost:
            log.warning("%s: input lost (no fresh sample for %.1f s); holding still until it "
                        "comes back.", self.GetSystemName(), SILENCE_TIMEOUT)
        twist, ok = sanitize_twist(raw, self._dead_band)
        rejected = context.get_discrete_state(self._rejected).GetAtIndex(0)
        if not ok:
            if rejected == 0:
                log.warning("%s: non-finite input %s rejected; holding still.",
                            self.GetSystemName(), raw)
            state.get_mutable_discrete_state(self._rejected).SetFromVector([rejected + 1])
        buttons = np.asarray(buttons, dtype=float).reshape(NUM_BUTTONS)
        buttons = np.where(np.isfinite(buttons) & (buttons > 0.5), 1.0, 0.0)
        if lost:
            twist, buttons = np.zeros(6), np.zeros(NUM_BUTTONS)
        else:
            state.get_mutable_discrete_state(self._sample_time).SetFromVector([t - age])
        state.get_mutable_discrete_state(self._lost).SetFromVector([float(lost)])
        state.get_mutable_discrete_state(self._twist).SetFromVector(twist)
        state.get_mutable_discrete_state(self._buttons).SetFromVector(buttons)

    def rejected_count(self, context) -> int:
        """How many samples were rejected as non-finite (for diagnostics and tests)."""
        return int(context.get_discrete_state(self._rejected).GetAtIndex(0))

    def sample_time(self, context) -> float:
        """When (simulated time) the last fresh sample was taken; -inf before the first."""
        return float(context.get_discrete_state(self._sample_time).GetAtIndex(0))
