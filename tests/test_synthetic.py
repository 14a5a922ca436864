"""The synthetic operator: its geometry helpers, its state copies, and short trials in the real
simulation through the same ports a person uses."""

import copy
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.messages import NO_SUGGESTION, NUM_BUTTONS, Button, Suggestion
from teleop_drake.operators.base import OperatorSource, scene_inputs
from teleop_drake.operators.synthetic import (
    GRASP_DEPTH,
    HOVER,
    SKILLS,
    Mind,
    SyntheticOperator,
    block_yaw,
    isolation,
    nearest_yaw,
)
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

    scenario = scenario.with_assist(device="cpu")
    spec = TrialSpec(condition, "1", trial="synthetic", task=TaskSpec(("blue", "pink"), 3),
                     time_limit=time_limit)
    return run_trial(scenario, spec, make_synthetic_factory(blocks, condition, "intermediate", seed),
                     tmp_path, blocks=blocks)


@pytest.mark.slow
@pytest.mark.integration
def test_in_exp_it_points_takes_the_ghost_and_stacks_a_block(scenario, settled_blocks_config1,
                                                             tmp_path):
    result = _trial(scenario, settled_blocks_config1, "exp", 25.0, tmp_path)
    codes = [e["code"] for e in result.events]
    assert "assist_on" in codes and "pickt" in codes, codes
    place = next((e for e in result.events if e["code"] == "place"), None)
    assert place is not None, codes
    assert place["support"].split("_")[0] == place["block"].split("_")[0]  # on its own colour
    assert place["tower_height"] == 2


@pytest.mark.slow
@pytest.mark.integration
def test_in_con_it_grasps_by_itself_without_assist(scenario, settled_blocks_config1, tmp_path):
    result = _trial(scenario, settled_blocks_config1, "con", 15.0, tmp_path)
    codes = [e["code"] for e in result.events]
    assert "pickt" in codes, codes
    assert "assist_on" not in codes  # there is nothing to engage in con


# The operator alone, its scene inputs fixed ------------------------------------------------------
SIZE = np.array([0.05, 0.05, 0.05])
BLOCKS = [SimpleNamespace(color="blue", size=SIZE) for _ in range(3)]
# Block 0 is the most isolated, so it is the base; block 1 is the first brought to it.
P_WB = [np.array([0.3, 0.3, 0.025]), np.array([0.5, -0.1, 0.025]), np.array([0.5, 0.0, 0.025])]
R_DOWN = RotationMatrix(np.diag([1.0, -1.0, -1.0]))
X_FAR = RigidTransform(R_DOWN, [0.4, 0.0, 0.4])
X_ABOVE_1 = RigidTransform(R_DOWN, P_WB[1] + [0, 0, SIZE[2] / 2 + HOVER])  # where it lines up
GHOST_ON_1 = Suggestion(kind="grasp", R_WG=R_DOWN.matrix(), p_WG=P_WB[1] + [0, 0, 0.01])


def operator_alone(condition="exp"):
    builder = DiagramBuilder()
    operator = builder.AddSystem(SyntheticOperator(BLOCKS, condition, SKILLS["intermediate"],
                                                   RotationMatrix(), seed=3, period=0.01))
    for name, port in scene_inputs(operator).items():
        builder.ExportInput(port, name)
    return builder.Build(), operator


def fix(diagram, root, X_WG=X_FAR, poses=None, closed=False, suggestion=NO_SUGGESTION):
    poses = [RigidTransform(p) for p in P_WB] if poses is None else poses
    diagram.GetInputPort("X_WG").FixValue(root, X_WG)
    diagram.GetInputPort("block_poses").FixValue(root, poses)
    diagram.GetInputPort("gripper_closed").FixValue(root, [float(closed)])
    diagram.GetInputPort("suggestion").FixValue(root, suggestion)


def test_it_is_an_operator_source_watching_the_scene_inputs():
    _, operator = operator_alone()
    assert isinstance(operator, OperatorSource)
    assert set(scene_inputs(operator)) == {"X_WG", "block_poses", "gripper_closed", "suggestion"}
    assert [operator.get_output_port(i).get_name() for i in range(2)] == ["twist", "buttons"]


