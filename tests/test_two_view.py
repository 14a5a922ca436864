"""The two-view page: two live Meshcats composed in one page, foreground and inset swapping on the
`view` input without reloading either."""

import json
import time
import urllib.error
import urllib.request

import browser
import numpy as np
import pytest
from PIL import Image
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Meshcat, MeshcatParams, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from teleop_drake.messages import WORKSPACE_VIEW, WRIST_VIEW
from teleop_drake.viz.cameras import P_GC_WRIST, P_GT_WRIST, ViewCamera
from teleop_drake.viz.two_view import TwoViewPage, TwoViewSwitch, add_two_views

WIDTH, HEIGHT = 960, 600


def get_state(page) -> dict:
    with urllib.request.urlopen(page.url + "state", timeout=5) as reply:
        return json.loads(reply.read())


def coloured_meshcat(rgba) -> Meshcat:
    """A Meshcat whose camera looks at one large box filling its whole view, on white."""
    meshcat = Meshcat(MeshcatParams(host="localhost", show_stats_plot=False))  # from port 7000
    for path in ("/Background", "/Grid", "/Axes"):
        meshcat.SetProperty(path, "visible", False)
    meshcat.SetObject("/box", Box(4.0, 4.0, 4.0), rgba)
    meshcat.SetCameraPose([0.0, -3.5, 0.5], [0.0, 0.0, 0.0])
    return meshcat


@pytest.fixture(scope="module")
def red_and_blue():
    return coloured_meshcat(Rgba(1, 0, 0, 1)), coloured_meshcat(Rgba(0, 0, 1, 1))


def colour_fractions(png, rect) -> dict[str, float]:
    """Fractions of red and of blue pixels in `rect` = (x0, y0, x1, y1) in pixels. The boxes'
    lit faces come out about (128, 0, 0) and (0, 0, 128) with SwiftShader."""
    px = np.asarray(Image.open(png).convert("RGB")).astype(int)
    x0, y0, x1, y1 = (int(v) for v in rect)
    r, g, b = (px[y0:y1, x0:x1, k] for k in range(3))
    return {"red": float(((r > 90) & (g < 60) & (b < 60)).mean()),
            "blue": float(((b > 90) & (r < 60) & (g < 60)).mean())}


def inner(rect, margin=0.25):
    """The middle of a DOMRect, away from its border and Meshcat's "Open Controls" bar."""
    x, y, w, h = rect["x"], rect["y"], rect["width"], rect["height"]
    return (x + margin * w, y + margin * h, x + (1 - margin) * w, y + (1 - margin) * h)


def test_page_state_and_html_without_browser():
    page = TwoViewPage("http://localhost:7001", "http://localhost:7002?x=<1>")
    with pytest.raises(RuntimeError):
        page.url  # noqa: B018 (not started yet)
    with page:
        assert page.url.startswith("http://localhost:") and page.port > 0
        assert get_state(page) == {"foreground": "workspace", "status": "", "input_lost": False,
                                   "condition": ""}
        page.set_foreground("wrist")
        page.set_status("7:00 left — build a blue and a pink tower")
        page.set_input_lost(True)
        assert get_state(page) == {"foreground": "wrist", "input_lost": True, "condition": "",
                                   "status": "7:00 left — build a blue and a pink tower"}
        with urllib.request.urlopen(page.url, timeout=5) as reply:
            text = reply.read().decode()
        assert 'src="http://localhost:7001"' in text and "x=&lt;1&gt;" in text  # escaped
        assert '"foreground": "wrist"' in text  # the first paint already has the state
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(page.url + "nope", timeout=5)
        with pytest.raises(ValueError):
            page.set_foreground("side")
    assert page.foreground == "wrist"  # stopped, the state stays readable


