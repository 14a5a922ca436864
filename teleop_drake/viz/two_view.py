"""The operator's two views at once, as in the user study: a fixed workspace camera and a wrist
camera, one filling the window and the other a picture-in-picture inset; "swap view" exchanges them.

Each view is its own Drake Meshcat (its own port, its own MeshcatVisualizer of the same SceneGraph,
its own camera), so neither camera ever has to jump. A small local page (`TwoViewPage`) composes
the two Meshcat pages as iframes and polls its own server's ``/state`` to learn which one is in
front; swapping only changes the iframes' CSS, never reloads them (a reloaded Meshcat page starts
empty until the next publish and loses the operator's orbit of the workspace camera).

``/state`` also carries a status line shown on top of both views (e.g. the study's countdown);
set it with `TwoViewPage.set_status`.

Browser quirks: the two Meshcats are on other ports, so other origins than the page: the page can
neither style nor script inside them (Meshcat's own "Open Controls" bar stays in each; its
realtime-rate plot goes with ``MeshcatParams(show_stats_plot=False)``). Key presses go only to
the iframe that has the focus (the one last clicked), so Meshcat key bindings (KeyboardSource)
work only while the Meshcat they were added to has it.
"""

from __future__ import annotations

import html
import json
import threading

from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.framework import EventStatus, LeafSystem

from teleop_drake.messages import WORKSPACE_VIEW, WRIST_VIEW
from teleop_drake.viz.cameras import NO_VIEW, ViewCamera
from teleop_drake.viz.local_page import LocalPage

