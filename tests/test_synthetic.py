"""The synthetic operator: the person model (skill, the one decision rule), its state copies, its
phases with the scene inputs fixed, and short trials in the real simulation through the same ports
a person uses."""

import copy
import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import teleop_drake.operators.synthetic as synthetic
from teleop_drake.clutter import BlockSpec
from teleop_drake.messages import NO_SUGGESTION, NUM_BUTTONS, Button, Suggestion
from teleop_drake.operators.base import OperatorSource, scene_inputs
from teleop_drake.operators.person import (
    GRASP_DEPTH,
    SKILLS,
    Decision,
    Skill,
    Slips,
    away_from_neighbour,
    block_yaw,
    clear_finger_yaw,
    decide,
    grasp_error,
    isolation,
    nearest_yaw,
    parse_skill,
    place_error,
)
from teleop_drake.operators.synthetic import HOVER, Mind, SyntheticOperator, make_synthetic_factory
from teleop_drake.study.runtime.events import TaskSpec


def test_the_fingers_go_where_the_neighbours_leave_room():
    p = np.array([0.5, 0.0, 0.0])
    # A neighbour 6 cm off along y: the fingers (4 cm either side) go along x instead.
    yaw = clear_finger_yaw(0.0, p, np.array([[0.5, 0.06, 0.0]]), [0.016], 0.04)
    assert abs(np.sin(yaw)) == pytest.approx(1.0)  # y_G = (sin yaw, -cos yaw) along x
    # Along x: the fingers go along y; of the two yaws that do, the one nearest neutral (0).
    assert clear_finger_yaw(0.0, p, np.array([[0.56, 0.0, 0.0]]), [0.016], 0.04) == pytest.approx(0.0)
    # Room alike all round (nothing near): the yaw nearest neutral, of faces at 80 degrees.
    assert clear_finger_yaw(np.deg2rad(80), p, np.zeros((0, 3)), [], 0.04) == pytest.approx(
        np.deg2rad(-10))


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
    new.bias[0] = 1.0
    assert mind.todo == [("blue", 1), ("blue", 2)] and mind.stacked == {"blue": []}
    assert mind.attempts == {} and mind.bias[0] == 0.0
    assert new.step == 1 and new.rng is not None
    assert copy.deepcopy(mind).next().rng.normal() == mind.next().rng.normal()


# The person model ---------------------------------------------------------------------------------
def test_skills_are_ordered_from_novice_to_expert():
    novice, expert = SKILLS["novice"], SKILLS["expert"]
    assert novice.delay > expert.delay and novice.velocity_noise > expert.velocity_noise
    assert novice.perception_noise > expert.perception_noise and novice.speed < expert.speed
    assert all(getattr(novice, e) >= getattr(expert, e) for e in Skill.ERRORS)


def test_the_noise_free_skill_has_no_errors_at_all():
    assert all(getattr(SKILLS["noise_free"], e) == 0.0 for e in Skill.ERRORS)


def test_a_skill_spec_names_a_skill_and_overrides_its_fields():
    skill = parse_skill("expert, patience=1.5,perception_noise=0.004")
    assert skill.patience == 1.5 and skill.perception_noise == 0.004
    assert skill.delay == SKILLS["expert"].delay
    for bad, words in (("wizard", "unknown synthetic skill"), ("expert,speeed=1", "FIELD=VALUE"),
                       ("expert,speed=fast", "not a number"), ("expert,delay=-1", ">= 0"),
                       ("expert,delay=nan", ">= 0")):
        with pytest.raises(ValueError, match=words):
            parse_skill(bad)


def test_practice_shrinks_every_error_and_nothing_else():
    skill = SKILLS["novice"]
    later = skill.practised(2)
    factor = (1 - skill.learning) ** 2
    for f in dataclasses.fields(Skill):
        expected = getattr(skill, f.name) * (factor if f.name in Skill.ERRORS else 1.0)
        assert getattr(later, f.name) == pytest.approx(expected), f.name
    assert skill.practised(0) == skill


