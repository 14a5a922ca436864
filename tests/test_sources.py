"""Operator sources: dead band, clipping, NaN rejection, recording/replay, the SpaceMouse reader,
Meshcat key presses, and each source's state kept in the Context."""

import json
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from meshcat_input import press
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import SILENCE_TIMEOUT, sanitize_twist, scene_inputs
from teleop_drake.operators.replay import OperatorLogError, OperatorRecorder, ReplaySource
from teleop_drake.operators.scripted import ScriptedSource, demo_script
from teleop_drake.operators.spacemouse import (
    SpaceMouseReader,
    SpaceMouseSource,
    SpaceMouseUnavailableError,
)

PERIOD = 0.01


def run_source(source, duration):
    builder = DiagramBuilder()
    builder.AddSystem(source)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(duration)
    context = source.GetMyContextFromRoot(simulator.get_context())
    return (source.GetOutputPort("twist").Eval(context).copy(),
            source.GetOutputPort("buttons").Eval(context).copy(), context)


@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=6, max_size=6),
       st.floats(0.0, 0.5))
def test_sanitize_clips_and_applies_a_continuous_dead_band(raw, dead_band):
    twist, ok = sanitize_twist(raw, dead_band)
    assert ok
    assert np.all(np.abs(twist) <= 1.0)
    raw = np.asarray(raw)
    assert np.all(twist[np.abs(raw) <= dead_band] == 0.0)
    assert np.all(np.sign(twist[twist != 0]) == np.sign(raw[twist != 0]))
    assert np.all(twist[np.abs(raw) >= 1.0] == np.sign(raw[np.abs(raw) >= 1.0]))


def test_dead_band_edge_is_continuous():
    below, _ = sanitize_twist([0.1 - 1e-9] + [0] * 5, 0.1)
    above, _ = sanitize_twist([0.1 + 1e-9] + [0] * 5, 0.1)
    assert below[0] == 0.0 and 0 < above[0] < 1e-8


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_is_rejected_and_counted(bad):
    source = ScriptedSource(lambda t: ([0.5, 0, bad, 0, 0, 0], [1, 0, 0, 0]), PERIOD)
    twist, buttons, context = run_source(source, 0.1)
    assert np.all(twist == 0.0)  # the whole sample is dropped, the robot holds still
    assert buttons[Button.ASSIST] == 1.0
    assert source.rejected_count(context) == 10  # one per update at t = 0, 0.01, ..., 0.09


def test_recorded_operator_replays_identically(tmp_path):
    path = tmp_path / "op.jsonl"
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(demo_script, PERIOD))
    recorder = builder.AddSystem(OperatorRecorder(path, PERIOD))
    builder.Connect(source.GetOutputPort("twist"), recorder.GetInputPort("twist"))
    builder.Connect(source.GetOutputPort("buttons"), recorder.GetInputPort("buttons"))
    Simulator(builder.Build()).AdvanceTo(6.0)
    recorder.close()

    header = json.loads(path.read_text().splitlines()[0])
    assert header["format"] == "teleop_drake.operator_log"
    for t in (0.3, 2.0, 4.55, 5.5):
        expected, expected_buttons, _ = run_source(ScriptedSource(demo_script, PERIOD), t)
        replayed, replayed_buttons, _ = run_source(ReplaySource(path, PERIOD), t)
        np.testing.assert_allclose(replayed, expected, atol=1e-6)
        np.testing.assert_array_equal(replayed_buttons, expected_buttons)


