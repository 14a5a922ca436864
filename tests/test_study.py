"""Study trials end to end: a trial in the real simulation writes a log that metrics and replay
read, events come from real physics, a killed run leaves a readable log, and sessions are
counterbalanced."""

import os
import signal
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest

from teleop_drake.study.runtime.countdown import countdown_text
from teleop_drake.study.runtime.events import STACKING, TaskSpec
from teleop_drake.study.runtime.session import session_plan


def test_sessions_are_counterbalanced_over_six_participants():
    plans = [session_plan(p) for p in range(6)]
    trials = [[s for s in plan.trials if s.trial.endswith("trial")] for plan in plans]
    orders = {tuple(s.condition for s in t) for t in trials}
    assert len(orders) == 6  # every order of the three conditions once
    for position in range(3):  # each condition twice in each position, on that position's config
        assert Counter(t[position].condition for t in trials) == {"con": 2, "imp": 2, "exp": 2}
        assert {t[position].config for t in trials} == {str(position + 1)}
    pairs = Counter((t[i].condition, t[i].config) for t in trials for i in range(3))
    assert len(pairs) == 9 and set(pairs.values()) == {2}  # each condition meets each config twice
    warmups = [s for plan in plans for s in plan.trials if s.trial.endswith("warmup")]
    assert len({s.seed for s in warmups}) == len(warmups) and all(s.config == "random" for s in warmups)
    assert all(s.time_limit == 180 and s.task.colors == ("blue",) for s in warmups)
    assert set(plans[0].system_names.values()) == {"System A", "System B", "System C"}
    assert "imp" not in plans[0].describe().split("(")[0]  # names the participant sees come first


def test_countdown_text():
    assert countdown_text(420.0, STACKING) == "7:00 left: build a blue and a pink tower of 3 blocks each"
    assert countdown_text(59.4, TaskSpec(("blue",), 3)) == "0:59 left: build a blue tower of 3 blocks"
    assert countdown_text(-3, STACKING).startswith("0:00 left")
    assert countdown_text(10, STACKING, done=True).startswith("Done")


@pytest.fixture
def air_grasp_trial(scenario, settled_blocks_config1, tmp_path):
    """A 3 s con trial in which the operator closes the gripper over nothing and opens it again."""
    from teleop_drake.messages import NUM_BUTTONS, Button
    from teleop_drake.operators.scripted import ScriptedSource
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    def script(t):
        buttons = np.zeros(NUM_BUTTONS)
        buttons[Button.GRIPPER] = float(0.3 <= t < 0.4 or 2.0 <= t < 2.1)
        return np.zeros(6), buttons

    spec = TrialSpec("con", "1", participant="3", trial="t", time_limit=3.0)
    result = run_trial(scenario, spec, lambda s, m: ScriptedSource(script, s.control.period),
                       tmp_path, blocks=settled_blocks_config1)
    return result, settled_blocks_config1