def test_a_grasp_error_is_zero_at_the_aimed_grasp_from_any_side():
    extent = np.array([0.032, 0.032, 0.064])  # a 1x1x2 block, grasped along its long axis
    on_axis = np.array([0.0, 0.0, extent[2] / 2 - GRASP_DEPTH])  # its near face GRASP_DEPTH behind G
    np.testing.assert_allclose(grasp_error(on_axis, extent), 0.0, atol=1e-12)
    np.testing.assert_allclose(grasp_error(on_axis + [0.003, -0.002, 0.0], extent), [0.003, -0.002, 0])
    assert grasp_error(on_axis + [0, 0, 0.01], extent)[2] == pytest.approx(-0.01)  # too shallow
    assert grasp_error(on_axis - [0, 0, 0.01], extent)[2] == 0.0  # deeper, still on the block
    assert grasp_error(on_axis - [0, 0, 0.05], extent)[2] > 0  # past its far face


def test_a_place_error_is_zero_from_touching_up_to_the_clearance():
    support = np.array([0.4, 0.1, 0.064])
    for gap in (0.0, 0.003, 0.005):
        np.testing.assert_allclose(place_error(support + [0, 0, 0.016 + gap], support[2] + gap, support,
                                               0.005), 0.0, atol=1e-12)
    assert place_error(support + [0.01, 0, 0.03], support[2] + 0.014, support, 0.005)[0] == \
        pytest.approx(0.01)
    assert place_error(support, support[2] + 0.014, support, 0.005)[2] == pytest.approx(0.009)


@pytest.mark.parametrize(("error", "still", "waited", "slips", "expected"), [
    ([0.002, 0.0, 0.0], 0.5, 0.0, Slips(), Decision.ACT),  # aligned and settled
    ([0.002, 0.0, 0.0], 0.1, 0.0, Slips(), Decision.WAIT),  # aligned, still moving
    ([0.002, 0.0, 0.0], 0.0, 0.0, Slips(early_close=True), Decision.ACT),  # a hasty person
    ([0.010, 0.0, 0.0], 0.0, 0.0, Slips(early_close=True), Decision.ACT),  # ... takes 2 tolerances
    ([0.010, 0.0, 0.0], 0.5, 0.0, Slips(), Decision.ADJUST),  # still but off: corrects
    ([0.010, 0.0, 0.0], 0.1, 3.0, Slips(), Decision.ACT),  # out of patience, nearly there
    ([0.050, 0.0, 0.0], 0.1, 3.0, Slips(), Decision.GIVE_UP),  # out of patience, far off
    ([0.0, 0.0, -0.03], 0.1, 3.0, Slips(), Decision.GIVE_UP),  # ... or the fingers above the block
    ([0.050, 0.0, 0.0], 0.1, 3.0, Slips(early_close=True), Decision.ACT),  # a hasty one closes
])
def test_the_decision_rule(error, still, waited, slips, expected):
    skill = Skill(grasp_tolerance=0.006, settle=0.3, patience=3.0)
    assert decide(np.array(error), still, waited, skill, slips) == expected


@pytest.mark.parametrize(("error", "still", "waited", "grasping", "placing"), [
    ([0.002, 0.0, 0.0], 0.5, 0.0, Decision.ACT, Decision.ACT),  # aligned and settled: one rule
    ([0.005, 0.0, 0.004], 0.1, 3.0, Decision.ACT, Decision.ACT),  # out of patience, aligned
    ([0.010, 0.0, 0.0], 0.1, 3.0, Decision.ACT, Decision.GIVE_UP),  # the block would hang over
    ([0.0, 0.0, 0.008], 0.1, 3.0, Decision.ACT, Decision.GIVE_UP),  # ... or drop 1.3 cm
])
def test_out_of_patience_over_a_support_it_lets_go_only_where_the_block_will_stand(
        error, still, waited, grasping, placing):
    skill = Skill(grasp_tolerance=0.006, settle=0.3, patience=3.0)
    assert decide(np.array(error), still, waited, skill, Slips()) == grasping
    assert decide(np.array(error), still, waited, skill, Slips(), placing=True) == placing
    hasty = decide(np.array(error), still, waited, skill, Slips(early_close=True), placing=True)
    assert hasty == Decision.ACT  # a hasty person lets go anyway