def test_replay_survives_a_torn_last_line_and_rejects_non_logs(tmp_path):
    path = tmp_path / "op.jsonl"
    header = json.dumps({"format": "teleop_drake.operator_log", "version": 1})
    sample = json.dumps({"t": 0.0, "twist": [0, 0, 0, 0, 0.5, 0], "buttons": [0, 0, 0, 0]})
    path.write_text(f"{header}\n{sample}\n" + '{"t": 0.01, "twi')  # killed mid-write
    twist, _, _ = run_source(ReplaySource(path, PERIOD), 0.005)
    assert twist[4] == 0.5
    other = tmp_path / "other.txt"
    other.write_text("hello\n")
    with pytest.raises(OperatorLogError, match="not an operator log"):
        ReplaySource(other)
    with pytest.raises(OperatorLogError, match="does not exist"):
        ReplaySource(tmp_path / "missing.jsonl")


class FakeSpaceMouse:
    """Stands in for the HID device only: the reader thread and source logic under test are real.
    Like pyspacemouse, every read returns the one state object, stamped with a fresh `t` (a
    deflected SpaceMouse streams reports)."""

    def __init__(self, names=("LEFT", "RIGHT")):
        self.names = names
        self.state = SimpleNamespace(t=0.0, x=0.0, y=0.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.0,
                                     buttons=[0] * len(names))
        self.unplugged = threading.Event()

    def read(self):
        if self.unplugged.is_set():
            raise OSError("device disconnected")
        self.state.t += 1.0
        return self.state

    def get_button_name(self, i):
        return self.names[i]

    def close(self):
        pass


