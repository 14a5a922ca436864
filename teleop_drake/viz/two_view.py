"""The operator's two views at once, as in the user study: a fixed workspace camera and a wrist
camera, one filling the window and the other a picture-in-picture inset; "swap view" exchanges them.

Each view is its own Drake Meshcat (its own port, its own MeshcatVisualizer of the same SceneGraph,
its own camera), so neither camera ever has to jump. The operator's page (`TwoViewPage`, an
`viz.operator_page.OperatorPage` of two views) composes the two Meshcat pages as iframes and polls
its own server's ``/state`` to learn which one is in front; swapping only changes the iframes'
CSS, never reloads them (a reloaded Meshcat page starts empty until the next publish and loses the
operator's orbit of the workspace camera). The page also takes the keys and the gamepad, shows a
status line (the study's countdown, `set_status`), "input lost" and the help panel.

Browser quirks: the two Meshcats are on other ports, so other origins than the page: the page can
neither style nor script inside them (Meshcat's own "Open Controls" bar stays in each; its
realtime-rate plot goes with ``MeshcatParams(show_stats_plot=False)``). Key presses inside a Meshcat
iframe go to that iframe only; the page takes the focus back whenever a view takes it (see
`viz.operator_page`).
"""

from __future__ import annotations

from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.framework import EventStatus, LeafSystem

from teleop_drake.messages import WORKSPACE_VIEW, WRIST_VIEW
from teleop_drake.viz.cameras import NO_VIEW, ViewCamera
from teleop_drake.viz.operator_page import OperatorPage, page_options, show_input_status

VIEW_NAMES = {WORKSPACE_VIEW: "workspace", WRIST_VIEW: "wrist"}  # the view port's value -> name


class TwoViewPage(OperatorPage):
    """The operator's page of two Meshcat pages: the foreground one fills the window, the other
    is an inset in the bottom-right corner (see `OperatorPage` for the rest: ``/state``,
    ``/input``, the status line and the help panel)."""

    def __init__(self, workspace_url: str, wrist_url: str, host: str = "localhost",
                 port: int = 0, **options):
        super().__init__(workspace_url, wrist_url, host, port, thread_name="two-view-page",
                         **options)


class TwoViewSwitch(LeafSystem):
    """Brings the current view's Meshcat to the front of a `TwoViewPage` when the view changes.

    Only on a change: the page's state is also set from outside (tests, a study script), and
    re-applying every period would fight that. The page is only called from publish events. A
    periodic update records the view and the view before it; the periodic publish (same period)
    applies a recorded change, so each is applied exactly once whatever the input does between an
    update and a publish (Drake runs the publishes at time t before the updates at t: one
    period's delay). ForcedPublish applies the `view` input at once.

    Input ports: view (1): 0 workspace, 1 wrist (the TwistIntegrator's `view` output).
    State (discrete): [view at the last update, view at the update before] (-1: none yet, so a run
    from a reset context applies its first view again).
    """

    def __init__(self, page: TwoViewPage, period: float):
        super().__init__()
        self._page = page
        self.DeclareVectorInputPort("view", 1)
        self._views = self.DeclareDiscreteState([NO_VIEW, NO_VIEW])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._record_view)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._apply_recorded_change)
        self.DeclareForcedPublishEvent(self._apply_input)

    def _record_view(self, context, discrete_state):
        view = context.get_discrete_state(self._views)[0]
        discrete_state.set_value(self._views, [self.GetInputPort("view").Eval(context)[0], view])
        return EventStatus.Succeeded()

    def _apply_recorded_change(self, context):
        view, before = context.get_discrete_state(self._views).value()
        if view != before:
            self._apply(view)

    def _apply_input(self, context):
        self._apply(self.GetInputPort("view").Eval(context)[0])

    def _apply(self, view: float):
        self._page.set_foreground(VIEW_NAMES.get(view, "workspace"))


def add_two_views(builder, query_object_port, meshcat_workspace, meshcat_wrist, view_port, X_WG_port,
                  publish_period: float, camera_position, camera_target, *,
                  host: str = "localhost", port: int = 0, visualize_workspace: bool = False,
                  start: bool = True, operator=None, condition: str = "") -> TwoViewPage:
    """Adds the wrist Meshcat's visualizer, a camera for each Meshcat and the `TwoViewSwitch`,
    and returns the (started, unless `start` is False) `TwoViewPage` composing the two.

    `query_object_port` (SceneGraph's, or the station's `query_object`), `view_port` (the
    TwistIntegrator's `view`) and `X_WG_port` (the gripper pose) are output ports already in
    `builder`. The workspace Meshcat is expected to have its MeshcatVisualizer
    already, as `build_teleop` adds one; pass `visualize_workspace=True` to add it here. Its
    camera is set once to `camera_position` -> `camera_target` (the operator may orbit it); the
    wrist Meshcat's camera follows the gripper every `publish_period` (create the wrist Meshcat
    with ``MeshcatParams(show_stats_plot=False)`` to keep its inset clear). Added systems:
    wrist_meshcat_visualizer, [workspace_meshcat_visualizer], workspace_camera, wrist_camera,
    two_view_switch; with the operator source `operator` (already in `builder`) the page takes
    its input and shows its controls and `condition`, and a page_input_status shows its
    ``input_lost``.
    """
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=publish_period)
    # Added by hand, not with MeshcatVisualizer.AddToBuilder, to name them for their view:
    # AddToBuilder names the first "meshcat_visualizer(visualizer)" and a second one after its
    # address.
    visualized = [("wrist_meshcat_visualizer", meshcat_wrist)]
    if visualize_workspace:
        visualized.insert(0, ("workspace_meshcat_visualizer", meshcat_workspace))
    for name, meshcat in visualized:
        visualizer = builder.AddNamedSystem(name, MeshcatVisualizer(meshcat, params))
        builder.Connect(query_object_port, visualizer.query_object_input_port())
    for name, meshcat, view in (("workspace_camera", meshcat_workspace, WORKSPACE_VIEW),
                                ("wrist_camera", meshcat_wrist, WRIST_VIEW)):
        camera = builder.AddNamedSystem(
            name, ViewCamera(meshcat, publish_period, camera_position, camera_target, view=view)
        )
        builder.Connect(X_WG_port, camera.GetInputPort("X_WG"))
    options = {} if operator is None else page_options(operator, condition)
    page = TwoViewPage(meshcat_workspace.web_url(), meshcat_wrist.web_url(), host, port, **options)
    if operator is not None:
        show_input_status(builder, page, operator, publish_period)
    switch = builder.AddNamedSystem("two_view_switch", TwoViewSwitch(page, publish_period))
    builder.Connect(view_port, switch.GetInputPort("view"))
    return page.start() if start else page
