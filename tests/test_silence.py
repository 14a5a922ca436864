"""Stop on silence: an operator source whose device gives no fresh sample for 0.1 s holds still
(zero twist, buttons released, ``input_lost`` 1) and moves again on fresh input. A SpaceMouse
driver that keeps returning the same deflected report or blocks, a replay file that ends; computed
sources are always fresh. (The browser's page closing: tests/test_gamepad.py.)"""

import json
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.messages import Button
from teleop_drake.operators.base import SILENCE_TIMEOUT
from teleop_drake.operators.replay import OperatorRecorder, ReplaySource
from teleop_drake.operators.scripted import ScriptedSource
from teleop_drake.operators.spacemouse import SpaceMouseReader, SpaceMouseSource

PERIOD = 0.01


class StallingSpaceMouse:
    """A HID device whose driver can go "frozen" (pyspacemouse returning its last state, `t` no
    longer moving on) or "blocked" (read() never returns); "live" stamps every report afresh."""

    def __init__(self):
        self.state = SimpleNamespace(t=0.0, x=0.0, y=0.5, z=0.0, roll=0.0, pitch=0.0, yaw=0.0,
                                     buttons=[0, 0])
        self.mode = "live"
        self.reads = 0
        self.unblock = threading.Event()

    def read(self):
        if self.mode == "blocked":
            self.unblock.wait()
        if self.mode == "live":
            self.state.t += 1.0
        self.reads += 1
        return self.state

    def get_button_name(self, i):
        return ("LEFT", "RIGHT")[i]

    def close(self):
        pass


def wait_for(condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.0005)


def source_alone(source, log_path=None):
    """A Simulator of `source` (and an OperatorRecorder writing `log_path`, when given)."""
    builder = DiagramBuilder()
    builder.AddSystem(source)
    if log_path is not None:
        recorder = builder.AddSystem(OperatorRecorder(log_path, PERIOD))
        for name in ("twist", "buttons", "input_lost"):
            builder.Connect(source.GetOutputPort(name), recorder.GetInputPort(name))
    simulator = Simulator(builder.Build())
    return simulator, source.GetMyContextFromRoot(simulator.get_mutable_context())


def sample(source, context):
    return (source.GetOutputPort("twist").Eval(context).copy(),
            source.GetOutputPort("buttons").Eval(context).copy(),
            source.GetOutputPort("input_lost").Eval(context)[0])


def drive_spacemouse(device, change_at: float, change, end: float = 0.5, back_at=None, back=None,
                     log_path=None):
    """Steps a SpaceMouseSource one control period at a time; the reader's clock is the test's,
    moved to each update's time (and the reader given time to poll) before the update runs, so
    the ages are exact. At `change_at` calls `change(device)` (the freeze; the reader last saw
    the clock one period before). Returns [(t, twist, buttons, lost)] of each update; an operator
    log goes to `log_path` when given."""
    now = [0.0]
    reader = SpaceMouseReader(opener=lambda: device, poll_period=0.0005,
                              clock=lambda: now[0]).start(device)
    try:
        source = SpaceMouseSource(reader, PERIOD, dead_band=0.0)
        simulator, context = source_alone(source, log_path)
        rows = []
        for k in range(int(round(end / PERIOD))):
            t = k * PERIOD
            if abs(t - change_at) < 1e-9:
                change(device)
            if back_at is not None and abs(t - back_at) < 1e-9:
                back(device)
            now[0] = t
            if device.mode != "blocked":
                wait_for(lambda reads=device.reads: device.reads >= reads + 2)  # at the new time
            simulator.AdvanceTo(t + PERIOD / 2)  # runs the update at t
            rows.append((t, *sample(source, context)))
        return rows
    finally:
        device.unblock.set()
        reader.stop()


def check_stops_within_the_timeout(rows, freeze: float):
    for t, twist, _, lost in rows:
        if t < freeze - PERIOD + SILENCE_TIMEOUT - 1e-9:  # fresh up to one period before
            assert twist[4] == 0.5 and lost == 0.0, t
        elif t >= freeze + SILENCE_TIMEOUT - 1e-9:
            assert np.all(twist == 0) and lost == 1.0, t


@pytest.mark.parametrize("stall", ["frozen", "blocked"])
def test_a_stalled_spacemouse_stops_within_the_timeout(stall, tmp_path):
    """The issue's check: the logged twist is zero within 0.1 s of the freeze (the log's row at
    t shows the sample taken at the tick before t)."""
    freeze = 0.2
    log = tmp_path / "op.jsonl"
    rows = drive_spacemouse(StallingSpaceMouse(), freeze, lambda d: setattr(d, "mode", stall),
                            log_path=log)
    check_stops_within_the_timeout(rows, freeze)
    assert rows[-1][3] == 1.0
    logged = [json.loads(line) for line in log.read_text().splitlines()[1:] if line.endswith("}")]
    moving = [row["t"] for row in logged if row["twist"][4] != 0]
    assert moving and freeze <= max(moving) < freeze + SILENCE_TIMEOUT  # moving until the freeze
    after = [row for row in logged if row["t"] >= freeze + SILENCE_TIMEOUT - 1e-9]
    assert after and all(row["twist"] == [0] * 6 and row["input_lost"] == 1 for row in after)