def wait_for(condition, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return False


def test_spacemouse_reader_scales_clips_and_survives_unplugging():
    device = FakeSpaceMouse()
    plugged_in = threading.Event()

    def opener():  # the reopen path after unplugging
        if not plugged_in.is_set():
            raise SpaceMouseUnavailableError("not there")
        device.unplugged.clear()
        return device

    reader = SpaceMouseReader(opener=opener, poll_period=0.001, retry_period=0.01).start(device)
    try:
        source = SpaceMouseSource(reader, PERIOD, dead_band=0.1, linear_sensitivity=2.0)
        device.state.y, device.state.z, device.state.yaw = 0.3, 5.0, 0.05  # z unclipped raw/350
        device.state.buttons = [1, 0]
        assert wait_for(lambda: reader.drain()[1][Button.GRIPPER] == 1.0)
        twist, buttons, _ = run_source(source, 0.02)
        assert twist[4] == pytest.approx((0.6 - 0.1) / 0.9)  # sensitivity, then dead band
        assert twist[5] == 1.0  # clipped
        assert twist[2] == 0.0  # inside the dead band
        assert buttons[Button.GRIPPER] == 1.0 and buttons[Button.ASSIST] == 0.0

        device.unplugged.set()
        assert wait_for(lambda: not reader.connected)
        twist, buttons, _ = reader.drain()
        assert np.all(twist == 0) and np.all(buttons == 0)  # holds still while unplugged

        plugged_in.set()
        assert wait_for(lambda: reader.connected)  # picked up again
        assert wait_for(lambda: reader.drain()[0][4] == pytest.approx(0.3))
    finally:
        reader.stop()


def test_short_button_tap_between_ticks_is_not_lost():
    device = FakeSpaceMouse(names=("BTN_1", "BTN_2", "BTN_3", "BTN_4"))
    reader = SpaceMouseReader(opener=lambda: device, poll_period=0.001).start(device)
    try:
        device.state.buttons = [0, 0, 0, 1]  # home tapped...
        assert wait_for(lambda: reader._buttons_pressed[Button.HOME] == 1.0)
        device.state.buttons = [0, 0, 0, 0]  # ...and released before the next drain
        time.sleep(0.01)
        _, buttons, _ = reader.drain()
        assert buttons[Button.HOME] == 1.0
        assert reader.drain()[1][Button.HOME] == 0.0  # reported once
        assert NUM_BUTTONS == 4
    finally:
        reader.stop()


def keys(code: str):
    from teleop_drake.operators.keyboard import KEYS

    return next(k for k in KEYS if k.code == code)


@pytest.fixture
def meshcat():
    from pydrake.geometry import Meshcat, MeshcatParams

    return Meshcat(MeshcatParams(host="localhost"))


def test_keyboard_press_holds_an_axis_and_a_toggle_button_counts_once(meshcat):
    from teleop_drake.operators.keyboard import TOGGLE_HOLD_TIME, KeyboardSource

    source = KeyboardSource(meshcat, PERIOD, hold_time=0.2, speed=0.7)
    builder = DiagramBuilder()
    builder.AddSystem(source)
    simulator = Simulator(builder.Build())
    context = source.GetMyContextFromRoot(simulator.get_context())

    def sample(t):
        simulator.AdvanceTo(t)
        return (source.GetOutputPort("twist").Eval(context).copy(),
                source.GetOutputPort("buttons").Eval(context).copy())

    assert not np.any(sample(0.1)[0])
    press(meshcat, keys("KeyW").label)  # forward: device +y
    twist, _ = sample(0.15)
    np.testing.assert_array_equal(twist, [0, 0, 0, 0, 0.7, 0])
    press(meshcat, keys("KeyW").label)  # a key repeat extends the hold...
    assert sample(0.3)[0][4] == 0.7
    assert sample(0.4)[0][4] == 0.0  # ...which ends `hold_time` after the last one

    press(meshcat, keys("KeyG").label)
    assert sample(0.42)[1][Button.GRIPPER] == 1.0
    press(meshcat, keys("KeyG").label)  # a repeat while it counts does not extend it
    assert sample(0.41 + TOGGLE_HOLD_TIME + 0.02)[1][Button.GRIPPER] == 0.0

    press(meshcat, keys("Space").label)  # assist is held like an axis
    _, buttons = sample(0.6)
    assert buttons[Button.ASSIST] == 1.0 and buttons[Button.GRIPPER] == 0.0
    assert sample(0.9)[1][Button.ASSIST] == 0.0
    source.remove_bindings()


def wavy_script(t):
    return [0.3 * np.sin(4 * t), 0, 0, 0, 0.5, 0], [float(t > 0.5), 0, 0, 0]


class FixedReader:
    """Stands in for SpaceMouseReader (the device's thread, outside the simulator): every drain
    gives the same sample, so contexts can be compared. Its yaw is NaN, a glitching device."""

    def drain(self):
        return np.array([0.0, 0.0, np.nan, 0.0, 0.5, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]), 0.0


def _source_case(source, prepare=lambda diagram, root: None):
    builder = DiagramBuilder()
    builder.AddSystem(source)
    for name, port in scene_inputs(source).items():
        builder.ExportInput(port, name)

    def probe(diagram, root):
        context = source.GetMyContextFromRoot(root)
        return [source.GetOutputPort("twist").Eval(context), source.GetOutputPort("buttons").Eval(context),
                source.GetOutputPort("input_lost").Eval(context), source.rejected_count(context),
                source.sample_time(context)]

    return builder.Build(), probe, prepare


def _closed_loop_case():
    from pydrake.math import RigidTransform

    def script(t, X_WG):
        return [X_WG.translation()[0] * np.sin(5 * t), 0, 0, 0, 0.5, 0], [0, float(t > 0.5), 0, 0]

    def prepare(diagram, root):
        diagram.GetInputPort("X_WG").FixValue(root, RigidTransform([0.5, 0.0, 0.3]))

    return _source_case(ScriptedSource(script, PERIOD, dead_band=0.1, closed_loop=True), prepare)


def _replay_case(tmp_path):
    path = tmp_path / "op.jsonl"
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(wavy_script, PERIOD))
    recorder = builder.AddSystem(OperatorRecorder(path, PERIOD))
    builder.Connect(source.GetOutputPort("twist"), recorder.GetInputPort("twist"))
    builder.Connect(source.GetOutputPort("buttons"), recorder.GetInputPort("buttons"))
    Simulator(builder.Build()).AdvanceTo(1.0)
    recorder.close()
    return _source_case(ReplaySource(path, PERIOD))


