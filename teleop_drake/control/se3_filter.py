"""A first-order low-pass filter on poses that respects SE(3)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from teleop_drake.se3 import interpolate, pose_to_vector, vector_to_pose


class SE3LowPassFilter(LeafSystem):
    """Discrete first-order low-pass filter of a pose: every `period`, the state moves the fraction
    alpha = 1 - exp(-period / time_constant) of the way to the input — straight in position and
    along the geodesic in rotation (Drake's FirstOrderLowPassFilter works entrywise on vectors, which
    would leave SO(3) for rotations). On each axis this is the exact discretisation of a first-order
    lag, so a step response approaches the input monotonically, with no overshoot. On a tick where
    the optional `reset` input is 1, the state jumps to `X_reset` instead (the servo's stop on
    release: the filter lets go of the lag it carried and stops where the rest of the chain stops).

    Input ports: X_in (AbstractValue[RigidTransform]);
        reset (1), X_reset (AbstractValue[RigidTransform]): optional.
    Output ports: X_out (AbstractValue[RigidTransform]).
    State (discrete): [p (3), quaternion wxyz (4)].
    """

    def __init__(self, period: float, time_constant: float, X_initial: RigidTransform):
        super().__init__()
        self._alpha = 1.0 if time_constant <= 0 else 1.0 - float(np.exp(-period / time_constant))
        self.DeclareAbstractInputPort("X_in", AbstractValue.Make(RigidTransform()))
        self.DeclareVectorInputPort("reset", 1)
        self.DeclareAbstractInputPort("X_reset", AbstractValue.Make(RigidTransform()))
        self._state = self.DeclareDiscreteState(pose_to_vector(X_initial))
        self.DeclareAbstractOutputPort(
            "X_out", lambda: AbstractValue.Make(RigidTransform()), self._calc_output,
            prerequisites_of_calc={self.discrete_state_ticket(self._state)},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    @property
    def alpha(self) -> float:
        return self._alpha

    def set_pose(self, context, X: RigidTransform):
        context.SetDiscreteState(self._state, pose_to_vector(X))

    def _calc_output(self, context, output):
        output.set_value(vector_to_pose(context.get_discrete_state(self._state).get_value()))

    def _update(self, context, discrete_state):
        reset = self.GetInputPort("reset")
        if reset.HasValue(context) and reset.Eval(context)[0] > 0.5:
            X_reset = self.GetInputPort("X_reset").Eval(context)
            discrete_state.set_value(self._state, pose_to_vector(X_reset))
            return
        X = vector_to_pose(context.get_discrete_state(self._state).get_value())
        X_in = self.get_input_port(0).Eval(context)
        discrete_state.set_value(self._state, pose_to_vector(interpolate(X, X_in, self._alpha)))
