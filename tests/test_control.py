"""Each control system alone, in a small diagram advanced by a Simulator."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from teleop_drake import se3
from teleop_drake.control.diff_ik import PostureDiffIK
from teleop_drake.control.gripper import GripperCommand
from teleop_drake.control.se3_filter import SE3LowPassFilter
from teleop_drake.control.twist_integrator import TwistIntegrator
from teleop_drake.messages import NUM_BUTTONS, WRIST_VIEW, Button
from teleop_drake.operators.scripted import ScriptedSource
from teleop_drake.robot.model import GRIPPER_FRAME
from teleop_drake.robot.panda import make_arm_plant
from teleop_drake.se3 import R_GD_WRIST

PERIOD = 0.01
Q_HOME = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785])
X_WG_START = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.45, 0.0, 0.35])


def integrator_diagram(script, X_WG_measured=X_WG_START, **kwargs):
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(script, PERIOD))
    integrator = builder.AddSystem(TwistIntegrator(PERIOD, X_WG_START, **kwargs))
    measured = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WG_measured)))
    builder.Connect(source.GetOutputPort("twist"), integrator.GetInputPort("twist"))
    builder.Connect(source.GetOutputPort("buttons"), integrator.GetInputPort("buttons"))
    builder.Connect(measured.get_output_port(), integrator.GetInputPort("X_WG_measured"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    return simulator, integrator


def goal(simulator, integrator) -> RigidTransform:
    context = integrator.GetMyContextFromRoot(simulator.get_context())
    return integrator.GetOutputPort("X_WG_goal").Eval(context)


def constant(twist, buttons=()):
    b = np.zeros(NUM_BUTTONS)
    b[list(buttons)] = 1
    return lambda t: (np.asarray(twist, float), b)


def test_integrator_moves_goal_at_commanded_speed_in_world_view():
    # device forward (+y) in the workspace view is world +x; full deflection = max speed
    simulator, integrator = integrator_diagram(
        constant([0, 0, 0, 0, 1, 0]), max_linear_speed=0.1, max_lead_distance=10.0
    )
    simulator.AdvanceTo(0.5)
    X = goal(simulator, integrator)
    # 50 updates of 1 mm each, at t = 0, 0.01, ..., 0.49 (the one due at 0.5 runs when time goes on):
    # the source's unrestricted update runs before the integrator's discrete one at each instant,
    # so the twist counts from t = 0.
    np.testing.assert_allclose(X.translation() - X_WG_START.translation(), [0.05, 0, 0], atol=1e-9)
    assert se3.angle_between(X.rotation(), X_WG_START.rotation()) < 1e-12


def test_goal_lead_is_bounded_when_the_arm_does_not_follow():
    simulator, integrator = integrator_diagram(
        constant([0, 0, 1, 0, 1, 0]), max_lead_distance=0.05, max_lead_angle=0.3
    )
    simulator.AdvanceTo(3.0)  # measured pose never moves
    X = goal(simulator, integrator)
    assert np.linalg.norm(X.translation() - X_WG_START.translation()) == pytest.approx(0.05)
    assert se3.angle_between(X.rotation(), X_WG_START.rotation()) == pytest.approx(0.3)


def test_swap_view_switches_to_the_gripper_frame():
    def script(t):
        buttons = np.zeros(NUM_BUTTONS)
        buttons[Button.VIEW] = 1.0 if t < 0.05 else 0.0
        return np.array([0, 0, 0, 0, 1.0 if t >= 0.1 else 0.0, 0]), buttons

    simulator, integrator = integrator_diagram(script, max_lead_distance=10.0)
    simulator.AdvanceTo(0.6)
    context = integrator.GetMyContextFromRoot(simulator.get_context())
    assert integrator.GetOutputPort("view").Eval(context)[0] == WRIST_VIEW
    motion = goal(simulator, integrator).translation() - X_WG_START.translation()
    # device forward in the wrist view = along the approach axis z_G (down, here)
    expected_direction = X_WG_START.rotation() @ R_GD_WRIST @ np.array([0, 1.0, 0])
    np.testing.assert_allclose(motion / np.linalg.norm(motion), expected_direction, atol=1e-9)


def test_home_glides_back_and_operator_input_cancels_it():
    X_away = RigidTransform(RotationMatrix.MakeZRotation(0.5) @ X_WG_START.rotation(),
                            X_WG_START.translation() + [0.1, 0.1, -0.1])

    def script(t):
        buttons = np.zeros(NUM_BUTTONS)
        buttons[Button.HOME] = 1.0 if 0.1 <= t < 0.2 else 0.0
        return np.zeros(6), buttons

    simulator, integrator = integrator_diagram(script, X_WG_measured=X_away, max_lead_distance=1.0,
                                               max_lead_angle=3.0, home_speed=0.15)
    integrator.set_goal(integrator.GetMyMutableContextFromRoot(simulator.get_context()), X_away)
    simulator.AdvanceTo(0.5)
    context = integrator.GetMyContextFromRoot(simulator.get_context())
    assert integrator.GetOutputPort("homing").Eval(context)[0] == 1.0
    d_mid = se3.pose_distance(goal(simulator, integrator), X_WG_START)
    assert 0 < d_mid < se3.pose_distance(X_away, X_WG_START)
    simulator.AdvanceTo(3.0)
    assert se3.pose_distance(goal(simulator, integrator), X_WG_START) < 1e-3
    assert integrator.GetOutputPort("homing").Eval(context)[0] == 0.0


def filter_response(X_in, X_initial, time_constant=0.05, duration=1.0):
    builder = DiagramBuilder()
    f = builder.AddSystem(SE3LowPassFilter(PERIOD, time_constant, X_initial))
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_in)))
    builder.Connect(source.get_output_port(), f.GetInputPort("X_in"))
    simulator = Simulator(builder.Build())
    context = f.GetMyContextFromRoot(simulator.get_context())
    history = []
    for k in range(1, int(round(duration / PERIOD)) + 1):
        simulator.AdvanceTo((k - 0.5) * PERIOD)  # between updates: sample k holds k updates
        history.append(RigidTransform(f.get_output_port().Eval(context)))  # a copy, not the cache
    return history, f.alpha


def test_filter_step_response_is_monotone_and_settles():
    X_in = RigidTransform(RotationMatrix.MakeXRotation(2.5) @ RotationMatrix.MakeZRotation(1.0),
                          [0.3, -0.2, 0.1])
    history, alpha = filter_response(X_in, RigidTransform(), time_constant=0.05)
    assert alpha == pytest.approx(1 - np.exp(-PERIOD / 0.05))
    angles = [se3.angle_between(X.rotation(), X_in.rotation()) for X in history]
    distances = [np.linalg.norm(X.translation() - X_in.translation()) for X in history]
    assert all(b < a for a, b in zip(angles, angles[1:]) if a > 1e-9)  # no overshoot on rotation
    assert all(b < a for a, b in zip(distances, distances[1:]) if a > 1e-9)
    # Exact first-order decay: after k updates the error is (1 - alpha)^k of the initial one.
    k = 10
    initial = se3.angle_between(RotationMatrix(), X_in.rotation())
    assert angles[k - 1] == pytest.approx(initial * (1 - alpha) ** k, rel=1e-6)
    assert history[-1].IsNearlyEqualTo(X_in, 1e-6)  # steady state is the input
    for X in history:  # every output is a proper rotation
        R = X.rotation().matrix()
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)


def measure_the_command(builder, ik):
    """With no arm to measure, the IK's joints are measured as commanded (a perfect controller)."""
    builder.Connect(ik.GetOutputPort("joint_positions"), ik.GetInputPort("q_measured"))


