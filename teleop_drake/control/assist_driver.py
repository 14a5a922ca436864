"""AssistDriver: while assist is held, lead the gripper to the suggestion, approaching straight."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from teleop_drake import se3
from teleop_drake.messages import NO_SUGGESTION, NUM_BUTTONS, Button
from teleop_drake.se3 import pose_to_vector, vector_to_pose

IDLE, TO_STANDOFF, GOING_IN = 0.0, 1.0, 2.0


class AssistDriver(LeafSystem):
    """Pressing assist latches the current suggestion; the target is first its standoff (the
    suggestion moved back its `standoff` along its approach direction), then, once the gripper is within
    `arrive_distance` / `arrive_angle` of the standoff, the suggestion itself, so the last part is
    a straight move along the approach axis. Releasing assist goes back to idle at once.

    Input ports: buttons (4); suggestion (AbstractValue[Suggestion]);
        X_WG (AbstractValue[RigidTransform]): the measured gripper pose.
    Output ports: assist_target (AbstractValue[RigidTransform]);
        assist_engaged (1): 1 while the target is to be followed;
        q_nominal (7): the posture for the differential IK's null space: the arm configuration the
            reachability check found for the latched suggestion while engaged, else `q_home`.
    State (discrete): [phase, latched suggestion pose (p, quaternion wxyz), approach direction
        scaled by the standoff distance, latched posture (7)].
    The approach direction is the suggestion's `approach_W` (placements come down along the
    support normal) or else its z axis (grasps come in along the gripper's approach axis).
    """

    def __init__(self, period: float, q_home, arrive_distance: float = 0.005,
                 arrive_angle: float = np.deg2rad(3.0)):
        super().__init__()
        self._arrive = (arrive_distance, arrive_angle)
        self._q_home = np.asarray(q_home, dtype=float)
        self.DeclareVectorInputPort("buttons", NUM_BUTTONS)
        self.DeclareAbstractInputPort("suggestion", AbstractValue.Make(NO_SUGGESTION))
        self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self._state = self.DeclareDiscreteState(
            np.r_[IDLE, pose_to_vector(RigidTransform()), 0.0, 0.0, 0.1, self._q_home])
        self.DeclareAbstractOutputPort(
            "assist_target", lambda: AbstractValue.Make(RigidTransform()), self._calc_target,
            prerequisites_of_calc={self.discrete_state_ticket(self._state)},
        )
        self.DeclareVectorOutputPort(
            "assist_engaged", 1,
            lambda c, out: out.SetAtIndex(0, float(c.get_discrete_state(self._state)[0] != IDLE)),
            prerequisites_of_calc={self.discrete_state_ticket(self._state)},
        )
        self.DeclareVectorOutputPort(
            "q_nominal", 7, self._calc_q_nominal,
            prerequisites_of_calc={self.discrete_state_ticket(self._state)},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    @staticmethod
    def standoff_pose(X_WS: RigidTransform, standoff_W) -> RigidTransform:
        """X_WS moved back by the vector `standoff_W` (approach direction times distance)."""
        return RigidTransform(X_WS.rotation(), X_WS.translation() - standoff_W)

    def _calc_target(self, context, output):
        state = context.get_discrete_state(self._state).get_value()
        X_WS = vector_to_pose(state[1:8])
        output.set_value(self.standoff_pose(X_WS, state[8:11]) if state[0] == TO_STANDOFF else X_WS)

    def _calc_q_nominal(self, context, output):
        state = context.get_discrete_state(self._state).get_value()
        output.SetFromVector(self._q_home if state[0] == IDLE else state[11:])

    def _update(self, context, discrete_state):
        state = context.get_discrete_state(self._state).get_value().copy()
        held = self.GetInputPort("buttons").Eval(context)[Button.ASSIST] > 0.5
        if not held:
            state[0] = IDLE
        elif state[0] == IDLE:
            suggestion = self.GetInputPort("suggestion").Eval(context)
            if suggestion.valid:
                X_WS = RigidTransform(RotationMatrix(suggestion.R_WG), suggestion.p_WG)
                approach = (suggestion.R_WG[:, 2] if suggestion.approach_W is None
                            else suggestion.approach_W)
                q = self._q_home if suggestion.q is None else suggestion.q
                state[:] = np.r_[TO_STANDOFF, pose_to_vector(X_WS), suggestion.standoff * approach, q]
        elif state[0] == TO_STANDOFF:
            X_WG = self.GetInputPort("X_WG").Eval(context)
            X_WStandoff = self.standoff_pose(vector_to_pose(state[1:8]), state[8:11])
            close = np.linalg.norm(X_WG.translation() - X_WStandoff.translation()) < self._arrive[0]
            aligned = se3.angle_between(X_WG.rotation(), X_WStandoff.rotation()) < self._arrive[1]
            if close and aligned:
                state[0] = GOING_IN
        discrete_state.set_value(self._state, state)