@pytest.mark.slow
@pytest.mark.browser
def test_two_views_in_browser_swap_without_reload(tmp_path, chromium, red_and_blue):
    red, blue = red_and_blue
    with TwoViewPage(red.web_url(), blue.web_url()) as page:
        page.set_status("7:00 left")
        with browser.open_page(page.url, width=WIDTH, height=HEIGHT, timeout_s=30) as tab:
            rects = json.loads(tab.evaluate(
                "JSON.stringify(Object.fromEntries([...document.querySelectorAll('iframe')]"
                ".map(f => [f.id, f.getBoundingClientRect()])))"))
            # Count iframe loads from now on: a swap must not reload either Meshcat page.
            tab.evaluate("window.loads = 0; document.querySelectorAll('iframe').forEach("
                         "f => f.addEventListener('load', () => window.loads++)); 0")
            centre = (0.3 * WIDTH, 0.3 * HEIGHT, 0.6 * WIDTH, 0.6 * HEIGHT)  # clear of the inset

            def shows(fg, inset, rect_inset, png) -> bool:
                return (colour_fractions(png, centre)[fg] > 0.8
                        and colour_fractions(png, inner(rect_inset))[inset] > 0.6)

            png = tmp_path / "workspace_front.png"
            deadline = time.monotonic() + 15  # both Meshcats connect and render (SwiftShader)
            while not shows("red", "blue", rects["view-wrist"], tab.screenshot(png)):
                assert time.monotonic() < deadline, (colour_fractions(png, centre), png)
                tab.wait(0.25)
            assert tab.evaluate("document.body.dataset.foreground") == "workspace"
            assert tab.evaluate("document.getElementById('status').textContent") == "7:00 left"

            page.set_foreground("wrist")
            page.set_status("6:59 left")
            png = tmp_path / "wrist_front.png"
            deadline = time.monotonic() + 5  # a 100 ms poll, then a resize and a redraw each
            while not shows("blue", "red", rects["view-wrist"], tab.screenshot(png)):
                assert time.monotonic() < deadline, (colour_fractions(png, centre), png)
                tab.wait(0.2)
            assert tab.evaluate("document.body.dataset.foreground") == "wrist"
            assert tab.evaluate("document.getElementById('status').textContent") == "6:59 left"
            assert tab.evaluate("window.loads") == 0
            assert red.GetNumActiveConnections() == 1 and blue.GetNumActiveConnections() == 1


def test_switch_follows_view_port_in_simulator():
    page = TwoViewPage("http://localhost:1", "http://localhost:2").start()  # never loaded here
    try:
        calls = []
        set_foreground = page.set_foreground
        page.set_foreground = lambda view: (calls.append(view), set_foreground(view))
        builder = DiagramBuilder()
        switch = builder.AddNamedSystem("switch", TwoViewSwitch(page, 0.01))
        builder.ExportInput(switch.GetInputPort("view"), "view")
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        view = diagram.get_input_port(0)

        view.FixValue(context, [1.0])
        simulator.AdvanceTo(0.05)
        assert get_state(page)["foreground"] == "wrist" and calls == ["wrist"]
        view.FixValue(context, [0.0])
        simulator.AdvanceTo(0.10)
        assert get_state(page)["foreground"] == "workspace" and calls == ["wrist", "workspace"]
        view.FixValue(context, [1.0])
        simulator.AdvanceTo(0.15)
        assert get_state(page)["foreground"] == "wrist"
        set_foreground("workspace")  # from outside: kept until the view input changes again
        simulator.AdvanceTo(0.25)
        assert get_state(page)["foreground"] == "workspace" and len(calls) == 3
    finally:
        page.stop()


def camera_position(meshcat) -> bytes:
    return meshcat._GetPackedProperty("/Cameras/default/rotated/<object>", "position")


def test_add_two_views_cameras_visualizers_and_switch():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    body = plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    plant.RegisterVisualGeometry(body, RigidTransform(), Box(0.1, 0.1, 0.1), "box_visual",
                                 np.array([0.2, 0.4, 0.9, 1.0]))
    plant.Finalize()
    X_WG = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.5, 0.1, 0.4])
    gripper = builder.AddNamedSystem("X_WG", ConstantValueSource(AbstractValue.Make(X_WG)))
    view = builder.AddNamedSystem("view", ConstantVectorSource([1.0]))
    workspace, wrist, reference = (Meshcat(MeshcatParams(host="localhost")) for _ in range(3))
    eye, target = [1.5, 0.0, 0.8], [0.5, 0.0, 0.1]
    page = add_two_views(builder, scene_graph.get_query_output_port(), workspace, wrist,
                         view.get_output_port(),
                         gripper.get_output_port(), 0.02, eye, target, visualize_workspace=True)
    try:
        assert page.workspace_url == workspace.web_url() and page.wrist_url == wrist.web_url()
        simulator = Simulator(builder.Build())
        simulator.AdvanceTo(0.05)
        assert get_state(page)["foreground"] == "wrist"
        for meshcat in (workspace, wrist):  # each Meshcat has the scene
            assert meshcat.HasPath("/drake/visualizer/box")
        # The workspace camera sits at the fixed pose although the view is the wrist's...
        reference.SetCameraPose(eye, target)
        assert camera_position(workspace) == camera_position(reference)
        # ...and the wrist camera at the gripper.
        reference.SetCameraPose(X_WG @ P_GC_WRIST, X_WG @ P_GT_WRIST)
        assert camera_position(wrist) == camera_position(reference)
    finally:
        page.stop()