@pytest.mark.slow
@pytest.mark.integration
def test_a_solver_failure_ends_the_trial_and_keeps_its_log(scenario, settled_blocks_config1, tmp_path,
                                                           monkeypatch):
    """Drake's SAP solver gives up at t = 1.2 s (as it did in 2 of 24 seven-minute synthetic
    trials): the trial ends there with a complete log whose last row is at that time, so its
    metrics count it as a 1.2 s trial; any other error still propagates."""
    from teleop_drake.diagram import Teleop
    from teleop_drake.operators.scripted import ScriptedSource
    from teleop_drake.study.data.metrics import metrics_for_logs
    from teleop_drake.study.data.trial_log import read_trial_log
    from teleop_drake.study.runtime.trial import SOLVER_FAILURE, TrialSpec, run_trial

    advance = Teleop.advance_to

    def failing(self, simulator, t):
        advance(self, simulator, 1.2)
        raise RuntimeError(f"The {SOLVER_FAILURE} at simulation time = 1.2. Reasons ...\n  1. ...")

    monkeypatch.setattr(Teleop, "advance_to", failing)
    still = lambda s, m: ScriptedSource(lambda t: (np.zeros(6), np.zeros(4)), s.control.period)  # noqa: E731
    spec = TrialSpec("con", "1", participant="3", trial="t", time_limit=3.0)
    result = run_trial(scenario, spec, still, tmp_path, blocks=settled_blocks_config1)
    assert result.ended_early.startswith(f"The {SOLVER_FAILURE} at simulation time = 1.2")
    assert not result.success and result.duration == pytest.approx(1.2)
    log = read_trial_log(result.path)
    assert not log.truncated and log.column("t")[-1] == pytest.approx(1.2, abs=0.06)
    (row,) = metrics_for_logs([result.path])
    assert row["duration"] == pytest.approx(1.2, abs=0.06) and not row["completion"]

    def other(self, simulator, t):
        raise RuntimeError("something else")

    monkeypatch.setattr(Teleop, "advance_to", other)
    with pytest.raises(RuntimeError, match="something else"):
        run_trial(scenario, spec, still, tmp_path / "other", blocks=settled_blocks_config1)


@pytest.mark.slow
@pytest.mark.integration
def test_trial_log_has_metadata_rows_and_events_from_the_simulation(air_grasp_trial):
    from teleop_drake.study.data.metrics import metrics_for_logs
    from teleop_drake.study.data.trial_log import read_trial_log

    result, blocks = air_grasp_trial
    assert not result.success and result.duration == pytest.approx(3.0)
    log = read_trial_log(result.path)
    assert not log.truncated
    assert log.metadata["condition"] == "con" and log.metadata["participant"] == "3"
    assert [b["name"] for b in log.metadata["blocks"]] == [b.name for b in blocks]
    assert log.metadata["versions"]["drake"] and "time_step" in log.metadata["scenario_yaml"]
    assert log.metadata["versions"]["cpu"]  # a trial's course depends on the processor too
    t = log.column("t")
    np.testing.assert_allclose(np.diff(t), 0.05, atol=1e-9)  # a fixed rate
    assert log.column("block_poses").shape == (len(t), 7 * len(blocks))
    assert log.column("q").shape == (len(t), 9)
    # A scripted operator is never silent; the row at t = 0 precedes its first sample.
    assert not log.column("input_lost")[1:].any()
    codes = [e["code"] for e in log.events]
    assert codes == ["erair", "timeout"], log.events  # closed on nothing; nothing else happened
    (row,) = metrics_for_logs([result.path])
    assert row["pick_failures"] == 1 and row["completion"] is False