# Two blue blocks and a grey one apart on an open table: what the operator does there does not
# hang on the course of a contact-rich scene. (On the study's clutter it did: seeded alike, a
# trial of config 1 picked at 37.5 s on an Intel Xeon and made no pick in 50 s on an AMD EPYC.)
OPEN_TABLE = [BlockSpec(name, colour, np.full(3, 0.032), RigidTransform([x, y, 0.0162]))
              for name, colour, x, y in (("blue_0", "blue", 0.5, -0.12), ("blue_1", "blue", 0.45, 0.1),
                                         ("grey_0", "grey", 0.62, 0.05))]


def _trial(scenario, condition, time_limit, tmp_path, seed=1):
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    scenario = scenario.with_assist(device="cpu", condition=condition)
    spec = TrialSpec(condition, "1", trial="synthetic", task=TaskSpec(("blue",), 2),
                     time_limit=time_limit)
    return run_trial(scenario, spec, make_synthetic_factory(OPEN_TABLE, condition, "intermediate", seed),
                     tmp_path, blocks=OPEN_TABLE)


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.parametrize("condition", ["exp", "con"])
def test_it_stacks_a_block_by_hand_in_con_and_through_the_ghosts_in_exp(scenario, condition, tmp_path):
    result = _trial(scenario, condition, 30.0, tmp_path)  # seeds 1 to 6 all finish in 11 to 15 s
    codes = [e["code"] for e in result.events]
    assert ("assist_on" in codes) == (condition == "exp"), codes  # nothing to engage in con
    assert "pickt" in codes, codes
    place = next((e for e in result.events if e["code"] == "place"), None)
    assert place is not None, codes
    assert place["support"].startswith("blue_") and place["block"].startswith("blue_")
    assert place["tower_height"] == 2 and result.success


SIZE = np.array([0.05, 0.05, 0.05])
BLOCKS = [SimpleNamespace(color="blue", size=SIZE) for _ in range(3)]
# Block 0 is the most isolated, so it is the base; block 1 is the first brought to it, block 2 is
# its neighbour along x (so its fingers go along y, at yaw 0).
P_WB = [np.array([0.3, 0.3, 0.025]), np.array([0.5, -0.1, 0.025]), np.array([0.62, -0.1, 0.025])]
R_DOWN = RotationMatrix(np.diag([1.0, -1.0, -1.0]))
X_FAR = RigidTransform(R_DOWN, [0.4, 0.0, 0.4])
X_ABOVE_1 = RigidTransform(R_DOWN, P_WB[1] + [0, 0, SIZE[2] / 2 + HOVER])  # where it lines up
X_GRASP_1 = RigidTransform(R_DOWN, P_WB[1] + [0, 0, SIZE[2] / 2 - GRASP_DEPTH])  # the aimed grasp
GHOST_ON_1 = Suggestion(kind="grasp", R_WG=R_DOWN.matrix(), p_WG=X_GRASP_1.translation())


def operator_alone(condition="exp", skill=SKILLS["noise_free"]):
    builder = DiagramBuilder()
    operator = builder.AddSystem(SyntheticOperator(BLOCKS, skill, RotationMatrix(),
                                                   expects_offers=condition != "con", seed=3))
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