def _keyboard_case(meshcat):
    from teleop_drake.operators.keyboard import KeyboardSource

    source = KeyboardSource(meshcat, PERIOD, hold_time=0.3)
    # Clicked before the runs: every fresh context sees them as new presses at t = 0.
    for code in ("KeyW", "KeyJ", "Space"):
        press(meshcat, keys(code).label)
    return _source_case(source)


@pytest.mark.parametrize("case", ["scripted", "closed_loop", "replay", "keyboard", "spacemouse"])
def test_source_state_lives_in_the_context(case, tmp_path, meshcat):
    from context_checks import assert_state_lives_in_the_context

    diagram, probe, prepare = {
        "scripted": lambda: _source_case(ScriptedSource(wavy_script, PERIOD, dead_band=0.1)),
        "closed_loop": _closed_loop_case,
        "replay": lambda: _replay_case(tmp_path),
        "keyboard": lambda: _keyboard_case(meshcat),
        "spacemouse": lambda: _source_case(SpaceMouseSource(FixedReader(), PERIOD)),
    }[case]()
    assert_state_lives_in_the_context(diagram, probe, np.arange(0.05, 1.0, 0.05), prepare)


def test_keyboard_page_keys_drive_while_held_and_stop_at_the_next_tick(meshcat):
    """Keys held on the operator's page (its reports, as `BrowserInput` gets them): a key drives
    exactly from the tick after its keydown to the tick after its keyup; a tap between two ticks
    still counts once; the page going quiet is silence; Meshcat's bindings work beside it."""
    from teleop_drake.operators.browser_input import BrowserInput
    from teleop_drake.operators.keyboard import KeyboardSource

    now = [0.0]
    source = KeyboardSource(meshcat, PERIOD, hold_time=0.2, speed=0.7,
                            browser_input=BrowserInput(clock=lambda: now[0]))
    builder = DiagramBuilder()
    builder.AddSystem(source)
    simulator = Simulator(builder.Build())
    context = source.GetMyContextFromRoot(simulator.get_context())
    page = source.browser_input

    def sample(t):
        now[0] = t  # the page's clock runs with the simulation here
        simulator.AdvanceTo(t)
        return (source.GetOutputPort("twist").Eval(context).copy(),
                source.GetOutputPort("buttons").Eval(context).copy(),
                source.GetOutputPort("input_lost").Eval(context)[0])

    assert sample(0.1)[2] == 0.0  # no page yet: Meshcat's bindings, always fresh
    page.report({"keys": ["KeyW", "KeyJ"]})
    twist, _, lost = sample(0.115)
    np.testing.assert_array_equal(twist, [0, 0, 0.7, 0, 0.7, 0])
    assert lost == 0.0
    page.report({"keys": ["KeyJ"]})  # W released
    np.testing.assert_array_equal(sample(0.125)[0], [0, 0, 0.7, 0, 0, 0])  # the next tick
    page.report({"keys": ["KeyJ", "KeyG"]})
    page.report({"keys": []})  # G tapped and J released between two ticks
    twist, buttons, _ = sample(0.135)
    assert not twist.any() and buttons[Button.GRIPPER] == 1.0  # the tap counts once...
    assert sample(0.145)[1][Button.GRIPPER] == 0.0  # ...and no more
    press(meshcat, keys("KeyR").label)  # Meshcat's binding (the view had the focus)
    page.report({"keys": []})
    assert sample(0.155)[0][5] == 0.7
    page.report({"keys": ["KeyR"]})  # held in both: one key, one speed
    assert sample(0.165)[0][5] == 0.7
    twist, buttons, lost = sample(0.165 + SILENCE_TIMEOUT)  # the page went quiet (closed)
    assert not twist.any() and lost == 1.0
    page.report({"keys": []})
    assert sample(0.3)[2] == 0.0  # heard again
    source.remove_bindings()
