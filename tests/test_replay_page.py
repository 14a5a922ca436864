"""The replay page's coding view: the replay opens at the scenario's workspace camera and poses the
rows the page asks for; in Chromium a coder adds, moves, relabels and removes labels and saves
their coder file beside the log."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

import browser
import http_json
import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform

from teleop_drake.scenario import Scenario
from teleop_drake.se3 import pose_to_vector, vector_to_pose
from teleop_drake.study.data.labels.codes import automatic_labels
from teleop_drake.study.data.labels.files import coder_path, read_coder_file
from teleop_drake.study.data.labels.page import CodingPage
from teleop_drake.study.data.replay import Replay
from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events, read_trial_log

DURATION, PERIOD = 10.0, 0.05
EVENTS = [
    {"t": 2.0, "code": "pickt", "block": "blue_1"},
    {"t": 4.0, "code": "erair"},
    {"t": 6.0, "code": "release", "block": "blue_1"},
    {"t": 7.5, "code": "place", "block": "blue_1"},
    {"t": 9.0, "code": "drop", "block": "blue_1", "erbut": True},
]
EYE, TARGET = [0.9, -0.6, 0.7], [0.5, 0.05, 0.1]  # not the default camera: the log's own is used
CUBE = 0.032


def blue_pose(t: float) -> RigidTransform:
    return RigidTransform([0.5, 0.0, CUBE / 2 + 0.01 * t])  # rises 1 cm a second


def write_replay_log(path):
    """A 10 s trial log as the recorder writes it, of two cubes; blue_1 rises through the trial."""
    scenario = Scenario()
    scenario.meshcat.workspace_camera_position, scenario.meshcat.workspace_camera_target = EYE, TARGET
    blocks = [{"name": "blue_1", "color": "blue", "size": [CUBE] * 3},
              {"name": "pink_1", "color": "pink", "size": [CUBE] * 3}]
    pink = pose_to_vector(RigidTransform([0.5, 0.1, CUBE / 2]))
    by_row = {round(e["t"] / PERIOD): e for e in EVENTS}
    metadata = {"format": "teleop_drake trial log 1", "blocks": blocks,
                "scenario_yaml": yaml_dump_typed(scenario), "log_period": PERIOD}
    with TrialLogWriter(path, metadata) as writer:
        for i in range(round(DURATION / PERIOD) + 1):
            t = i * PERIOD
            writer.write_row({"t": t, "q": np.zeros(9),
                              "block_poses": np.concatenate([pose_to_vector(blue_pose(t)), pink]),
                              "events": encode_events([by_row[i]] if i in by_row else [])})
    return path


@pytest.fixture(scope="module")
def replay_log(tmp_path_factory):
    return write_replay_log(tmp_path_factory.mktemp("replay") / "p7_1-trial_exp_c1.arrows")


def camera_position(meshcat) -> bytes:
    return meshcat._GetPackedProperty("/Cameras/default/rotated/<object>", "position")


def post(page, path, payload):
    return http_json.post(page.url + path.lstrip("/"), payload)


def test_replay_opens_at_the_workspace_camera_and_poses_a_time(replay_log):
    meshcat, reference = Meshcat(MeshcatParams(host="localhost")), Meshcat(MeshcatParams(host="localhost"))
    replay = Replay(read_trial_log(replay_log), meshcat)
    reference.SetCameraPose(EYE, TARGET)
    assert camera_position(meshcat) == camera_position(reference)
    assert replay.row_at(5.02) == 100 and replay.row_at(-1.0) == 0 and replay.row_at(99.0) == 200
    replay.show(replay.row_at(5.0))
    plant = replay.scene.plant
    X = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(replay.context), replay.scene.block_bodies[0])
    assert X.IsNearlyEqualTo(vector_to_pose(pose_to_vector(blue_pose(5.0))), 1e-6)
    assert meshcat.HasPath("/drake/visualizer")


def test_coding_page_routes(replay_log):
    labels = automatic_labels(read_trial_log(replay_log))
    with CodingPage(replay_log, "http://localhost:1", DURATION, labels) as page:
        assert page.take_seek(timeout=0) is None
        assert post(page, "/seek", {"t": 3.3}) == (200, {"t": 3.3})
        assert post(page, "/seek", {"t": 99}) == (200, {"t": DURATION})  # the latest wins, clamped
        assert page.take_seek(timeout=0) == DURATION and page.take_seek(timeout=0) is None
        assert post(page, "/seek", {"t": "soon"})[0] == 400
        assert "no coder name" in post(page, "/save", {"labels": []})[1]["error"]
        status, answer = post(page, "/load", {"coder": "anna"})
        assert status == 200 and answer["labels"] == labels and "automatic" in answer["source"]
        status, answer = post(page, "/save", {"coder": "an na", "labels": labels})
        assert status == 400 and "letters, digits" in answer["error"]
        status, answer = post(page, "/save", {"coder": "anna", "labels": [{"t": 1.0, "code": "pik"}]})
        assert status == 400 and "unknown code 'pik'" in answer["error"]
        status, answer = post(page, "/save", {"coder": "anna", "labels": labels[1:]})
        assert status == 200 and answer["path"] == str(coder_path(replay_log, "anna"))
        assert read_coder_file(answer["path"]) == labels[1:]
        assert post(page, "/load", {"coder": "anna"})[1]["labels"] == labels[1:]
    coder_path(replay_log, "anna").unlink()


def centre(tab, selector):
    """A point inside the element `selector` finds, near its left edge (a marker's time)."""
    js = f"JSON.stringify(document.querySelector({json.dumps(selector)}).getBoundingClientRect())"
    rect = json.loads(tab.evaluate(js))
    return rect["x"] + min(4, rect["width"] / 2), rect["y"] + rect["height"] / 2


def set_field(tab, element_id, value):
    """Types `value` into a field or picks it in a menu, as a coder would (a change event)."""
    tab.evaluate(f"(() => {{ const e = document.getElementById('{element_id}'); e.value = "
                 f"{json.dumps(value)}; e.dispatchEvent(new Event('change')); }})()")


def drag(tab, start, end_x):
    """Presses the mouse at `start` (x, y), moves it to `end_x` in steps, and lets go there (the
    harness's Page has clicks only, so this speaks the DevTools protocol through it)."""
    x, y = start
    tab._call("Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", buttons=1,
              clickCount=1)
    for k in range(1, 6):
        tab._call("Input.dispatchMouseEvent", type="mouseMoved", x=x + (end_x - x) * k / 5, y=y,
                  button="left", buttons=1)
    tab._call("Input.dispatchMouseEvent", type="mouseReleased", x=end_x, y=y, button="left",
              buttons=0, clickCount=1)


def next_seek_near(page, t, seconds=5.0) -> float:
    """The time the page asks for once it is `t` (within 0.02 s): requests in flight from earlier
    actions (a drag's) may come first."""
    deadline = time.monotonic() + seconds
    while True:
        wanted = page.take_seek(timeout=max(0.0, deadline - time.monotonic()))
        if wanted is not None and abs(wanted - t) < 0.02:
            return wanted
        assert time.monotonic() < deadline, (wanted, t)


def wait_for(tab, js, expected, seconds=10):
    deadline = time.monotonic() + seconds
    while (value := tab.evaluate(js)) != expected:
        assert time.monotonic() < deadline, (js, value)
        tab.wait(0.1)


def test_a_coder_edits_the_labels_and_saves_them(replay_log, chromium):
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    replay = Replay(read_trial_log(replay_log), meshcat)
    with CodingPage(replay_log, meshcat.web_url(), DURATION, automatic_labels(replay.log)) as page, \
            browser.open_page(page.url, width=1200, height=800, chromium=chromium, timeout_s=30) as tab:
        markers = "[...document.querySelectorAll('.marker')].map(m => m.dataset.code).join(' ')"
        assert tab.evaluate(markers) == "pickt erair release place drop erbut"
        # Add: go to 5 s on the timeline, pick erpop, Add at cursor.
        lane = json.loads(tab.evaluate(
            "JSON.stringify(document.getElementById('lane-pick').getBoundingClientRect())"))
        tab.click(lane["x"] + 0.5 * lane["width"], lane["y"] + lane["height"] / 2)
        wanted = next_seek_near(page, 5.0)
        replay.show(replay.row_at(wanted))  # the scene follows (on this, the Meshcat's, thread)
        set_field(tab, "add-code", "erpop")
        tab.click(*centre(tab, "#add"))
        # Move: drag the pickt to 1 s; select the erair and type its new time.
        x_pickt, y_pickt = centre(tab, ".marker[data-code='pickt']")
        drag(tab, (x_pickt, y_pickt), x_pickt - 0.1 * lane["width"])
        wait_for(tab, "Math.abs(document.getElementById('sel-time').value - 1.0) < 0.02", True)
        tab.click(*centre(tab, ".marker[data-code='erair']"))
        next_seek_near(page, 4.0)
        set_field(tab, "sel-time", "3.25")
        # Relabel: the release was a drop.
        tab.click(*centre(tab, ".marker[data-code='release']"))
        set_field(tab, "sel-code", "drop")
        # Remove the place.
        tab.click(*centre(tab, ".marker[data-code='place']"))
        tab.click(*centre(tab, "#delete"))
        wait_for(tab, markers, "pickt erair erpop drop drop erbut")
        assert tab.evaluate("document.getElementById('message').textContent") == "unsaved changes"
        tab.evaluate("document.getElementById('coder').value = 'anna'")
        tab.click(*centre(tab, "#save"))
        wait_for(tab, "document.getElementById('message').textContent.startsWith('saved')", True)
        saved = read_coder_file(coder_path(replay_log, "anna"))
        assert [label["code"] for label in saved] == ["pickt", "erair", "erpop", "drop", "drop", "erbut"]
        assert [label["t"] for label in saved] == pytest.approx([1.0, 3.25, wanted, 6.0, 9.0, 9.0], abs=0.02)
        # Load brings the saved file back after further edits.
        tab.click(*centre(tab, ".marker[data-code='pickt']"))
        tab.click(*centre(tab, "#delete"))
        tab.evaluate("window.confirm = () => true; 0")  # discard the unsaved deletion
        tab.click(*centre(tab, "#load"))
        wait_for(tab, markers, "pickt erair erpop drop drop erbut")
    coder_path(replay_log, "anna").unlink()


@pytest.mark.slow
@pytest.mark.integration
def test_replay_command_serves_the_coding_page(replay_log, tmp_path):
    from teleop_drake.run import port_is_free

    port = next(p for p in range(7400, 7600, 2) if port_is_free("localhost", p) and
                port_is_free("localhost", p + 1))
    command = [sys.executable, "-m", "teleop_drake.cli", "replay", str(replay_log), "--port", str(port)]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    try:
        url = f"http://localhost:{port + 1}/"
        for line in process.stderr:  # the page is up once this line is out
            if "coding page of" in line:
                assert url in line and f"localhost:{port}" in line
                break
        with urllib.request.urlopen(url, timeout=5) as reply:
            assert "p7_1-trial_exp_c1.arrows" in reply.read().decode()
        request = urllib.request.Request(url + "seek", b'{"t": 5.0}', method="POST")
        with urllib.request.urlopen(request, timeout=5) as reply:
            assert json.loads(reply.read()) == {"t": 5.0}
    finally:
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=30) == 0  # Ctrl-C ends it cleanly
    html = tmp_path / "replay.html"
    done = subprocess.run([*command, "--html", str(html)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and html.stat().st_size > 10_000, done.stderr