def test_in_exp_it_lines_up_takes_the_ghost_lets_go_of_assist_closes_and_lifts():
    run = Run("exp")
    assert run.phase() == "choose"
    run.until("to_block", 0.05)
    run.simulator.AdvanceTo(0.1)
    assert np.linalg.norm(run.output("twist")) > 0 and not np.any(run.output("buttons"))
    run.fix(X_WG=X_ABOVE_1)  # lined up above block 1, no ghost yet
    run.until("hover", 0.05)
    run.simulator.AdvanceTo(1.0)
    assert run.phase() == "hover"  # it waits for a ghost (its patience is 3 s)
    run.fix(X_WG=X_ABOVE_1, suggestion=GHOST_ON_1)
    t = run.until("assist_grasp", 0.1)  # once it has seen the ghost for its reaction delay
    run.simulator.AdvanceTo(t + 0.02)  # it holds assist from the next update on
    assert run.output("buttons")[Button.ASSIST] == 1.0 and not np.any(run.output("twist"))
    run.fix(X_WG=X_GRASP_1, suggestion=GHOST_ON_1)  # assist took it there, and it stays
    t_grasp = run.until("grasp", 2.0)  # the arm has stopped: it lets go of assist ...
    assert t_grasp - t > 0.5
    t_close = run.until("closing", 1.0)  # ... and closes, by its own judgement of the alignment
    assert t_close - t_grasp >= SKILLS["noise_free"].settle - 0.011
    buttons = run.output("buttons")
    assert buttons[Button.ASSIST] == 0.0 and buttons[Button.GRIPPER] == 1.0
    in_hand = [RigidTransform(P_WB[0]), RigidTransform(X_GRASP_1.translation()), RigidTransform(P_WB[2])]
    run.fix(X_WG=X_GRASP_1, poses=in_hand, closed=True)
    run.until("lift", 1.1)
    assert run.output("twist")[5] > 0 and run.output("buttons")[Button.GRIPPER] == 0.0  # up: +z
    run.until("to_tower", 1.6)  # the block came up with the gripper
    assert run.operator.rejected_count(run.context) == 0


def test_in_con_a_lift_without_the_block_opens_and_counts_a_failure():
    run = Run("con")
    run.fix(X_WG=X_ABOVE_1)
    run.until("grasp", 0.1)  # nobody offers anything in con: it goes down by itself
    run.fix(X_WG=X_GRASP_1)
    run.until("closing", 1.0)  # aligned and settled: it closes
    assert run.output("buttons")[Button.GRIPPER] == 1.0
    run.until("lift", 1.1)
    run.fix(X_WG=RigidTransform(R_DOWN, X_GRASP_1.translation() + [0, 0, HOVER]), closed=True)
    run.until("nudge_above", 1.6)  # lifted, but the block stayed: the first failure nudges it
    assert run.output("buttons")[Button.GRIPPER] == 1.0  # opening again, in the same press


def test_it_corrects_a_misaligned_grasp_by_itself_before_closing():
    run = Run("con")
    run.fix(X_WG=X_ABOVE_1)
    run.until("grasp", 0.1)
    off = RigidTransform(R_DOWN, X_GRASP_1.translation() + [0.012, 0.0, 0.0])
    run.fix(X_WG=off)
    run.simulator.AdvanceTo(run.root.get_time() + 0.5)  # settled 12 mm off: it corrects
    assert run.phase() == "grasp"
    np.testing.assert_allclose(run.operator.GetMyContextFromRoot(run.root).get_abstract_state(0)
                               .get_value().goal.translation(), X_GRASP_1.translation(), atol=1e-9)
    assert not run.output("buttons")[Button.GRIPPER]


def test_the_same_closing_rule_runs_in_every_condition(monkeypatch):
    """Given the same perceived alignment, con, imp and exp decide alike: one function decides,
    and nothing in the operator asks which condition it is in."""
    calls = {}

    def spy(condition):
        def recorded(error, still_for, waited, skill, slips, placing=False):
            decision = decide(error, still_for, waited, skill, slips, placing)
            calls[condition].append((tuple(np.round(error, 9)), round(still_for, 6),
                                     round(waited, 6), decision))
            return decision
        return recorded

    for condition in ("con", "imp", "exp"):
        calls[condition] = []
        monkeypatch.setattr(synthetic, "decide", spy(condition))
        run = Run(condition)
        run.fix(X_WG=X_ABOVE_1)
        run.until("grasp", 3.5)  # imp and exp wait out their patience for a ghost first
        run.fix(X_WG=RigidTransform(R_DOWN, X_GRASP_1.translation() + [0.004, 0.0, -0.003]))
        run.until("closing", 2.0)
    assert calls["con"] and calls["con"][-1][-1] == Decision.ACT
    assert calls["con"] == calls["imp"] == calls["exp"]


def test_the_operator_reads_the_condition_only_to_know_whether_anything_is_offered():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(synthetic))
    names = [node for node in ast.walk(tree) if isinstance(node, ast.Constant)
             and node.value in ("con", "imp", "exp")]
    assert [n.value for n in names] == ["con"]  # make_synthetic_factory's expects_offers


