"""The gripper command: the operator's gripper button toggles a ramped finger setpoint."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from teleop_drake.messages import NUM_BUTTONS, Button


class GripperCommand(LeafSystem):
    """Toggles the gripper on each press of the gripper button and ramps the finger setpoint.

    The setpoint moves at `speed` toward `open_position` or 0 (closed). When fingers close on a block
    they stop at its width while the setpoint goes on to 0, so the PD controller squeezes with its
    effort limit: a force-limited grasp, as on the real hand.

    Input ports: buttons (4).
    Output ports: finger_desired_state (2): [q, v] of panda_finger_joint1.
        closed (1): 1 when the last command was "close".
    State (discrete): [setpoint, closed, previous gripper button].
    """

    def __init__(self, period: float, open_position: float = 0.04, speed: float = 0.1):
        super().__init__()
        self._period = period
        self._open = open_position
        self._speed = speed
        self.DeclareVectorInputPort("buttons", NUM_BUTTONS)
        self._state = self.DeclareDiscreteState([open_position, 0.0, 0.0])
        self.DeclareVectorOutputPort(
            "finger_desired_state", 2, self._calc_desired_state,
            prerequisites_of_calc={self.discrete_state_ticket(self._state)},
        )
        self.DeclareVectorOutputPort(
            "closed", 1, lambda c, out: out.SetAtIndex(0, c.get_discrete_state(self._state)[1]),
            prerequisites_of_calc={self.discrete_state_ticket(self._state)},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def set_closed(self, context, closed: bool):
        setpoint = 0.0 if closed else self._open
        context.SetDiscreteState(self._state, [setpoint, float(closed), 0.0])

    def _calc_desired_state(self, context, output):
        setpoint, closed, _ = context.get_discrete_state(self._state).get_value()
        target = 0.0 if closed else self._open
        velocity = 0.0 if abs(target - setpoint) < 1e-9 else np.sign(target - setpoint) * self._speed
        output.SetFromVector([setpoint, velocity])

    def _update(self, context, discrete_state):
        setpoint, closed, previous = context.get_discrete_state(self._state).get_value()
        pressed = self.get_input_port(0).Eval(context)[Button.GRIPPER]
        if pressed > 0.5 and previous <= 0.5:
            closed = 0.0 if closed else 1.0
        target = 0.0 if closed else self._open
        step = self._speed * self._period
        setpoint = float(np.clip(target, setpoint - step, setpoint + step))
        discrete_state.set_value(self._state, [setpoint, closed, pressed])