VIEWS = ("workspace", "wrist")
VIEW_NAMES = {WORKSPACE_VIEW: "workspace", WRIST_VIEW: "wrist"}  # the view port's value -> name
INSET_FRACTION = 0.30  # the inset's width and height, as a fraction of the window's
INSET_MARGIN_PX = 16  # from the window's bottom-right corner

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>teleop_drake: workspace and wrist views</title>
<style>
  html, body { margin: 0; width: 100%; height: 100%; overflow: hidden; background: #000; }
  /* Both iframes stay in the DOM, always displayed: moving an iframe in the DOM reloads it, and
     Chromium stops rendering (requestAnimationFrame) in hidden frames. Only these classes swap. */
  iframe { position: fixed; border: 0; margin: 0; padding: 0; box-sizing: border-box;
           background: #fff; }
  iframe.fg { left: 0; top: 0; width: 100%; height: 100%; z-index: 1; }
  iframe.pip { right: __MARGIN__px; bottom: __MARGIN__px; width: __INSET__%; height: __INSET__%;
               z-index: 2; border: 3px solid #fff; border-radius: 4px;
               box-shadow: 0 0 0 1px #444, 0 4px 18px rgba(0, 0, 0, 0.55); }
  /* Labels and status never take the mouse: clicks and drags go through to Meshcat. */
  #pip-label { position: fixed; right: __MARGIN__px; bottom: calc(__INSET__% + __MARGIN__px + 2px);
               z-index: 3; pointer-events: none; font: 12px/1.4 sans-serif; color: #fff;
               background: rgba(0, 0, 0, 0.6); padding: 1px 6px; border-radius: 3px; }
  #status { position: fixed; top: 8px; left: 50%; transform: translateX(-50%); z-index: 3;
            pointer-events: none; max-width: 60%; white-space: nowrap; overflow: hidden;
            text-overflow: ellipsis; font: bold 18px/1.4 sans-serif; color: #fff;
            background: rgba(0, 0, 0, 0.65); padding: 4px 14px; border-radius: 6px; }
  #status:empty { display: none; }
  body.offline #status::after { content: " (view server not answering)"; color: #f88; }
</style>
</head>
<body data-foreground="">
<div id="status"></div>
<div id="pip-label"></div>
<iframe id="view-workspace" title="workspace camera" src="__WORKSPACE_URL__"></iframe>
<iframe id="view-wrist" title="wrist camera" src="__WRIST_URL__"></iframe>
<script>
  "use strict";
  const POLL_MS = __POLL_MS__;
  const LABELS = {workspace: "workspace camera", wrist: "wrist camera"};
  const frames = {workspace: document.getElementById("view-workspace"),
                  wrist: document.getElementById("view-wrist")};
  function apply(state) {
    const fg = state.foreground;
    if (fg in frames && fg !== document.body.dataset.foreground) {
      const inset = fg === "workspace" ? "wrist" : "workspace";
      frames[fg].className = "fg";
      frames[inset].className = "pip";
      document.getElementById("pip-label").textContent = LABELS[inset];
      document.body.dataset.foreground = fg;
    }
    const status = document.getElementById("status");
    if (status.textContent !== state.status) status.textContent = state.status;  // text, not HTML
  }
  async function poll() {
    try {
      const reply = await fetch("/state", {cache: "no-store"});
      apply(await reply.json());
      document.body.classList.remove("offline");
    } catch (e) {
      document.body.classList.add("offline");
    }
    setTimeout(poll, POLL_MS);  // after the answer, so slow answers never pile up
  }
  apply(__STATE__);  // right from the first paint, before the first poll answers
  poll();
</script>
</body>
</html>
"""


class TwoViewPage(LocalPage):
    """A local web page composing two Meshcat pages: the foreground one fills the window, the
    other is an inset in the bottom-right corner, and a status line sits on top.

    ``GET /`` is the page, ``GET /state`` its JSON state, e.g.
    ``{"foreground": "workspace", "status": "7:00 left"}``, which the page polls every
    `poll_ms`. Served by `LocalPage` between `start` and `stop`; `set_foreground` and
    `set_status` may be called from any thread.
    """

    def __init__(self, workspace_url: str, wrist_url: str, host: str = "localhost",
                 port: int = 0, *, foreground: str = "workspace", status: str = "",
                 poll_ms: int = 100):
        super().__init__(host, port, thread_name="two-view-page")
        self.workspace_url = workspace_url
        self.wrist_url = wrist_url
        self._poll_ms = int(poll_ms)
        self._lock = threading.Lock()
        self._foreground = _check_view(foreground)
        self._status = str(status)

    # -- state ------------------------------------------------------------------------------

    def set_foreground(self, view: str) -> None:
        """Bring "workspace" or "wrist" to the foreground (the page follows within a poll)."""
        view = _check_view(view)
        with self._lock:
            self._foreground = view

    def set_status(self, text: str) -> None:
        """The line shown on top of both views ("" hides it)."""
        with self._lock:
            self._status = str(text)

    @property
    def foreground(self) -> str:
        with self._lock:
            return self._foreground

    @property
    def status(self) -> str:
        with self._lock:
            return self._status

    def state(self) -> dict:
        """What ``/state`` answers now."""
        with self._lock:
            return {"foreground": self._foreground, "status": self._status}

    def html(self) -> str:
        """The page itself, with the current state baked in for its first paint."""
        state = json.dumps(self.state()).replace("</", "<\\/")  # safe inside <script>
        replacements = {
            "__WORKSPACE_URL__": html.escape(self.workspace_url, quote=True),
            "__WRIST_URL__": html.escape(self.wrist_url, quote=True),
            "__POLL_MS__": str(self._poll_ms),
            "__INSET__": f"{100 * INSET_FRACTION:g}",
            "__MARGIN__": str(INSET_MARGIN_PX),
            "__STATE__": state,
        }
        text = _PAGE
        for key, value in replacements.items():
            text = text.replace(key, value)
        return text


def _check_view(view: str) -> str:
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, not {view!r}")
    return view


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
                  start: bool = True) -> TwoViewPage:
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
    two_view_switch.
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
    page = TwoViewPage(meshcat_workspace.web_url(), meshcat_wrist.web_url(), host, port)
    switch = builder.AddNamedSystem("two_view_switch", TwoViewSwitch(page, publish_period))
    builder.Connect(view_port, switch.GetInputPort("view"))
    return page.start() if start else page