def test_the_operator_state_lives_in_the_context():
    from context_checks import assert_state_lives_in_the_context

    diagram, operator = operator_alone("exp", SKILLS["novice"])

    def prepare(diagram, root):
        fix(diagram, root, X_WG=X_ABOVE_1, suggestion=GHOST_ON_1)

    def probe(diagram, root):
        context = operator.GetMyContextFromRoot(root)
        return [operator.phase(context), operator.GetOutputPort("twist").Eval(context),
                operator.GetOutputPort("buttons").Eval(context)]

    runs = assert_state_lives_in_the_context(diagram, probe, np.arange(0.05, 1.0, 0.05), prepare)
    assert "assist_grasp" in [r[0] for r in runs]
    assert NUM_BUTTONS == len(runs[0][2])


# Traps found in the study's first trials --------------------------------------------------------
def _seen(p_WB, X_WG=X_FAR) -> synthetic.Seen:
    p_WB = np.asarray(p_WB, float)
    return synthetic.Seen(p_WB, np.array([np.eye(3)] * len(p_WB)), X_WG, "none", None, None, False)


def test_the_tower_is_built_within_comfortable_reach():
    """The most isolated block at the edge of reach is not the base (lowering onto it drove the arm
    to its elbow's singularity); the most isolated one within reach is, and the far one is brought
    last."""
    blocks = [SimpleNamespace(color="blue", size=SIZE) for _ in range(4)]
    operator = SyntheticOperator(blocks, SKILLS["noise_free"], RotationMatrix(), expects_offers=True)
    # Isolation: 0.40 (block 0, out of reach), 0.35 (block 1), 0.07 (blocks 2 and 3, a pair).
    p_WB = np.array([[0.80, -0.15, 0.025], [0.40, -0.2, 0.025], [0.45, 0.15, 0.025], [0.5, 0.2, 0.025]])
    assert np.linalg.norm(p_WB[0, :2]) > synthetic.COMFORTABLE_REACH
    assert max(range(4), key=lambda k: isolation(p_WB, k)) == 0
    mind = operator._first_mind(_seen(p_WB))
    assert mind.bases == {"blue": 1} and mind.todo == [("blue", 2), ("blue", 3), ("blue", 0)]
    out_of_reach = p_WB + [0.4, 0.0, 0.0]
    assert operator._first_mind(_seen(out_of_reach)).bases == {"blue": 1}  # the nearest


def test_the_goal_yaw_is_the_one_nearest_the_start_pose_not_the_wrist_now():
    """A gripper already yawed by 170 degrees is not wound on to 180 for a block at 0: it turns
    back to 0 (the wrist once wound up attempt after attempt until joint 7 stood at its limit)."""
    operator = SyntheticOperator(BLOCKS, SKILLS["noise_free"], RotationMatrix(), expects_offers=True)
    wound = RigidTransform(RotationMatrix.MakeZRotation(np.deg2rad(170)) @ R_DOWN, [0.4, 0.0, 0.3])
    mind = Mind(3, {"blue": 0}, [("blue", 1)], stacked={"blue": []}).next()
    goal = operator._goal_above(mind, _seen(P_WB, wound), P_WB[1], 1, HOVER)
    R = goal.rotation().matrix()
    assert abs(np.arctan2(R[1, 0], R[0, 0])) < 1e-9


def test_an_attempt_that_loops_between_phases_is_given_up():
    """Phases that hand over to each other (lowering, backing up, lowering again) each start their
    own PHASE_LIMIT; the attempt as a whole still ends after ATTEMPT_LIMIT."""
    operator = SyntheticOperator(BLOCKS, SKILLS["noise_free"], RotationMatrix(), expects_offers=False)
    mind = Mind(3, {"blue": 0}, [("blue", 1)], stacked={"blue": []}).next()
    mind.history.append((0.0, X_FAR))
    mind.block, mind.colour, mind.phase = 1, "blue", "lower"
    t = synthetic.ATTEMPT_LIMIT + 0.01
    mind.phase_since = t - 1.0  # the phase itself has just begun
    operator._decide(mind, _seen(P_WB), t)
    assert mind.attempts == {1: 1} and mind.phase == "choose"