def test_assistance_drawn_in_both_meshcats(red_and_blue):
    from teleop_drake.assist.pointing import RayHit
    from teleop_drake.messages import Suggestion, SuggestionDiagnostics
    from teleop_drake.viz.ghosts import ROOT, AssistanceVisualizer

    R_down = np.diag([1.0, -1.0, -1.0])
    hit = RayHit(0.2, np.array([0.5, 0.0, 0.032]), np.array([0.0, 0.0, 1.0]), 0, 0)
    visualizer = AssistanceVisualizer(list(red_and_blue))
    context = visualizer.CreateDefaultContext()
    visualizer.GetInputPort("suggestion").FixValue(
        context, Suggestion("grasp", R_down, np.array([0.5, 0.0, 0.017]), False, 0,
                            diagnostics=SuggestionDiagnostics(hit=hit)))
    visualizer.GetInputPort("X_WG").FixValue(context, RigidTransform(RotationMatrix(R_down),
                                                                     [0.5, 0.0, 0.232]))
    visualizer.ForcedPublish(context)
    for meshcat in red_and_blue:
        assert meshcat.HasPath(f"{ROOT}/ghost_plain/hand")
        # msgpack's true (0xc3) ends a packed "visible" property that is on.
        assert meshcat._GetPackedProperty(f"{ROOT}/ghost_plain", "visible").endswith(b"\xc3")
        assert meshcat._GetPackedProperty(f"{ROOT}/ray_ok", "visible").endswith(b"\xc3")


PERIOD = 0.01
EYE, TARGET = [1.5, 0.0, 0.8], [0.5, 0.0, 0.1]
X_WG_1 = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.5, 0.1, 0.4])
X_WG_2 = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.4, -0.1, 0.3])


@pytest.fixture(scope="module")
def camera_meshcats():
    """A Meshcat for the camera under test and one to pack the expected camera poses with."""
    return Meshcat(MeshcatParams(host="localhost")), Meshcat(MeshcatParams(host="localhost"))


def packed_camera(reference, eye, target) -> bytes:
    reference.SetCameraPose(eye, target)
    return camera_position(reference)


def packed_wrist_camera(reference, X_WG) -> bytes:
    return packed_camera(reference, X_WG @ P_GC_WRIST, X_WG @ P_GT_WRIST)


def test_view_camera_with_fixed_inputs(camera_meshcats):
    meshcat, reference = camera_meshcats
    camera = ViewCamera(meshcat, PERIOD, EYE, TARGET)
    simulator = Simulator(camera)
    context = simulator.get_mutable_context()
    view, X_WG = camera.GetInputPort("view"), camera.GetInputPort("X_WG")
    view.FixValue(context, [WORKSPACE_VIEW])
    X_WG.FixValue(context, X_WG_1)
    simulator.AdvanceTo(0.05)
    assert camera_position(meshcat) == packed_camera(reference, EYE, TARGET)
    meshcat.SetCameraPose([0.0, 2.0, 1.0], TARGET)  # the operator orbits the workspace camera...
    simulator.AdvanceTo(0.10)
    assert camera_position(meshcat) == packed_camera(reference, [0.0, 2.0, 1.0], TARGET)  # ...kept
    view.FixValue(context, [WRIST_VIEW])
    simulator.AdvanceTo(0.15)
    assert camera_position(meshcat) == packed_wrist_camera(reference, X_WG_1)
    X_WG.FixValue(context, X_WG_2)  # the wrist camera follows the gripper
    simulator.AdvanceTo(0.20)
    assert camera_position(meshcat) == packed_wrist_camera(reference, X_WG_2)
    view.FixValue(context, [WORKSPACE_VIEW])  # selected again: back at its pose
    simulator.AdvanceTo(0.25)
    assert camera_position(meshcat) == packed_camera(reference, EYE, TARGET)

    fresh = camera.CreateDefaultContext()  # ForcedPublish points the input's view at once
    view.FixValue(fresh, [WRIST_VIEW])
    X_WG.FixValue(fresh, X_WG_1)
    camera.ForcedPublish(fresh)
    assert camera_position(meshcat) == packed_wrist_camera(reference, X_WG_1)


def exported(system, name: str):
    """`system` alone in a diagram, its input ports exported under their names."""
    builder = DiagramBuilder()
    builder.AddNamedSystem(name, system)
    for i in range(system.num_input_ports()):
        builder.ExportInput(system.get_input_port(i), system.get_input_port(i).get_name())
    return builder.Build()