def test_diff_ik_tracks_a_pose_goal():
    arm = make_arm_plant()
    q0 = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785])
    context = arm.CreateDefaultContext()
    arm.SetPositions(context, q0)
    G = arm.GetFrameByName(GRIPPER_FRAME)
    X_start = arm.CalcRelativeTransform(context, arm.world_frame(), G)
    X_goal = RigidTransform(RotationMatrix.MakeZRotation(0.4) @ X_start.rotation(),
                            X_start.translation() + [0.08, -0.1, -0.12])

    builder = DiagramBuilder()
    ik = builder.AddSystem(PostureDiffIK(arm, PERIOD, q0))
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_goal)))
    builder.Connect(source.get_output_port(), ik.GetInputPort("X_AE_desired"))
    nominal = builder.AddSystem(ConstantVectorSource(q0))
    builder.Connect(nominal.get_output_port(), ik.GetInputPort("q_nominal"))
    measure_the_command(builder, ik)
    simulator = Simulator(builder.Build())
    ik.SetPositions(ik.GetMyMutableContextFromRoot(simulator.get_context()), q0)
    simulator.AdvanceTo(3.0)
    q = ik.GetOutputPort("joint_positions").Eval(ik.GetMyContextFromRoot(simulator.get_context()))
    arm.SetPositions(context, q)
    X = arm.CalcRelativeTransform(context, arm.world_frame(), G)
    assert np.linalg.norm(X.translation() - X_goal.translation()) < 1e-3
    assert se3.angle_between(X.rotation(), X_goal.rotation()) < np.deg2rad(0.5)
    lower, upper = arm.GetPositionLowerLimits(), arm.GetPositionUpperLimits()
    assert np.all(q > lower) and np.all(q < upper)