def test_a_pick_that_ran_out_of_time_nudges_the_block_as_a_pick_given_up_does():
    """Fingers stopped above a boxed-in block: every correction is too large, so it lines up again
    and grasps again, each phase short, until ATTEMPT_LIMIT. That failed pick nudges the block out
    of its neighbours' way (the noise-free operator, with nothing to vary its next attempt, went
    round this loop on one block for the last 245 s of a trial)."""
    operator = SyntheticOperator(BLOCKS, SKILLS["noise_free"], RotationMatrix(), expects_offers=False)
    mind = Mind(3, {"blue": 0}, [("blue", 1)], stacked={"blue": []}).next()
    mind.history.append((0.0, X_FAR))
    mind.block, mind.colour, mind.phase = 1, "blue", "grasp"
    t = synthetic.ATTEMPT_LIMIT + 0.01
    mind.phase_since = t - 1.0
    operator._decide(mind, _seen(P_WB), t)
    assert mind.attempts == {1: 1} and mind.phase == "nudge_above"
    start, direction = mind.push
    assert np.allclose(direction, away_from_neighbour(np.asarray(P_WB), 1))


def _holding_block_1_at_the_time_limit(held, phase):
    """The noise-free operator holding blue block 1 at `held`, 1 s into `phase`, just past
    ATTEMPT_LIMIT: (operator, mind, what it sees, t)."""
    operator = SyntheticOperator(BLOCKS, SKILLS["noise_free"], RotationMatrix(), expects_offers=False)
    mind = Mind(3, {"blue": 0}, [("blue", 1)], stacked={"blue": []}).next()
    X_held = RigidTransform(R_DOWN, held)
    mind.history.append((0.0, X_held))
    mind.block, mind.colour, mind.phase, mind.closed = 1, "blue", phase, True
    t = synthetic.ATTEMPT_LIMIT + 0.01
    mind.phase_since = t - 1.0
    return operator, mind, _seen([P_WB[0], held, P_WB[2]], X_held), t


def test_a_pick_that_closed_just_before_its_time_ran_out_lifts_its_block():
    """The gripper closed on the block 29 s into the attempt: lifting it at 30 s, it carries on to
    the tower (it once gave the attempt up there, opened, and dropped the block from 12 cm)."""
    operator, mind, seen, t = _holding_block_1_at_the_time_limit(P_WB[1] + [0.0, 0.0, 0.05], "lift")
    operator._decide(mind, seen, t)
    assert mind.phase == "lift" and mind.closed and not mind.attempts
    operator._decide(mind, seen, t + 0.6)
    assert mind.phase == "to_tower" and mind.closed and not mind.attempts


def test_a_placement_misjudges_the_tower_by_place_noise_a_pick_its_block_by_perception_noise():
    skill = dataclasses.replace(SKILLS["noise_free"], perception_noise=0.01, place_noise=0.0)
    operator = SyntheticOperator(BLOCKS, skill, RotationMatrix(), expects_offers=False)
    mind = Mind(3, {"blue": 0}, [("blue", 1)], stacked={"blue": []}).next()
    operator._new_attempt(mind, 0.0, placing=True)
    assert not np.any(mind.bias[:3])
    operator._new_attempt(mind, 0.0)
    assert np.all(mind.bias[:3] != 0.0)


def test_a_placement_that_ran_out_of_time_is_tried_once_more_before_it_lets_go():
    """Out of time lowering onto the tower, the block in hand: the first time it lines up again
    with the block still held (opening there dropped blocks from centimetres up); the second
    time it gives the attempt up and opens, as before."""
    operator, mind, seen, t = _holding_block_1_at_the_time_limit(P_WB[0] + [0.0, 0.0, 0.08], "lower")
    operator._decide(mind, seen, t)
    assert mind.phase == "to_tower" and mind.closed and mind.attempts == {}
    assert mind.attempt_since == t
    t += synthetic.ATTEMPT_LIMIT + 0.01
    mind.phase, mind.phase_since = "lower", t - 1.0
    operator._decide(mind, seen, t)
    assert mind.phase == "choose" and not mind.closed and mind.attempts == {1: 1}