@pytest.mark.slow
@pytest.mark.integration
def test_replay_reproduces_the_logged_body_poses(air_grasp_trial):
    from pydrake.geometry import Meshcat

    from teleop_drake.se3 import vector_to_pose
    from teleop_drake.study.data.replay import Replay
    from teleop_drake.study.data.trial_log import read_trial_log

    result, _ = air_grasp_trial
    log = read_trial_log(result.path)
    meshcat = Meshcat()
    replay = Replay(log, meshcat)
    plant = replay.scene.plant
    poses = log.column("block_poses").reshape(len(log.column("t")), -1, 7)
    for row in (0, len(poses) // 2, len(poses) - 1):
        context = replay.pose_at(row)
        for body, logged in zip(replay.scene.block_bodies, poses[row]):
            X = plant.EvalBodyPoseInWorld(context, body)
            assert X.IsNearlyEqualTo(vector_to_pose(logged), 1e-6)  # float32 in the log
        np.testing.assert_allclose(plant.GetPositions(context, replay.scene.panda),
                                   log.column("q")[row], atol=1e-6)
    still = len(meshcat.StaticHtml())
    replay.record(stride=5)
    frames = len(poses[::5])
    # The page now carries an animation track: at least a transform per body per frame.
    assert len(meshcat.StaticHtml()) > still + frames * len(replay.scene.block_bodies) * 20


@pytest.mark.slow
@pytest.mark.integration
def test_a_stack_in_the_simulation_is_pick_release_place(scenario, settled_blocks_config1,
                                                          tmp_path):
    """The scripted stacker under exp puts one blue block on another: the detector sees the pick,
    the supported release and the stable place on the other block, and no error."""
    from teleop_drake.operators.scripted import ScriptedSource
    from teleop_drake.operators.scripted_stack import stack_script
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    scenario = scenario.with_assist(device="cpu", condition="exp")
    blocks = settled_blocks_config1
    script, _ = stack_script(scenario, blocks, "exp", colors=("blue",))
    spec = TrialSpec("exp", "1", trial="stack", task=TaskSpec(("blue",), 3), time_limit=27.0)
    result = run_trial(scenario, spec,
                       lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True),
                       tmp_path, blocks=blocks)
    codes = [e["code"] for e in result.events if e["code"] not in ("suggestion", "snap")]
    assert codes[:2] == ["assist_on", "assist_off"] and "pickt" in codes, codes
    place = next(e for e in result.events if e["code"] == "place")
    assert place["support"].startswith("blue") and place["tower_height"] == 2
    assert not {"erfal", "erpmi", "erpop", "ercon", "erkno", "erair"} & set(codes), codes
    assert codes.index("pickt") < codes.index("release") < codes.index("place")


