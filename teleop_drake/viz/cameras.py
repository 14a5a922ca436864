"""The operator's views in Meshcat: a fixed workspace camera and a wrist camera."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem

from teleop_drake.control.twist_integrator import WORKSPACE_VIEW

# Wrist camera in the gripper frame G: behind the hand along -z_G and a little toward -x_G (so the
# image's up is +x_G, matching the wrist control frame), looking ahead along the approach axis.
P_GC_WRIST = np.array([-0.12, 0.0, -0.32])
P_GT_WRIST = np.array([0.0, 0.0, 0.15])


class ViewCamera(LeafSystem):
    """Points Meshcat's camera for the current view.

    The workspace camera is set once each time that view is selected (so the operator can still
    orbit it with the mouse); the wrist camera follows the gripper every `period`.

    Input ports: view (1): 0 workspace, 1 wrist; X_WG (AbstractValue[RigidTransform]).
    State (discrete): [view last applied to Meshcat] (-1 before the first).
    """

    def __init__(self, meshcat, period: float, camera_position, camera_target):
        super().__init__()
        self._meshcat = meshcat
        self._workspace = (np.asarray(camera_position, float), np.asarray(camera_target, float))
        self.DeclareVectorInputPort("view", 1)
        self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self._applied = self.DeclareDiscreteState([-1.0])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, discrete_state):
        view = self.get_input_port(0).Eval(context)[0]
        applied = context.get_discrete_state(self._applied)[0]
        if view == WORKSPACE_VIEW:
            if applied != view:
                self._meshcat.SetCameraPose(*self._workspace)
        else:
            X_WG = self.get_input_port(1).Eval(context)
            self._meshcat.SetCameraPose(X_WG @ P_GC_WRIST, X_WG @ P_GT_WRIST)
        discrete_state.set_value(self._applied, [view])
        return EventStatus.Succeeded()
