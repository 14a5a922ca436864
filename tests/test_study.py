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
    t = log.column("t")
    np.testing.assert_allclose(np.diff(t), 0.05, atol=1e-9)  # a fixed rate
    assert log.column("block_poses").shape == (len(t), 7 * len(blocks))
    assert log.column("q").shape == (len(t), 9)
    codes = [e["code"] for e in log.events]
    assert codes == ["erair", "timeout"], log.events  # closed on nothing; nothing else happened
    (row,) = metrics_for_logs([result.path])
    assert row["pick_failures"] == 1 and row["completion"] is False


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


def test_a_stack_in_the_simulation_is_pick_release_place(scenario, settled_blocks_config1,
                                                          tmp_path):
    """The scripted stacker under exp puts one blue block on another: the detector sees the pick,
    the supported release and the stable place on the other block, and no error."""
    from teleop_drake.operators.scripted import ScriptedSource
    from teleop_drake.operators.scripted_stack import stack_script
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    scenario.assist.device = "cpu"
    scenario.assist.condition = "exp"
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
