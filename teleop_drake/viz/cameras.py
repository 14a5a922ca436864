"""The operator's views in Meshcat: a fixed workspace camera and a wrist camera."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem

from teleop_drake.messages import WORKSPACE_VIEW, WRIST_VIEW

# Wrist camera in the gripper frame G: beside the hand (13 cm toward -x_G, clear of the hand and
# link 7, which a camera straight behind the hand sees instead of the table) and 6 cm behind the
# fingertips, looking ahead along the approach axis; the image's up is +x_G, matching the wrist
# control frame.
P_GC_WRIST = np.array([-0.13, 0.0, -0.06])
P_GT_WRIST = np.array([0.0, 0.0, 0.20])
NO_VIEW = -1.0  # recorded before the first update


class ViewCamera(LeafSystem):
    """Points Meshcat's camera for the current view.

    The workspace camera is set once each time that view is selected (so the operator can still
    orbit it with the mouse); the wrist camera follows the gripper every `period`.

    By default (`view=None`) the view comes from the `view` input port, for one Meshcat whose
    camera switches. With `view=WORKSPACE_VIEW` or `view=WRIST_VIEW` this Meshcat always shows
    that view and there is no `view` port: the two-view setup (see `two_view.py`) gives each view
    its own Meshcat, so both cameras stay put while the operator swaps which one is in front.

    Meshcat is only called from publish events. A periodic update records the view and the view
    before it; the periodic publish (same period) points the camera as that state says, so each
    recorded change is applied exactly once whatever the inputs do between an update and a
    publish (Drake runs the publishes at time t before the updates at t: one period's delay).
    ForcedPublish points the camera for the `view` input at once.

    Input ports: view (1): 0 workspace, 1 wrist (only when `view` is None);
    X_WG (AbstractValue[RigidTransform]).
    State (discrete): [view at the last update, view at the update before] (-1: none yet, so a run
    from a reset context sets the workspace camera again).
    """

    def __init__(self, meshcat, period: float, camera_position, camera_target,
                 view: float | None = None):
        super().__init__()
        if view not in (None, WORKSPACE_VIEW, WRIST_VIEW):
            raise ValueError(f"view must be None, {WORKSPACE_VIEW} or {WRIST_VIEW}, not {view!r}")
        self._meshcat = meshcat
        self._workspace = (np.asarray(camera_position, float), np.asarray(camera_target, float))
        self._fixed_view = view
        if view is None:
            self.DeclareVectorInputPort("view", 1)
        self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self._views = self.DeclareDiscreteState([NO_VIEW, NO_VIEW])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._record_view)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._point_as_recorded)
        self.DeclareForcedPublishEvent(self._point_for_input)

    def _view(self, context) -> float:
        if self._fixed_view is None:
            return self.GetInputPort("view").Eval(context)[0]
        return self._fixed_view

    def _record_view(self, context, discrete_state):
        view = context.get_discrete_state(self._views)[0]
        discrete_state.set_value(self._views, [self._view(context), view])
        return EventStatus.Succeeded()

    def _point_as_recorded(self, context):
        view, before = context.get_discrete_state(self._views).value()
        if view == WORKSPACE_VIEW:
            if before != WORKSPACE_VIEW:  # only when selected: leave the operator's orbit alone
                self._point(context, view)
        elif view != NO_VIEW:
            self._point(context, view)

    def _point_for_input(self, context):
        self._point(context, self._view(context))

    def _point(self, context, view: float):
        if view == WORKSPACE_VIEW:
            self._meshcat.SetCameraPose(*self._workspace)
        else:
            X_WG = self.GetInputPort("X_WG").Eval(context)
            self._meshcat.SetCameraPose(X_WG @ P_GC_WRIST, X_WG @ P_GT_WRIST)