def test_a_frozen_spacemouse_moves_again_on_fresh_reports():
    def thaw(device):
        device.mode = "live"

    rows = drive_spacemouse(StallingSpaceMouse(), 0.1, lambda d: setattr(d, "mode", "frozen"),
                            end=0.6, back_at=0.4, back=thaw)
    lost = [t for t, *_, is_lost in rows if is_lost == 1.0]
    assert lost and min(lost) <= 0.1 + SILENCE_TIMEOUT + 1e-9 and max(lost) < 0.4
    _, twist, _, is_lost = rows[-1]
    assert twist[4] == 0.5 and is_lost == 0.0


def test_a_spacemouse_at_rest_is_fresh_though_its_reports_stop():
    """At rest a SpaceMouse sends no reports (t stays), and a button held with the cap at rest is
    not repeated: neither is silence."""

    def let_go(device):
        device.state.y = 0.0
        device.state.buttons = [0, 1]  # assist held, the cap at rest
        device.mode = "frozen"

    rows = drive_spacemouse(StallingSpaceMouse(), 0.1, let_go, end=0.4)
    t, twist, buttons, lost = rows[-1]
    assert lost == 0.0 and np.all(twist == 0) and buttons[Button.ASSIST] == 1.0


@pytest.mark.parametrize("stall", ["frozen", "blocked"])
def test_a_stalled_spacemouse_stops_in_real_time(stall):
    """The same on the wall clock, in a real-time simulation (generous bounds only)."""
    device = StallingSpaceMouse()
    reader = SpaceMouseReader(opener=lambda: device, poll_period=0.002).start(device)
    try:
        source = SpaceMouseSource(reader, PERIOD, dead_band=0.0)
        simulator, context = source_alone(source)
        simulator.set_target_realtime_rate(1.0)
        simulator.AdvanceTo(0.3)
        assert sample(source, context)[0][4] == 0.5
        device.mode = stall
        simulator.AdvanceTo(0.3 + 10 * SILENCE_TIMEOUT)
        twist, buttons, lost = sample(source, context)
        assert np.all(twist == 0) and lost == 1.0
    finally:
        device.unblock.set()
        reader.stop()


def test_a_replay_that_ends_is_input_lost(tmp_path):
    path = tmp_path / "op.jsonl"
    lines = [json.dumps({"format": "teleop_drake.operator_log", "version": 1})]
    lines += [json.dumps({"t": round(k * PERIOD, 6), "twist": [0, 0, 0, 0, 0.5, 0],
                          "buttons": [1, 0, 0, 0]}) for k in range(30)]  # to t = 0.29
    path.write_text("\n".join(lines) + "\n")
    source = ReplaySource(path, PERIOD)
    simulator, context = source_alone(source)
    simulator.AdvanceTo(0.295)
    twist, buttons, lost = sample(source, context)
    assert twist[4] == 0.5 and buttons[Button.ASSIST] == 1.0 and lost == 0.0
    assert source.sample_time(context) == pytest.approx(0.29)
    simulator.AdvanceTo(0.29 + SILENCE_TIMEOUT + PERIOD / 2)
    twist, buttons, lost = sample(source, context)
    assert np.all(twist == 0) and np.all(buttons == 0) and lost == 1.0
    assert source.sample_time(context) == pytest.approx(0.29)  # the last fresh sample's


def test_a_computed_source_is_always_fresh():
    source = ScriptedSource(lambda t: ([0, 0, 0, 0, 0.5, 0], [0, 0, 0, 0]), PERIOD)
    simulator, context = source_alone(source)
    simulator.AdvanceTo(1.005)
    assert sample(source, context)[2] == 0.0
    assert source.sample_time(context) == pytest.approx(1.0)


def test_the_recorder_logs_where_the_input_was_lost(tmp_path):
    from teleop_drake.operators.replay import load_operator_log

    source_log = tmp_path / "short.jsonl"
    source_log.write_text(json.dumps({"format": "teleop_drake.operator_log", "version": 1}) + "\n"
                          + json.dumps({"t": 0.0, "twist": [0, 0, 0, 0, 0.5, 0],
                                        "buttons": [0, 0, 0, 0]}) + "\n")
    path = tmp_path / "op.jsonl"
    builder = DiagramBuilder()
    source = builder.AddSystem(ReplaySource(source_log, PERIOD))
    recorder = builder.AddSystem(OperatorRecorder(path, PERIOD))
    for name in ("twist", "buttons", "input_lost"):
        builder.Connect(source.GetOutputPort(name), recorder.GetInputPort(name))
    Simulator(builder.Build()).AdvanceTo(0.3)
    recorder.close()
    rows = [json.loads(line) for line in path.read_text().splitlines()[1:]]
    lost = [row["t"] for row in rows if row.get("input_lost") == 1]
    # The first row (t = 0) is published before the first update: lost until a sample is taken.
    assert lost[0] == 0.0 and lost[1] == pytest.approx(0.11) and lost[-1] == pytest.approx(0.3)
    assert all(row["twist"] == [0] * 6 for row in rows if row["t"] > 0.1)
    times, _, _ = load_operator_log(path)  # still a replayable log
    assert len(times) == len(rows)