def advance(simulator, diagram, t, inputs: dict) -> list[float]:
    """Fixes `inputs` (port name -> value), advances to `t`; returns the discrete state."""
    context = simulator.get_mutable_context()
    for name, value in inputs.items():
        diagram.GetInputPort(name).FixValue(context, value)
    simulator.AdvanceTo(t)
    return context.get_discrete_state_vector().CopyToVector().tolist()


def check_contexts_and_reset(diagram, run_a, run_b, observe):
    """Runs `run_a` and `run_b` ([(t, inputs)]) each alone, then in two contexts of `diagram`
    advanced alternately: the states agree step by step. Then resets run A's context and runs it
    again: its states and what `observe()` sees after each step (the drawing) come out the same,
    although run B drew last."""

    def run(simulator, steps):
        return [(advance(simulator, diagram, *step), observe()) for step in steps]

    alone_a, alone_b = run(Simulator(diagram), run_a), run(Simulator(diagram), run_b)
    sim_a, sim_b = Simulator(diagram), Simulator(diagram)
    for (state_a, _), (state_b, _), step_a, step_b in zip(alone_a, alone_b, run_a, run_b):
        assert advance(sim_a, diagram, *step_a) == state_a
        assert advance(sim_b, diagram, *step_b) == state_b
    context = sim_a.get_mutable_context()
    context.SetTime(0.0)
    diagram.SetDefaultContext(context)
    sim_a.Initialize()
    assert run(sim_a, run_a) == alone_a


def test_view_camera_contexts_independent_and_reset_reproduces_run(camera_meshcats):
    meshcat, _ = camera_meshcats
    diagram = exported(ViewCamera(meshcat, PERIOD, EYE, TARGET), "camera")
    ws, wrist = [WORKSPACE_VIEW], [WRIST_VIEW]
    # A starts and ends in the workspace view; B ends in the wrist view, so the rerun of A must set
    # the workspace camera again from its reset state.
    run_a = [(0.03, {"view": ws, "X_WG": X_WG_1}), (0.06, {"view": wrist}), (0.09, {"X_WG": X_WG_2}),
             (0.12, {"view": ws})]
    run_b = [(0.03, {"view": wrist, "X_WG": X_WG_2}), (0.06, {"view": ws}), (0.09, {"X_WG": X_WG_1}),
             (0.12, {"view": wrist})]
    check_contexts_and_reset(diagram, run_a, run_b, lambda: camera_position(meshcat))


def test_switch_contexts_independent_and_reset_reproduces_run():
    page = TwoViewPage("http://localhost:1", "http://localhost:2")  # state only, never served
    diagram = exported(TwoViewSwitch(page, PERIOD), "switch")
    # A starts and ends on the workspace; B's last step brings the wrist to the front after A's,
    # so the rerun of A must apply its first view again from its reset state.
    run_a = [(0.03, {"view": [0.0]}), (0.06, {"view": [1.0]}), (0.09, {}), (0.12, {"view": [0.0]})]
    run_b = [(0.03, {"view": [1.0]}), (0.06, {"view": [0.0]}), (0.09, {}), (0.12, {"view": [1.0]})]
    check_contexts_and_reset(diagram, run_a, run_b, lambda: page.foreground)


def test_one_view_page_shows_the_operators_input_lost_and_survives_a_taken_port(caplog):
    """`add_operator_page` (the default one view): its PageInputStatus passes the source's
    input_lost on to /state; a port taken since the session's check gives a free one, said."""
    import socket

    from teleop_drake.operators.scripted import ScriptedSource
    from teleop_drake.viz.operator_page import add_operator_page

    meshcat = Meshcat(MeshcatParams(host="localhost"))
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("operator", ScriptedSource(
        lambda t: ([0, 0, 0, 0, 0.5, 0], [0, 0, 0, 0]), PERIOD))
    with socket.socket() as taken:
        taken.bind(("localhost", 0))
        taken.listen()
        busy = taken.getsockname()[1]
        page = add_operator_page(builder, meshcat, source, "exp", PERIOD, port=busy)
    try:
        assert page.port != busy and "is taken" in caplog.text
        assert page.wrist_url is None and page.workspace_url == meshcat.web_url()
        simulator = Simulator(builder.Build())
        assert get_state(page)["input_lost"] is False and get_state(page)["condition"] == "exp"
        page.set_input_lost(True)  # as a lost source would...
        simulator.AdvanceTo(0.05)
        assert get_state(page)["input_lost"] is False  # ...but the scripted one is fresh
        with urllib.request.urlopen(page.url, timeout=5) as reply:
            text = reply.read().decode()
        assert "A computed operator drives: nothing to press." in text
        assert 'const SENDS_INPUT = false' in text  # no device on the page: it sends nothing
    finally:
        page.stop()