def _given_up_over_the_tower(phase, held):
    """The noise-free operator holding blue block 1 at `held` over the base (block 0), still there
    for longer than its patience in `phase`, its hand at the neutral yaw: (operator, mind)."""
    operator = SyntheticOperator(BLOCKS, SKILLS["noise_free"], RotationMatrix(),
                                 expects_offers=phase == "assist_place")
    mind = Mind(3, {"blue": 0}, [("blue", 1)], stacked={"blue": []}).next()
    X_held = RigidTransform(R_DOWN, held)
    mind.history.append((0.0, X_held))
    mind.block, mind.colour, mind.phase, mind.closed = 1, "blue", phase, True
    mind.yaw, mind.settled_at, mind.assist = synthetic.NEUTRAL_YAW, 0.1, phase == "assist_place"
    operator._decide(mind, _seen([P_WB[0], held, P_WB[2]], X_held), SKILLS["noise_free"].patience + 1.0)
    return operator, mind


@pytest.mark.parametrize("phase", ["lower", "assist_place"])
def test_a_placement_stopped_high_above_the_tower_is_tried_again_with_the_hand_turned(phase):
    """The held block stopped 3 cm above the tower's top (the hand on a tall neighbour) and its
    patience ran out: it backs up and lines up again an eighth of a turn round, by hand or after
    assist alike (it used to hover so until the attempt ran out of time, then let the block drop)."""
    high = P_WB[0] + [0.0, 0.0, SIZE[2] + 0.03]
    operator, mind = _given_up_over_the_tower(phase, high)
    assert mind.phase == "to_tower" and mind.closed and mind.turns == 1
    seen = _seen([P_WB[0], high, P_WB[2]])
    eighth = RotationMatrix.MakeZRotation(synthetic.NEUTRAL_YAW + np.pi / 4) @ R_DOWN
    goal = operator._goal_above(mind, seen, P_WB[0], 0, 0.1)  # where it lines up again
    assert np.allclose(goal.rotation().matrix(), eighth.matrix(), atol=1e-12)
    mind.turns = 3  # three eighths round from neutral: the wrist takes the other way, 1/8 back
    goal = operator._goal_above(mind, seen, P_WB[0], 0, 0.1)
    back = RotationMatrix.MakeZRotation(synthetic.NEUTRAL_YAW - np.pi / 4) @ R_DOWN
    assert np.allclose(goal.rotation().matrix(), back.matrix(), atol=1e-12)
    operator._new_attempt(mind, 10.0, placing=True)  # tried once more: the hand stays turned
    assert mind.turns == 3
    operator._new_attempt(mind, 20.0)  # the next pick starts from the chosen yaw again
    assert mind.turns == 0


def test_a_placement_given_up_beside_the_tower_at_its_height_keeps_the_hand_as_it_was():
    """Off sideways at the right height nothing stopped the hand: it lines up again unturned."""
    beside = P_WB[0] + [0.02, 0.0, SIZE[2] + 0.003]
    _, mind = _given_up_over_the_tower("lower", beside)
    assert mind.phase == "to_tower" and mind.turns == 0


def test_a_ghost_that_led_astray_is_not_taken_again_in_that_attempt():
    """Assist parked the gripper 5 cm from where it believes the block is: it goes back to line up
    by itself and does not take the same ghost again (once it pressed and released assist every
    0.8 s for minutes)."""
    run = Run("exp")
    run.fix(X_WG=X_ABOVE_1, suggestion=GHOST_ON_1)
    run.until("assist_grasp", 0.5)
    astray = RigidTransform(R_DOWN, X_GRASP_1.translation() + [0.05, 0.0, 0.0])
    run.fix(X_WG=astray, suggestion=GHOST_ON_1)
    run.until("grasp", 2.0)
    run.until("to_block", 1.0)  # too far off: back up to line up again
    phases, pressed = set(), 0.0
    for _ in range(200):
        run.simulator.AdvanceTo(run.root.get_time() + 0.01)
        phases.add(run.phase())
        pressed = max(pressed, run.output("buttons")[Button.ASSIST])
    assert "assist_grasp" not in phases and pressed == 0.0


