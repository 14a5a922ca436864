"""The labelled corpus (tests/corpus/): short episodes, each the scripted input and the exact event
sequence a person labelled for it, run through the event detector; each must match exactly.

One YAML file per episode:
    description: what happens and why those labels (the rule in events.py's docstring).
    kind: kinematic | physical
    blocks: [{color, at: [x, y] (a cube on the table) or [x, y, z] (its centre)}], named by colour
        in order as the clutter names them (blue_0, blue_1, grey_0, ...); 3.2 cm cubes.
    task: {colors, height} (optional; the trial's two towers of three by default).
    kinematic: dt (s between observations) and script: a list of {op: a tests/kinematic.py World
        method, its arguments}, moving the blocks and the gripper by hand.
    physical: duration (simulated s, the trial's time limit) and waypoints: the scripted operator
        (operators/scripted.py waypoint_script) in the real diagram (build_teleop through run_trial,
        condition con): from `start` s, servo the gripper, pointing down, to `to` (m), closed or
        open; without `to`, hold still.
    expected: time_tolerance (s) and events: [{t, code, block}, ...] in order, every event the
        detector (and, physical, the recorder: timeout) emits. Codes and blocks must match exactly,
        times within the tolerance; other keys of an expected event (e.g. reason) must match too.
"""

import functools
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from kinematic import H, run_episode

CORPUS = Path(__file__).parent / "corpus"
EPISODES = sorted(CORPUS.glob("*.yaml"))


@functools.cache
def load(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def of_kind(kind: str) -> list[Path]:
    return [p for p in EPISODES if load(p)["kind"] == kind]


def assert_matches(events: list[dict], expected: dict) -> None:
    got = [(e["code"], e["block"]) for e in events]
    want = [(e["code"], e["block"]) for e in expected["events"]]
    assert got == want, f"\n got  {events}\n want {expected['events']}"
    tolerance = expected["time_tolerance"]
    for e, x in zip(events, expected["events"]):
        assert abs(e["t"] - x["t"]) <= tolerance + 1e-9, (e, x)
        for key in set(x) - {"t", "code", "block"}:
            assert e.get(key) == x[key], (e, x)


@pytest.mark.parametrize("path", of_kind("kinematic"), ids=lambda p: p.stem)
def test_corpus_kinematic_episode(path):
    episode = load(path)
    assert_matches(run_episode(episode).events, episode["expected"])


def physical_blocks(episode: dict):
    from pydrake.math import RigidTransform

    from teleop_drake.clutter import BlockSpec

    counts: Counter = Counter()
    blocks = []
    for b in episode["blocks"]:
        at = b["at"] if len(b["at"]) == 3 else [*b["at"], H]
        blocks.append(BlockSpec(f"{b['color']}_{counts[b['color']]}", b["color"],
                                np.full(3, 2 * H), RigidTransform(np.asarray(at, dtype=float))))
        counts[b["color"]] += 1
    return blocks


def run_physical(episode: dict, name: str, log_dir) -> list[dict]:
    from pydrake.math import RigidTransform, RotationMatrix

    from teleop_drake.operators.scripted import ScriptedSource, Waypoint, waypoint_script
    from teleop_drake.scenario import Scenario
    from teleop_drake.se3 import workspace_device_rotation
    from teleop_drake.study.runtime.events import STACKING, TaskSpec
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    scenario = Scenario()
    R_down = RotationMatrix(np.diag([1.0, -1.0, -1.0]))
    waypoints = [Waypoint(w["start"], None if "to" not in w else RigidTransform(R_down, w["to"]),
                          closed=w.get("closed", False)) for w in episode["waypoints"]]
    camera = scenario.meshcat
    script = waypoint_script(waypoints, workspace_device_rotation(
        camera.workspace_camera_position, camera.workspace_camera_target))
    task = episode.get("task", {})
    task = TaskSpec(tuple(task.get("colors", STACKING.colors)), task.get("height", STACKING.height))
    spec = TrialSpec("con", "corpus", trial=name, task=task, time_limit=episode["duration"])
    result = run_trial(scenario, spec,
                       lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True),
                       log_dir, blocks=physical_blocks(episode))
    return result.events


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.parametrize("path", of_kind("physical"), ids=lambda p: p.stem)
def test_corpus_physical_episode(path, tmp_path):
    episode = load(path)
    assert_matches(run_physical(episode, path.stem, tmp_path), episode["expected"])


PAPER_CODES = {"pickt", "picko", "release", "drop", "place", "erkno", "erbut", "erair", "erpop",
               "erfal", "erpmi", "ercon", "blue1", "blue2", "blue3", "pink1", "pink2", "pink3"}
OTHER_CODES = {"unresolved", "tower", "success", "assist_on", "assist_off", "suggestion", "snap"}


def test_corpus_covers_every_code_in_both_kinds():
    """At least 40 episodes; every code the detector emits is labelled in some kinematic episode,
    and the physical ones label picks, releases, drops, their outcomes and the failures from real
    contact (ercon, which needs a block torn from a 60 N grip, only kinematically)."""
    assert len(EPISODES) >= 40
    codes = {kind: {e["code"] for p in of_kind(kind) for e in load(p)["expected"]["events"]}
             for kind in ("kinematic", "physical")}
    assert PAPER_CODES | OTHER_CODES <= codes["kinematic"], PAPER_CODES | OTHER_CODES - codes["kinematic"]
    assert {"pickt", "picko", "release", "drop", "place", "erair", "erpop", "erkno", "erbut",
            "erfal", "erpmi", "unresolved", "success"} <= codes["physical"]
    for path in EPISODES:
        assert load(path)["description"].strip(), path