def test_diff_ik_null_space_follows_the_nominal_posture_port():
    # Same gripper goal, two nominal postures that differ in the elbow's swivel: the gripper
    # reaches the goal both times, and each arm ends closer to its own nominal posture.
    arm = make_arm_plant()
    context = arm.CreateDefaultContext()
    arm.SetPositions(context, Q_HOME)
    G = arm.GetFrameByName(GRIPPER_FRAME)
    X_goal = arm.CalcRelativeTransform(context, arm.world_frame(), G)
    swivel = np.array([0.4, 0.0, -0.4, 0.0, 0.0, 0.0, 0.0])

    def settle(q_nominal):
        builder = DiagramBuilder()
        ik = builder.AddSystem(PostureDiffIK(arm, PERIOD, Q_HOME, joint_centering_gain=1.0))
        goal = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_goal)))
        nominal = builder.AddSystem(ConstantVectorSource(q_nominal))
        builder.Connect(goal.get_output_port(), ik.GetInputPort("X_AE_desired"))
        builder.Connect(nominal.get_output_port(), ik.GetInputPort("q_nominal"))
        measure_the_command(builder, ik)
        simulator = Simulator(builder.Build())
        simulator.AdvanceTo(4.0)
        q = ik.GetOutputPort("joint_positions").Eval(ik.GetMyContextFromRoot(simulator.get_context()))
        arm.SetPositions(context, q)
        X = arm.CalcRelativeTransform(context, arm.world_frame(), G)
        assert np.linalg.norm(X.translation() - X_goal.translation()) < 1e-3
        assert se3.angle_between(X.rotation(), X_goal.rotation()) < np.deg2rad(0.5)
        return q

    q_plus, q_minus = settle(Q_HOME + swivel), settle(Q_HOME - swivel)
    assert np.linalg.norm(q_plus - q_minus) > 0.1  # the null space moved
    assert np.linalg.norm(q_plus - (Q_HOME + swivel)) < np.linalg.norm(q_minus - (Q_HOME + swivel))
    assert np.linalg.norm(q_minus - (Q_HOME - swivel)) < np.linalg.norm(q_plus - (Q_HOME - swivel))


