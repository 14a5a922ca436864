"""The synthetic operator: its geometry helpers, its state copies, and short trials in the real
simulation through the same ports a person uses."""

import copy

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.operators.synthetic import SKILLS, Mind, block_yaw, isolation, nearest_yaw
from teleop_drake.study.runtime.events import TaskSpec


def test_nearest_yaw_is_the_face_yaw_closest_to_the_current_one():
    assert nearest_yaw(0.0, 0.1) == pytest.approx(0.0)
    assert nearest_yaw(0.0, 1.4) == pytest.approx(np.pi / 2)  # 90 degrees away is the same face
    assert nearest_yaw(0.3, -2.9) == pytest.approx(0.3 - np.pi)
    for current in np.linspace(-3, 3, 13):
        assert abs(nearest_yaw(0.2, current) - current) <= np.pi / 4 + 1e-12


def test_block_yaw_reads_the_horizontal_face_axes_of_a_tipped_block():
    R = RotationMatrix.MakeZRotation(0.4) @ RotationMatrix.MakeXRotation(np.pi / 2)  # on its side
    d = (block_yaw(R.matrix()) - 0.4) % (np.pi / 2)  # equal up to a quarter turn
    assert min(d, np.pi / 2 - d) < 1e-9


def test_the_most_isolated_block_is_found():
    p = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.5, 0.5, 0.0]])
    assert max(range(3), key=lambda k: isolation(p, k)) == 2


def test_a_copied_mind_leaves_the_original_as_it_was():
    # Drake clones abstract state by deepcopy; a copy must own its containers.
    mind = Mind(7, {"blue": 0}, [("blue", 1), ("blue", 2)], stacked={"blue": []})
    mind.history.append((0.0, RigidTransform()))
    new = copy.deepcopy(mind).next()
    new.todo.pop()
    new.stacked["blue"].append(1)
    new.attempts[1] = 1
    new.aim[0] = 1.0
    assert mind.todo == [("blue", 1), ("blue", 2)] and mind.stacked == {"blue": []}
    assert mind.attempts == {} and mind.aim[0] == 0.0
    assert new.step == 1 and new.rng is not None
    # The same (seed, step) draws the same numbers: runs are reproducible.
    assert copy.deepcopy(mind).next().rng.normal() == mind.next().rng.normal()


def test_skills_are_ordered_from_novice_to_expert():
    novice, expert = SKILLS["novice"], SKILLS["expert"]
    assert novice.delay > expert.delay and novice.velocity_noise > expert.velocity_noise
    assert novice.pointing_noise > expert.pointing_noise and novice.speed < expert.speed


def _trial(scenario, blocks, condition, time_limit, tmp_path, seed=1):
    from teleop_drake.operators.synthetic import make_synthetic_factory
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    scenario.assist.device = "cpu"
    spec = TrialSpec(condition, "1", trial="synthetic", task=TaskSpec(("blue", "pink"), 3),
                     time_limit=time_limit)
    return run_trial(scenario, spec, make_synthetic_factory(blocks, condition, "intermediate", seed),
                     tmp_path, blocks=blocks)


def test_in_exp_it_points_takes_the_ghost_and_stacks_a_block(scenario, settled_blocks_config1,
                                                             tmp_path):
    result = _trial(scenario, settled_blocks_config1, "exp", 25.0, tmp_path)
    codes = [e["code"] for e in result.events]
    assert "assist_on" in codes and "pickt" in codes, codes
    place = next((e for e in result.events if e["code"] == "place"), None)
    assert place is not None, codes
    assert place["support"].split("_")[0] == place["block"].split("_")[0]  # on its own colour
    assert place["tower_height"] == 2


def test_in_con_it_grasps_by_itself_without_assist(scenario, settled_blocks_config1, tmp_path):
    result = _trial(scenario, settled_blocks_config1, "con", 15.0, tmp_path)
    codes = [e["code"] for e in result.events]
    assert "pickt" in codes, codes
    assert "assist_on" not in codes  # there is nothing to engage in con


def test_in_exp_it_completes_a_tower_on_configuration_1(scenario, settled_blocks_config1, tmp_path):
    """The issue's acceptance test, and the suite's longest (about 155 simulated seconds): in the
    dense clutter of configuration 1 two blocks have no ghost from above; the operator points at
    their sides, nudges, comes back, and the pink tower stands at about 155 s with seed 1. The
    trial ends at the tower (the task asks for the pink one only)."""
    from teleop_drake.operators.synthetic import make_synthetic_factory
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    scenario.assist.device = "cpu"
    spec = TrialSpec("exp", "1", trial="tower", task=TaskSpec(("pink",), 3), time_limit=175.0)
    result = run_trial(scenario, spec, make_synthetic_factory(settled_blocks_config1, "exp",
                                                              "intermediate", 1),
                       tmp_path, blocks=settled_blocks_config1)
    towers = [e for e in result.events if e["code"] == "tower"]
    assert result.success and towers and towers[0]["color"] == "pink", \
        [e for e in result.events if e["code"] not in ("suggestion", "snap")]
