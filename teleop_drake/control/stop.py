"""StopOnRelease: the tick the operator lets go, for the servo's stop."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem


def released(twist, previous_twist, engaged: bool = False) -> bool:
    """Whether the operator let go now: the twist fell from nonzero to all zeros, while assistance
    was not driving the arm."""
    return bool(np.any(np.asarray(previous_twist) != 0) and not np.any(np.asarray(twist) != 0)
                and not engaged)


class StopOnRelease(LeafSystem):
    """Says when a key that drove the arm is released, so the servo stops the arm where it comes to
    rest instead of letting the goal's lead and the filter's lag carry it on (`TwistIntegrator`,
    `SE3LowPassFilter` and `PostureDiffIK` take its `stop`).

    Only for sources whose zero twist means the operator let go (the keyboard: a key is on or
    off); a computed operator passes through zero on its way (it turns, waits for the gripper), and
    a stop there would change how it drives.

    Input ports: twist (6); assist_engaged (1): optional.
    Output ports: stop (1): 1 for the updates of the control tick where `released` holds; it
        depends on the twist directly, so every stage sees it on that same tick.
    State (discrete): the twist at the last tick (6).
    """

    def __init__(self, period: float):
        super().__init__()
        self.DeclareVectorInputPort("twist", 6)
        self.DeclareVectorInputPort("assist_engaged", 1)
        self._previous = self.DeclareDiscreteState(6)
        self.DeclareVectorOutputPort("stop", 1, self._calc_stop)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period, 0.0, lambda context, state: state.set_value(
                self._previous, self.get_input_port(0).Eval(context)))

    def _calc_stop(self, context, output):
        engaged_port = self.GetInputPort("assist_engaged")
        engaged = engaged_port.HasValue(context) and engaged_port.Eval(context)[0] > 0.5
        previous = context.get_discrete_state(self._previous).get_value()
        output.SetAtIndex(0, float(released(self.get_input_port(0).Eval(context), previous, engaged)))