def test_gripper_toggles_on_presses_and_ramps():
    def script(t):
        buttons = np.zeros(NUM_BUTTONS)
        buttons[Button.GRIPPER] = 1.0 if (0.1 <= t < 0.3) or (1.0 <= t < 1.05) else 0.0
        return np.zeros(6), buttons

    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(script, PERIOD))
    gripper = builder.AddSystem(GripperCommand(PERIOD, open_position=0.04, speed=0.1))
    builder.Connect(source.GetOutputPort("buttons"), gripper.GetInputPort("buttons"))
    simulator = Simulator(builder.Build())
    context = gripper.GetMyContextFromRoot(simulator.get_context())

    def finger():
        return gripper.GetOutputPort("finger_desired_state").Eval(context)

    simulator.AdvanceTo(0.25)  # pressed (held), closing at 0.1 m/s
    q, v = finger()
    assert gripper.GetOutputPort("closed").Eval(context)[0] == 1.0
    assert 0.0 < q < 0.04 and v == pytest.approx(-0.1)
    simulator.AdvanceTo(0.9)  # one press toggles once, however long it is held
    assert tuple(finger()) == (0.0, 0.0)
    simulator.AdvanceTo(1.6)
    assert gripper.GetOutputPort("closed").Eval(context)[0] == 0.0
    assert finger()[0] == pytest.approx(0.04)


def test_twist_integrator_rejects_nothing_silently_with_constant_source():
    # A ConstantVectorSource works as an operator too: the port contract is just two vectors.
    builder = DiagramBuilder()
    integrator = builder.AddSystem(TwistIntegrator(PERIOD, X_WG_START))
    twist = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    buttons = builder.AddSystem(ConstantVectorSource(np.zeros(NUM_BUTTONS)))
    measured = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WG_START)))
    builder.Connect(twist.get_output_port(), integrator.GetInputPort("twist"))
    builder.Connect(buttons.get_output_port(), integrator.GetInputPort("buttons"))
    builder.Connect(measured.get_output_port(), integrator.GetInputPort("X_WG_measured"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(1.0)
    assert goal(simulator, integrator).IsNearlyEqualTo(X_WG_START, 1e-12)


def test_assist_driver_goes_to_standoff_then_straight_in_and_releases_at_once():
    from teleop_drake.control.assist_driver import GOING_IN, IDLE, TO_STANDOFF, AssistDriver
    from teleop_drake.messages import Suggestion

    driver = AssistDriver(PERIOD, Q_HOME)
    context = driver.CreateDefaultContext()
    R = np.diag([1.0, -1.0, -1.0])
    q_found = Q_HOME + 0.1
    suggestion = Suggestion("grasp", R, np.array([0.5, 0.0, 0.02]), standoff=0.1, q=q_found)
    driver.GetInputPort("suggestion").FixValue(context, suggestion)
    buttons = np.zeros(NUM_BUTTONS)
    buttons[Button.ASSIST] = 1
    driver.GetInputPort("buttons").FixValue(context, buttons)
    driver.GetInputPort("X_WG").FixValue(context, X_WG_START)

    def step():
        context.SetDiscreteState(driver.EvalUniquePeriodicDiscreteUpdate(context).value())
        phase = context.get_discrete_state(0).get_value()[0]
        return phase, driver.GetOutputPort("assist_target").Eval(context)

    np.testing.assert_array_equal(driver.GetOutputPort("q_nominal").Eval(context), Q_HOME)
    phase, target = step()
    assert phase == TO_STANDOFF  # standoff: 10 cm back along the approach axis (up, here)
    # While engaged, the IK's null space is pulled toward the posture the reach check found.
    np.testing.assert_array_equal(driver.GetOutputPort("q_nominal").Eval(context), q_found)
    np.testing.assert_allclose(target.translation(), [0.5, 0.0, 0.12], atol=1e-12)
    driver.GetInputPort("X_WG").FixValue(context, RigidTransform(RotationMatrix(R), [0.5, 0, 0.121]))
    phase, target = step()
    assert phase == GOING_IN
    np.testing.assert_allclose(target.translation(), [0.5, 0.0, 0.02], atol=1e-12)
    driver.GetInputPort("buttons").FixValue(context, np.zeros(NUM_BUTTONS))
    phase, _ = step()
    assert phase == IDLE
    assert driver.GetOutputPort("assist_engaged").Eval(context)[0] == 0.0
    np.testing.assert_array_equal(driver.GetOutputPort("q_nominal").Eval(context), Q_HOME)


def test_integrator_follows_assist_at_bounded_speed_and_resumes_without_a_jump():
    target = RigidTransform(X_WG_START.rotation(), X_WG_START.translation() + [0.0, 0.0, -0.2])

    def script(t):
        return np.zeros(6), np.zeros(NUM_BUTTONS)

    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(script, PERIOD))
    integrator = builder.AddSystem(TwistIntegrator(PERIOD, X_WG_START, max_lead_distance=10.0,
                                                   assist_linear_speed=0.1))
    measured = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WG_START)))
    assist_target = builder.AddSystem(ConstantValueSource(AbstractValue.Make(target)))
    builder.Connect(source.GetOutputPort("twist"), integrator.GetInputPort("twist"))
    builder.Connect(source.GetOutputPort("buttons"), integrator.GetInputPort("buttons"))
    builder.Connect(measured.get_output_port(), integrator.GetInputPort("X_WG_measured"))
    builder.Connect(assist_target.get_output_port(), integrator.GetInputPort("assist_target"))
    builder.ExportInput(integrator.GetInputPort("assist_engaged"), "engaged")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    diagram.get_input_port(0).FixValue(root, [1.0])
    simulator.AdvanceTo(0.505)  # 51 updates of 1 mm toward the target
    moved = X_WG_START.translation()[2] - goal(simulator, integrator).translation()[2]
    assert moved == pytest.approx(0.051, abs=1e-9)
    diagram.get_input_port(0).FixValue(root, [0.0])  # released: the goal stays where it is
    simulator.AdvanceTo(1.0)
    assert X_WG_START.translation()[2] - goal(simulator, integrator).translation()[2] == pytest.approx(
        moved, abs=1e-12)