def test_a_tower_knocked_over_after_it_was_finished_is_built_again():
    """Block 1 was stacked on the base (block 0) and nothing was left to do; then it was knocked
    onto the table. The operator sees it and brings it again (it used to sit still, believing it
    had finished, for the rest of most trials that timed out)."""
    operator = SyntheticOperator(BLOCKS, SKILLS["noise_free"], RotationMatrix(), expects_offers=False)
    on_base = P_WB[0] + [0.0, 0.0, SIZE[2]]
    mind = Mind(3, {"blue": 0}, [], stacked={"blue": [1]}).next()
    mind.history.append((0.0, X_FAR))
    mind.phase = "done"
    operator._decide(mind, _seen([P_WB[0], on_base, P_WB[2]]), 1.0)
    assert mind.phase == "done" and mind.stacked == {"blue": [1]}  # standing: nothing to do
    knocked = [P_WB[0], P_WB[0] + [0.08, 0.0, 0.0], P_WB[2]]
    operator._decide(mind, _seen(knocked), 1.01)
    assert mind.stacked == {"blue": []} and mind.todo == [("blue", 1)]
    assert mind.phase == "to_block" and mind.block == 1


def test_blocks_above_a_fallen_one_go_back_on_the_list_bottom_first():
    blocks = [SimpleNamespace(color="blue", size=SIZE) for _ in range(4)]
    operator = SyntheticOperator(blocks, SKILLS["noise_free"], RotationMatrix(), expects_offers=False)
    mind = Mind(3, {"blue": 0}, [("blue", 3)], stacked={"blue": [1, 2]}).next()
    # Block 1 slid off the base; block 2 still sits on block 1 (both on the table now).
    p1 = P_WB[0] + [0.1, 0.0, 0.0]
    operator._review_towers(mind, _seen([P_WB[0], p1, p1 + [0.0, 0.0, SIZE[2]], P_WB[2]]))
    assert mind.stacked == {"blue": []} and mind.todo == [("blue", 1), ("blue", 2), ("blue", 3)]


def test_blocks_set_aside_are_tried_again_round_after_round():
    """Every block left has failed MAX_ATTEMPTS times: a new round begins (it used to stop after
    two rounds and sit still for the rest of the trial)."""
    operator = SyntheticOperator(BLOCKS, SKILLS["noise_free"], RotationMatrix(), expects_offers=False)
    mind = Mind(3, {"blue": 0}, [("blue", 1), ("blue", 2)], stacked={"blue": []}).next()
    mind.history.append((0.0, X_FAR))
    for round_ in range(3):
        mind.attempts = {1: synthetic.MAX_ATTEMPTS, 2: synthetic.MAX_ATTEMPTS}
        mind.phase = "choose"
        operator._decide(mind, _seen(P_WB), 1.0 + round_)
        assert mind.phase == "to_block" and mind.block == 1 and mind.attempts == {}


def test_an_arm_that_will_not_line_up_is_sent_home_before_the_next_attempt():
    """The gripper stays where it is (an arm wound against its joint limits does not point where
    it is told): after PHASE_LIMIT of lining up it gives the attempt up, presses Home, holds still
    (a twist would cancel the homing) and, once the arm has stopped, chooses again."""
    run = Run("con")
    run.until("to_block", 0.05)
    t = run.until("homing", synthetic.PHASE_LIMIT + 0.1)
    assert t == pytest.approx(synthetic.PHASE_LIMIT, abs=0.05)
    run.simulator.AdvanceTo(t + 0.01)
    assert run.output("buttons")[Button.HOME] == 1.0 and not np.any(run.output("twist"))
    run.simulator.AdvanceTo(t + synthetic.HOME_PRESS + 0.05)
    assert run.output("buttons")[Button.HOME] == 0.0 and not np.any(run.output("twist"))
    assert run.until("to_block", synthetic.HOME_WAIT[1]) - t >= synthetic.HOME_WAIT[0]