class Run:
    """The operator alone in a Simulator, stepped one update at a time."""

    def __init__(self, condition):
        self.diagram, self.operator = operator_alone(condition)
        self.simulator = Simulator(self.diagram)
        self.root = self.simulator.get_mutable_context()
        self.context = self.operator.GetMyContextFromRoot(self.root)
        self.fix()

    def fix(self, **inputs):
        fix(self.diagram, self.root, **inputs)

    def phase(self):
        return self.operator.phase(self.context)

    def output(self, name):
        return self.operator.GetOutputPort(name).Eval(self.context).copy()

    def until(self, phase, within):
        """Advances until the operator is in `phase`; returns the time it got there."""
        t_end = self.root.get_time() + within
        while self.phase() != phase:
            assert self.root.get_time() < t_end, f"still {self.phase()}, not {phase}"
            self.simulator.AdvanceTo(self.root.get_time() + 0.01)
        return self.root.get_time()


def test_in_exp_it_lines_up_points_takes_the_ghost_closes_and_lifts():
    run = Run("exp")
    assert run.phase() == "choose"
    run.until("to_block", 0.05)
    run.simulator.AdvanceTo(0.1)
    assert np.linalg.norm(run.output("twist")) > 0 and not np.any(run.output("buttons"))
    run.fix(X_WG=X_ABOVE_1)  # lined up above block 1, no ghost yet
    run.until("point_grasp", 0.05)
    run.simulator.AdvanceTo(1.0)
    assert run.phase() == "point_grasp"  # it waits (its patience is 3 s)
    run.fix(X_WG=X_ABOVE_1, suggestion=GHOST_ON_1)
    t = run.until("assist_grasp", 0.05)  # it has pointed for longer than its delay
    run.simulator.AdvanceTo(t + 0.02)  # it holds assist from the next update on
    assert run.output("buttons")[Button.ASSIST] == 1.0 and not np.any(run.output("twist"))
    X_at_ghost = RigidTransform(R_DOWN, GHOST_ON_1.p_WG)
    run.fix(X_WG=X_at_ghost, suggestion=GHOST_ON_1)  # assist took it there
    t_close = run.until("closing", 2.0)
    assert t_close - t > 1.5  # it holds assist until the arm has surely stopped
    buttons = run.output("buttons")
    assert buttons[Button.ASSIST] == 0.0 and buttons[Button.GRIPPER] == 1.0
    in_hand = [RigidTransform(P_WB[0]), RigidTransform(GHOST_ON_1.p_WG), RigidTransform(P_WB[2])]
    run.fix(X_WG=X_at_ghost, poses=in_hand, closed=True)
    run.until("lift", 1.1)
    assert run.output("twist")[5] > 0 and run.output("buttons")[Button.GRIPPER] == 0.0  # up: +z
    run.until("to_tower", 1.6)  # the block came up with the gripper
    assert run.operator.rejected_count(run.context) == 0


def test_in_con_a_lift_without_the_block_opens_and_counts_a_failure():
    run = Run("con")
    run.fix(X_WG=X_ABOVE_1)
    run.until("descend", 0.1)  # nobody offers anything in con: it goes down by itself
    # At the grasp: the gripper centre GRASP_DEPTH below the block's top.
    X_grasp = RigidTransform(R_DOWN, P_WB[1] + [0, 0, SIZE[2] / 2 - GRASP_DEPTH])
    run.fix(X_WG=X_grasp)
    run.until("closing", 8.1)  # arrived, or out of time on its pointing error: it closes anyway
    assert run.output("buttons")[Button.GRIPPER] == 1.0
    run.until("lift", 1.1)
    run.fix(X_WG=RigidTransform(R_DOWN, X_grasp.translation() + [0, 0, HOVER]), closed=True)
    run.until("nudge_above", 1.6)  # lifted, but the block stayed: the first failure nudges it
    assert run.output("buttons")[Button.GRIPPER] == 1.0  # opening again, in the same press


def test_the_operator_state_lives_in_the_context():
    from context_checks import assert_state_lives_in_the_context

    diagram, operator = operator_alone("exp")

    def prepare(diagram, root):
        fix(diagram, root, X_WG=X_ABOVE_1, suggestion=GHOST_ON_1)

    def probe(diagram, root):
        context = operator.GetMyContextFromRoot(root)
        return [operator.phase(context), operator.GetOutputPort("twist").Eval(context),
                operator.GetOutputPort("buttons").Eval(context)]

    runs = assert_state_lives_in_the_context(diagram, probe, np.arange(0.05, 1.0, 0.05), prepare)
    assert [r[0] for r in runs][-1] == "assist_grasp"
    assert NUM_BUTTONS == len(runs[0][2])