# State lives in the Context: each stateful control system, in a small diagram, through
# `context_checks.assert_state_lives_in_the_context` -------------------------------------------

def _held(*spans):
    """A script holding the given buttons over [start, end) spans, and a varying twist."""
    def script(t):
        buttons = np.zeros(NUM_BUTTONS)
        for button, start, end in spans:
            buttons[button] = float(start <= t < end)
        return np.array([0.0, 0.0, 0.6 * np.sin(3 * t), 0.5, np.cos(2 * t), -0.3]), buttons
    return script


def _port(system, name):
    return lambda diagram, root: system.GetOutputPort(name).Eval(system.GetMyContextFromRoot(root))


def _probes(*getters):
    return lambda diagram, root: [get(diagram, root) for get in getters]


def _integrator_case():
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(_held((Button.VIEW, 0.2, 0.3),
                                                    (Button.HOME, 0.6, 0.7)), PERIOD))
    integrator = builder.AddSystem(TwistIntegrator(PERIOD, X_WG_START, max_lead_distance=0.2))
    builder.Connect(source.GetOutputPort("twist"), integrator.GetInputPort("twist"))
    builder.Connect(source.GetOutputPort("buttons"), integrator.GetInputPort("buttons"))
    builder.ExportInput(integrator.GetInputPort("X_WG_measured"), "X_WG_measured")
    diagram = builder.Build()

    def prepare(diagram, root):
        diagram.GetInputPort("X_WG_measured").FixValue(root, X_WG_START)

    probe = _probes(*(_port(integrator, n) for n in ("X_WG_goal", "view", "homing")))
    return diagram, probe, prepare


def _filter_case():
    builder = DiagramBuilder()
    f = builder.AddSystem(SE3LowPassFilter(PERIOD, 0.05, X_WG_START))
    builder.ExportInput(f.GetInputPort("X_in"), "X_in")
    diagram = builder.Build()
    X_in = RigidTransform(RotationMatrix.MakeXRotation(0.5), [0.3, -0.2, 0.1])

    def prepare(diagram, root):
        diagram.get_input_port(0).FixValue(root, X_in)

    return diagram, _port(f, "X_out"), prepare


