"""The gripper command, the Panda's desired-state vector, and the measured gripper pose."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from teleop_drake.inputs.base import NUM_BUTTONS, Button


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


class PandaDesiredState(LeafSystem):
    """Orders the arm's and the finger's desired states as the plant's PD controllers expect.

    Input ports: arm_desired_state (14): [q (7), v (7)];
        finger_desired_state (2): [q, v] of panda_finger_joint1.
    Output ports: desired_state (16): [q_arm, q_finger, v_arm, v_finger] (actuator order).
    """

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("arm_desired_state", 14)
        self.DeclareVectorInputPort("finger_desired_state", 2)
        self.DeclareVectorOutputPort("desired_state", 16, self._calc)

    def _calc(self, context, output):
        arm = self.get_input_port(0).Eval(context)
        finger = self.get_input_port(1).Eval(context)
        output.SetFromVector(np.concatenate([arm[:7], finger[:1], arm[7:], finger[1:]]))


class GripperPoseSensor(LeafSystem):
    """The measured pose of the gripper frame G, read from the plant's body poses.

    Input ports: body_poses (AbstractValue[list[RigidTransform]]), from the plant.
    Output ports: X_WG (AbstractValue[RigidTransform]).
    """

    def __init__(self, plant, gripper_frame):
        super().__init__()
        self._body_index = int(gripper_frame.body().index())
        self._X_BG = gripper_frame.GetFixedPoseInBodyFrame()
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort(
            "X_WG", lambda: AbstractValue.Make(RigidTransform()), self._calc
        )

    def _calc(self, context, output):
        X_WB = self.get_input_port(0).Eval(context)[self._body_index]
        output.set_value(X_WB @ self._X_BG)