@pytest.mark.slow
@pytest.mark.integration
def test_a_killed_run_leaves_a_log_that_metrics_reads(tmp_path):
    """SIGKILL a headless trial mid-run: the log holds everything up to its last flush."""
    log_dir = tmp_path / "logs"
    command = [sys.executable, "-m", "teleop_drake.cli", "run", "--headless", "--condition", "con",
               "--input", "scripted", "--config", "1", "--duration", "600", "--log-dir",
               str(log_dir)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 120
        logs = []
        while time.monotonic() < deadline:  # wait for a few seconds of simulation in the file
            logs = list(log_dir.glob("*.arrows"))
            if logs and logs[0].stat().st_size > 150_000:
                break
            assert process.poll() is None, "the run ended by itself"
            time.sleep(0.2)
        assert logs, "no log appeared"
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    from teleop_drake.study.data.metrics import metrics_for_logs
    from teleop_drake.study.data.trial_log import read_trial_log

    log = read_trial_log(logs[0])
    assert log.truncated and log.table.num_rows > 20
    t = log.column("t")
    assert np.all(np.diff(t) > 0)
    out = subprocess.run([sys.executable, "-m", "teleop_drake.cli", "metrics", str(log_dir)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "con" in out.stdout and (log_dir / "metrics.csv").exists()
    (row,) = metrics_for_logs([log_dir])
    assert row["truncated"] and row["duration"] == pytest.approx(t[-1])


# The runtime's systems alone: FixValue'd inputs, a Simulator, and the state in the Context ------
H = 0.016  # half of a 3.2 cm block


def _recorder(tmp_path, time_limit=0.25):
    """A TrialRecorder over one blue block and two finger bodies (body indices 0, 1, 2), writing
    to a real trial log."""
    from teleop_drake.study.data.trial_log import TrialLogWriter
    from teleop_drake.study.runtime.events import BlockInfo, EventDetector
    from teleop_drake.study.runtime.recorder import TrialRecorder

    writer = TrialLogWriter(tmp_path / "recorder.arrows", {"test": True})
    detector = EventDetector([BlockInfo("blue_0", "blue", np.full(3, H))], TaskSpec(("blue",), 3))
    return TrialRecorder(writer, detector, [0], [1, 2], period=0.05, time_limit=time_limit), writer


def _gripper_poses(opening):
    """The block on the table, and the fingers `opening` either side of a gripper at X_WG."""
    from pydrake.math import RigidTransform

    X_WG = RigidTransform([0.5, 0.3, 0.3])
    fingers = [X_WG @ RigidTransform([0.0, y, 0.0]) for y in (opening, -opening)]
    return X_WG, [RigidTransform([0.5, 0.0, H])] + fingers


def _fix_recorder_inputs(recorder, context, opening=0.04, closed=0.0):
    """Every input but `suggestion` and `assist_engaged` (unconnected, as in `con`); `closed` may be
    None to leave the gripper port alone."""
    from pydrake.multibody.math import SpatialVelocity

    X_WG, poses = _gripper_poses(opening)
    port = recorder.GetInputPort
    for name, value in (("twist", np.zeros(6)), ("buttons", np.zeros(4)), ("panda_state", np.zeros(18)),
                        ("q_cmd", np.zeros(7))):
        port(name).FixValue(context, value)
    for name in ("X_WG_goal", "X_WG_filtered", "X_WG"):
        port(name).FixValue(context, X_WG)
    port("body_poses").FixValue(context, poses)
    port("body_velocities").FixValue(context, [SpatialVelocity(np.zeros(3), np.zeros(3))] * 3)
    if closed is not None:
        port("gripper_closed").FixValue(context, [closed])


def test_recorder_rows_and_status_come_from_the_same_update(tmp_path):
    """Open, then closed on nothing: the row at 0.15 carries the air grasp, the row at the time
    limit the time-out, and trial_status (what a runner's monitor reads) says so at that very row
    time, before the update at that time has run, but not an ulp before it."""
    from pydrake.systems.analysis import Simulator

    from teleop_drake.study.data.trial_log import read_trial_log

    recorder, writer = _recorder(tmp_path, time_limit=0.3)
    simulator = Simulator(recorder)
    context = simulator.get_mutable_context()
    _fix_recorder_inputs(recorder, context)
    status = recorder.GetOutputPort("trial_status")
    simulator.AdvanceTo(0.12)
    assert status.Eval(context).t == pytest.approx(0.1) and status.Eval(context).events == ()
    _fix_recorder_inputs(recorder, context, opening=0.001, closed=1.0)  # shut on nothing
    simulator.AdvanceTo(0.3)  # an ulp before the last row, at 6 * 0.05
    assert status.Eval(context).t == pytest.approx(0.25) and not status.Eval(context).over
    simulator.AdvanceTo(6 * 0.05)  # its row is written; its update comes with the next step
    at_limit = status.Eval(context)
    assert at_limit.t == 6 * 0.05 and at_limit.timed_out and at_limit.over
    assert [e["code"] for e in at_limit.decoded_events()] == ["erair", "timeout"]
    simulator.AdvanceTo(0.32)
    assert status.Eval(context) == at_limit  # the update committed what the row showed
    writer.close()
    log = read_trial_log(writer.path)
    np.testing.assert_allclose(log.column("t"), np.arange(7) * 0.05, atol=1e-9)
    assert log.events == at_limit.decoded_events()
    assert [e["t"] for e in log.events] == [0.15, 0.3]  # each in the row of its update
    np.testing.assert_array_equal(log.column("gripper_closed"), [0, 0, 0, 1, 1, 1, 1])
    assert not log.column("assist_engaged").any()  # unconnected: not engaged


def test_recorder_state_lives_in_the_context(tmp_path):
    """The gripper opens and closes and the assistance toggles (sine waves), so the detector's
    memory matters: two contexts advanced alternately, a reset one and a fresh one all see the same
    statuses and memories."""
    from context_checks import assert_state_lives_in_the_context
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Sine

    builder = DiagramBuilder()
    recorder, _ = _recorder(tmp_path, time_limit=1.2)
    builder.AddSystem(recorder)
    for name, frequency in (("gripper_closed", 2.0), ("assist_engaged", 1.3)):
        wave = builder.AddSystem(Sine(1.0, 2 * np.pi * frequency, 0.0, 1))
        builder.Connect(wave.get_output_port(0), recorder.GetInputPort(name))
    for k in range(recorder.num_input_ports()):
        if not builder.IsConnectedOrExported(recorder.get_input_port(k)):
            builder.ExportInput(recorder.get_input_port(k))
    diagram = builder.Build()

    def prepare(diagram, root_context):
        _fix_recorder_inputs(recorder, recorder.GetMyMutableContextFromRoot(root_context),
                             opening=0.001, closed=None)

    def probe(diagram, root_context):
        context = recorder.GetMyContextFromRoot(root_context)
        return [recorder.GetOutputPort("trial_status").Eval(context),
                context.get_abstract_state(0).get_value()]

    runs = assert_state_lives_in_the_context(diagram, probe, [0.12, 0.5, 0.83, 1.1, 1.3], prepare)
    codes = [e["code"] for e in runs[-1][0].decoded_events()]
    assert codes.count("erair") == 3 and codes[-1] == "timeout"
    assert {"assist_on", "assist_off"} <= set(codes)


def test_countdown_draws_the_label_its_update_computes():
    """A second at a time: the text counts down, one Meshcat button shows it, and on success it
    says done; on_status gets every tick's text."""
    from pydrake.geometry import Meshcat, MeshcatParams
    from pydrake.systems.analysis import Simulator

    from teleop_drake.study.runtime.countdown import Countdown, CountdownLabel
    from teleop_drake.study.runtime.events import WARMUP
    from teleop_drake.study.runtime.recorder import TrialStatus

    meshcat = Meshcat(MeshcatParams(host="localhost"))
    texts = []
    countdown = Countdown(10.0, WARMUP, meshcat, texts.append)
    simulator = Simulator(countdown)
    context = simulator.get_mutable_context()
    countdown.GetInputPort("trial_status").FixValue(context, TrialStatus())
    simulator.AdvanceTo(2.5)
    assert texts == [countdown_text(s, WARMUP) for s in (10, 9, 8)]
    assert list(meshcat.GetButtonNames()) == [texts[-1]]
    countdown.GetInputPort("trial_status").FixValue(context, TrialStatus(success=True))
    simulator.AdvanceTo(4.5)
    done = countdown_text(0, WARMUP, done=True)
    assert texts[3:] == [done, done] and list(meshcat.GetButtonNames()) == [done]
    assert context.get_abstract_state(0).get_value() == CountdownLabel(done, None, False)


def _succeeds_at(t_success):
    """A TrialStatus source for the Countdown. Output port trial_status
    (AbstractValue[TrialStatus]): success from `t_success` on. No state."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import LeafSystem

    from teleop_drake.study.runtime.recorder import TrialStatus

    source = LeafSystem()
    source.DeclareAbstractOutputPort(
        "trial_status", lambda: AbstractValue.Make(TrialStatus()),
        lambda context, value: value.set_value(TrialStatus(success=context.get_time() >= t_success)))
    return source


def test_countdown_state_lives_in_the_context():
    from context_checks import assert_state_lives_in_the_context
    from pydrake.systems.framework import DiagramBuilder

    from teleop_drake.study.runtime.countdown import Countdown

    builder = DiagramBuilder()
    countdown = builder.AddSystem(Countdown(10.0, STACKING))
    source = builder.AddSystem(_succeeds_at(2.5))
    builder.Connect(source.GetOutputPort("trial_status"), countdown.GetInputPort("trial_status"))
    diagram = builder.Build()

    def probe(diagram, root_context):
        return countdown.GetMyContextFromRoot(root_context).get_abstract_state(0).get_value()

    # 1.0 is a tick: AdvanceTo(1.0) ends on its publish; its update opens the next step.
    runs = assert_state_lives_in_the_context(diagram, probe, [0.5, 1.0, 2.2, 3.5, 4.5])
    assert [r.shown for r in runs[:3]] == [countdown_text(s, STACKING) for s in (10, 10, 8)]
    assert runs[-1].shown.startswith("Done") and not runs[-1].new