def _diff_ik_case():
    arm = make_arm_plant()
    context = arm.CreateDefaultContext()
    arm.SetPositions(context, Q_HOME)
    X_start = arm.CalcRelativeTransform(context, arm.world_frame(), arm.GetFrameByName(GRIPPER_FRAME))
    X_goal = RigidTransform(RotationMatrix.MakeZRotation(0.4) @ X_start.rotation(),
                            X_start.translation() + [0.08, -0.1, -0.12])
    builder = DiagramBuilder()
    ik = builder.AddSystem(PostureDiffIK(arm, PERIOD, Q_HOME))
    builder.ExportInput(ik.GetInputPort("X_AE_desired"), "X_AE_desired")
    builder.ExportInput(ik.GetInputPort("q_nominal"), "q_nominal")
    measure_the_command(builder, ik)
    diagram = builder.Build()

    def prepare(diagram, root):
        diagram.GetInputPort("X_AE_desired").FixValue(root, X_goal)
        diagram.GetInputPort("q_nominal").FixValue(root, Q_HOME + 0.05)
        ik.SetPositions(ik.GetMyMutableContextFromRoot(root), Q_HOME)

    return diagram, _port(ik, "joint_positions"), prepare


def _gripper_case():
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(_held((Button.GRIPPER, 0.1, 0.2),
                                                    (Button.GRIPPER, 0.5, 0.55)), PERIOD))
    gripper = builder.AddSystem(GripperCommand(PERIOD))
    builder.Connect(source.GetOutputPort("buttons"), gripper.GetInputPort("buttons"))
    probe = _probes(_port(gripper, "finger_desired_state"), _port(gripper, "closed"))
    return builder.Build(), probe, lambda diagram, root: None


def _assist_driver_case():
    from teleop_drake.control.assist_driver import AssistDriver
    from teleop_drake.messages import Suggestion

    R = np.diag([1.0, -1.0, -1.0])
    suggestion = Suggestion(kind="grasp", R_WG=R, p_WG=np.array([0.5, 0.0, 0.02]), standoff=0.1,
                            q=Q_HOME + 0.1)
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(_held((Button.ASSIST, 0.1, 0.4),
                                                    (Button.ASSIST, 0.6, 0.8)), PERIOD))
    driver = builder.AddSystem(AssistDriver(PERIOD, Q_HOME))
    builder.Connect(source.GetOutputPort("buttons"), driver.GetInputPort("buttons"))
    builder.ExportInput(driver.GetInputPort("suggestion"), "suggestion")
    builder.ExportInput(driver.GetInputPort("X_WG"), "X_WG")
    diagram = builder.Build()

    def prepare(diagram, root):
        diagram.GetInputPort("suggestion").FixValue(root, suggestion)
        # At the standoff, so the driver goes on to GOING_IN.
        diagram.GetInputPort("X_WG").FixValue(root, RigidTransform(RotationMatrix(R), [0.5, 0, 0.12]))

    probe = _probes(*(_port(driver, n) for n in ("assist_target", "assist_engaged", "q_nominal")))
    return diagram, probe, prepare


@pytest.mark.parametrize("case", [_integrator_case, _filter_case, _diff_ik_case, _gripper_case,
                                  _assist_driver_case],
                         ids=["TwistIntegrator", "SE3LowPassFilter", "PostureDiffIK",
                              "GripperCommand", "AssistDriver"])
def test_control_state_lives_in_the_context(case):
    from context_checks import assert_state_lives_in_the_context

    assert_state_lives_in_the_context(*_with_times(case()))


def _with_times(case):
    diagram, probe, prepare = case
    return diagram, probe, np.arange(0.05, 1.0, 0.05), prepare


class _CountsOnSelf(LeafSystem):
    """Breaks the rule on purpose: its count is an attribute, shared by all its contexts."""

    def __init__(self):
        super().__init__()
        self._count = 0
        self.DeclareVectorOutputPort("count", 1, lambda c, out: out.SetAtIndex(0, self._count))
        self.DeclarePeriodicPublishEvent(PERIOD, 0.0, self._tick)

    def _tick(self, context):
        self._count += 1


def test_the_context_check_catches_state_kept_on_the_system():
    from context_checks import assert_state_lives_in_the_context

    builder = DiagramBuilder()
    counter = builder.AddSystem(_CountsOnSelf())
    with pytest.raises(AssertionError, match="alternating contexts"):
        assert_state_lives_in_the_context(builder.Build(), _port(counter, "count"), [0.1, 0.2])
