"""The servo keeps Servo's limits and is never trapped (issue 12): the pure functions against
hand-computed values, the TwistIntegrator's workspace in a small diagram, and the whole teleop
diagram driven into each boundary (a joint limit, full extension, the table) and out again."""

import logging

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from teleop_drake import se3
from teleop_drake.control.diff_ik import (
    AT_LIMIT,
    FALLBACK,
    JOINT_LIMIT_MARGIN,
    SINGULAR,
    SINGULAR_STOP,
    boundary_step,
    bounded_damped_least_squares,
    joint_step_toward,
    joint_velocity_bounds,
    next_episode,
    rest_positions,
    singularity_scale,
)
from teleop_drake.control.stop import StopOnRelease, released
from teleop_drake.control.twist_integrator import (
    MIN_GOAL_HEIGHT,
    P_W_SHOULDER,
    REACH_RADIUS,
    TwistIntegrator,
    clamp_to_workspace,
    stop_goal,
)
from teleop_drake.messages import Button
from teleop_drake.operators.scripted import ScriptedSource, Segment, segment_script

PERIOD = 0.01


# Joint-velocity bounds ----------------------------------------------------------------------------

def test_joint_velocity_bounds_shrink_to_zero_at_the_margin():
    lower, upper, v_max = np.array([-1.0] * 4), np.array([1.0] * 4), np.array([2.0] * 4)
    q_commanded = np.array([0.5, 0.8, 0.8, -0.7])
    q_measured = np.array([0.4, 0.85, 0.95, -0.7])
    v_lower, v_upper = joint_velocity_bounds(q_commanded, q_measured, lower, upper, v_max, 0.01,
                                             margin=0.1, ramp=0.25)
    # Joint 0: 0.4 rad of room up (from the command, 0.9 - 0.5): 2 * 0.4 / 0.25 = 3.2, capped at 2.
    # Joint 1: the measured joint is nearer: 0.9 - 0.85 = 0.05 of room, 2 * 0.05 / 0.25 = 0.4.
    # Joint 2: measured past the margin (the PD overshot): nothing up, all of v_max down.
    # Joint 3: 0.7 - 0.9 + 1 = 0.2 of room down: 2 * 0.2 / 0.25 = 1.6.
    np.testing.assert_allclose(v_upper, [2.0, 0.4, 0.0, 2.0])
    np.testing.assert_allclose(v_lower, [-2.0, -2.0, -2.0, -1.6])


def test_joint_velocity_bounds_never_step_past_the_margin():
    # 0.5 mm of room with a short ramp: the ramp allows 2 * 0.0005 / 0.001 = 1 rad/s, which would
    # cross the margin in one 10 ms step; the step cap allows 0.0005 / 0.01 = 0.05 rad/s.
    v_lower, v_upper = joint_velocity_bounds([0.8995], [0.8995], [-1.0], [1.0], np.array([2.0]), 0.01,
                                             margin=0.1, ramp=0.001)
    np.testing.assert_allclose(v_upper, [0.05])
    np.testing.assert_allclose(v_lower, [-2.0])


# Singularity scaling ------------------------------------------------------------------------------

@pytest.mark.parametrize("sigma, sigma_ahead, expected", [
    (0.10, 0.09, 1.0),       # above the slow threshold (0.08): not scaled
    (0.06, 0.059, 0.5),      # halfway between stop (0.04) and slow: (0.06 - 0.04) / 0.04
    (0.041, 0.039, 0.025),   # nearly at the stop: 0.001 / 0.04
    (0.07, 0.0, 0.03 / 0.07),  # a big step: capped so sigma stays above the stop, 0.03 / 0.07
    (0.03, 0.02, 0.0),       # below the stop, going further: nothing
    (0.03, 0.031, 1.0),      # below the stop, going away: all of it
    (0.06, 0.06, 1.0),       # along the singularity: not scaled
])
def test_singularity_scale_against_hand_computed_values(sigma, sigma_ahead, expected):
    assert singularity_scale(sigma, sigma_ahead, slow=0.08, stop=0.04) == pytest.approx(expected)


# The damped least-squares fallback -------------------------------------------------------------

def test_damped_least_squares_solves_the_rest_with_the_free_joints():
    J, V = np.array([[1.0, 1.0]]), np.array([1.0])
    big = np.array([10.0, 10.0])
    np.testing.assert_allclose(bounded_damped_least_squares(J, V, -big, big, big, damping=0.0),
                               [0.5, 0.5])
    # Joint 0 may do 0.2 at most: it does that, and joint 1 makes up the remaining 0.8.
    dq = bounded_damped_least_squares(J, V, -big, np.array([0.2, 10.0]), big, damping=0.0)
    np.testing.assert_allclose(dq, [0.2, 0.8])
    # A joint at its margin (bound 0) leaves the whole twist to the other.
    dq = bounded_damped_least_squares(J, V, -big, np.array([0.0, 10.0]), big, damping=0.0)
    np.testing.assert_allclose(dq, [0.0, 1.0])


def test_damped_least_squares_scales_to_the_speed_limit_and_damps():
    J, V = np.array([[1.0, 1.0]]), np.array([1.0])
    big = np.array([10.0, 10.0])
    # [0.5, 0.5] is twice v_max = 0.25: scaled, direction kept.
    np.testing.assert_allclose(bounded_damped_least_squares(J, V, -big, big, np.array([0.25, 0.25]),
                                                            damping=0.0), [0.25, 0.25])
    # 1 / (1 + damping^2) of the undamped solution, with J = [1] and damping 1.
    np.testing.assert_allclose(bounded_damped_least_squares(np.array([[1.0]]), V, -big[:1], big[:1],
                                                            big[:1], damping=1.0), [0.5])


def test_the_boundary_step_is_the_least_squares_motion_that_keeps_sigma_from_falling():
    J, V, big = np.eye(2), np.array([1.0, 1.0]), np.array([10.0, 10.0])
    # Unconstrained when it already climbs fast enough: the plain damped solution.
    np.testing.assert_allclose(boundary_step(J, V, [0.0, 1.0], 0.5, big, damping=0.0), [1.0, 1.0])
    # Else on the constraint g . dq = needed, and there the nearest point to V: with g = (0, 1)
    # and needed 2, the first joint keeps its 1, the second is raised to 2.
    np.testing.assert_allclose(boundary_step(J, V, [0.0, 1.0], 2.0, big, damping=0.0), [1.0, 2.0])
    # A command straight into the singularity (g = (1, 1), V along -g) slides to none, not back.
    np.testing.assert_allclose(boundary_step(J, -V, [1.0, 1.0], 0.0, big, damping=0.0), [0.0, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(boundary_step(J, V * 4, [0.0, 1.0], 0.0, np.array([1.0, 1.0]),
                                             damping=0.0), [1.0, 1.0])  # scaled to v_max


def test_a_goal_across_the_wrist_singularity_is_reached_along_its_boundary(arm):
    """A synthetic trial's arm, frozen for minutes at sigma_min = SINGULAR_STOP when the step
    toward its goal was scaled to none (q5 near pi/2, q6 near pi, the gripper 0.31 m from the base
    at the table, the goal tilted 0.35 rad away): sliding along the boundary it gets there."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.systems.primitives import ConstantVectorSource

    from teleop_drake.control.diff_ik import PostureDiffIK

    plant, context, frame = arm
    q_stuck = np.array([0.2125, 0.3447, 0.0187, -2.728, 1.6111, 3.1134, 0.0874])
    wxyz = np.array([0.0751, 0.9763, -0.2018, 0.0192])
    X_goal = RigidTransform(Quaternion(wxyz / np.linalg.norm(wxyz)), [0.3137, -0.0466, 0.0446])
    assert sigma_min(arm, q_stuck) == pytest.approx(SINGULAR_STOP, abs=1e-3)
    builder = DiagramBuilder()
    ik = builder.AddSystem(PostureDiffIK(plant, PERIOD, q_stuck))
    builder.Connect(builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_goal))).get_output_port(),
                    ik.GetInputPort("X_AE_desired"))
    builder.Connect(builder.AddSystem(ConstantVectorSource(q_stuck)).get_output_port(),
                    ik.GetInputPort("q_nominal"))
    builder.Connect(ik.GetOutputPort("joint_positions"), ik.GetInputPort("q_measured"))
    simulator = Simulator(builder.Build())
    ik_context = ik.GetMyMutableContextFromRoot(simulator.get_context())
    ik.SetPositions(ik_context, q_stuck)
    plant.SetPositions(context, q_stuck)
    start = plant.CalcRelativeTransform(context, plant.world_frame(), frame)
    assert se3.angle_between(start.rotation(), X_goal.rotation()) > 0.3
    sigmas = []
    for t in np.arange(0.05, 1.501, 0.05):
        simulator.AdvanceTo(t)
        sigmas.append(sigma_min(arm, ik.GetOutputPort("joint_positions").Eval(ik_context)))
    X = plant.CalcRelativeTransform(context, plant.world_frame(), frame)  # sigma_min set the positions
    assert np.linalg.norm(X.translation() - X_goal.translation()) < 1e-3
    assert se3.angle_between(X.rotation(), X_goal.rotation()) < 0.01
    assert min(sigmas) > SINGULAR_STOP - 0.002


# The IK alone: the measured joints count --------------------------------------------------------

Q_HOME = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785])


def ik_alone(arm, q_goal, q_measured, duration=1.0):
    """PostureDiffIK in a small diagram, servoing to the gripper pose at `q_goal` from Q_HOME, with
    the measured joints held at `q_measured`; returns the commanded joint 7 over time."""
    from pydrake.systems.primitives import ConstantVectorSource

    from teleop_drake.control.diff_ik import PostureDiffIK

    plant, context, frame = arm
    plant.SetPositions(context, q_goal)
    X_goal = plant.CalcRelativeTransform(context, plant.world_frame(), frame)
    builder = DiagramBuilder()
    ik = builder.AddSystem(PostureDiffIK(plant, PERIOD, Q_HOME))
    for port, value in (("X_AE_desired", ConstantValueSource(AbstractValue.Make(X_goal))),
                        ("q_nominal", ConstantVectorSource(Q_HOME)),
                        ("q_measured", ConstantVectorSource(q_measured))):
        builder.Connect(builder.AddSystem(value).get_output_port(), ik.GetInputPort(port))
    simulator = Simulator(builder.Build())
    ik_context = ik.GetMyContextFromRoot(simulator.get_context())
    q7 = []
    for t in np.arange(PERIOD, duration + 1e-9, PERIOD):
        simulator.AdvanceTo(t)
        q7.append(ik.GetOutputPort("joint_positions").Eval(ik_context)[6])
    return np.array(q7)


def test_a_measured_joint_past_its_margin_stops_the_command_toward_it_but_not_away(arm):
    # The command's joint 7 is far from its limit (0.785 of 2.897 rad), but the measured one is
    # 0.05 rad from it (a PD overshoot, say): the command may not go nearer, and may go back.
    upper = arm[0].GetPositionUpperLimits()[6]
    q_measured = Q_HOME.copy()
    q_measured[6] = upper - 0.05
    e7 = np.eye(7)[6]
    toward = ik_alone(arm, Q_HOME + 0.5 * e7, q_measured)
    assert np.all(toward <= Q_HOME[6] + 1e-9)
    away = ik_alone(arm, Q_HOME - 0.5 * e7, q_measured)
    assert away[-1] < Q_HOME[6] - 0.4


# The rate-limited status report ----------------------------------------------------------------

def report(flagged_at, until=5.0):
    """The messages of `next_episode` over t = 0, 0.01, ... < until, flagged at the given steps."""
    episode = [0.0, 0.0, 0.0, -np.inf, 0.0, 0.0]
    messages = []
    for k in range(int(round(until / PERIOD))):
        t = k * PERIOD
        episode, message = next_episode(episode, t, flagged_at(t))
        if message is not None:
            messages.append((round(t, 2), message))
    return messages


def test_one_episode_logs_its_start_and_its_end_with_the_duration():
    messages = report(lambda t: SINGULAR if t < 0.5 - 1e-9 else 0)
    assert [t for t, _ in messages] == [0.0, 1.49]  # 1 s after the last flagged step, 0.49
    assert "from t=0.00 s" in messages[0][1] and "singularity" in messages[0][1]
    assert "after 0.49 s held back" in messages[1][1]


def test_a_status_that_flickers_at_a_boundary_makes_one_episode_and_few_lines():
    # Stuck on every other step for 3 s (as the old IK flipped between two statuses), with a
    # joint at its margin on some: one episode, two lines, the kinds merged.
    messages = report(lambda t: (FALLBACK | (AT_LIMIT if t > 2 else 0)) if round(t / PERIOD) % 2 == 0
                      and t < 3 else 0)
    assert len(messages) == 2
    assert "least squares" in messages[1][1] and "limit margin" in messages[1][1]


def test_no_two_lines_within_a_second():
    # Episodes of 0.3 s, 1.1 s apart: the start of each comes 1.1 s after the last end, but its
    # end is logged only after a quiet second, so the next start is logged late, with its time.
    messages = report(lambda t: SINGULAR if (t % 1.5) < 0.3 else 0, until=12.0)
    times = [t for t, _ in messages]
    assert len(times) >= 4 and all(b - a >= 1.0 - 1e-9 for a, b in zip(times, times[1:]))


# The goal's workspace --------------------------------------------------------------------------

def test_clamp_to_workspace_against_hand_computed_values():
    inside = np.array([0.5, 0.0, 0.3])
    np.testing.assert_allclose(clamp_to_workspace([0.5, 0.0, -0.1], inside), [0.5, 0.0, MIN_GOAL_HEIGHT])
    far = P_W_SHOULDER + [2.0, 0.0, 0.0]
    np.testing.assert_allclose(clamp_to_workspace(far, inside), P_W_SHOULDER + [REACH_RADIUS, 0, 0])
    # Already outside (set there): it may stay as far out, and any step back in is taken.
    outside = P_W_SHOULDER + [1.2, 0.0, 0.0]
    np.testing.assert_allclose(clamp_to_workspace(outside + [0.1, 0, 0], outside), outside)
    np.testing.assert_allclose(clamp_to_workspace(outside - [0.1, 0, 0], outside), outside - [0.1, 0, 0])
    low = np.array([0.5, 0.0, -0.05])
    np.testing.assert_allclose(clamp_to_workspace(low + [0, 0, 0.01], low), low + [0, 0, 0.01])
    np.testing.assert_allclose(clamp_to_workspace(low - [0, 0, 0.01], low), low)


def test_the_goal_stops_at_the_reach_sphere_and_comes_back_in():
    X_start = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.45, 0.0, 0.35])
    # Device forward (+y) is world +x in the workspace view: 3 s out at 0.5 m/s, then 1 s back.
    script = segment_script([Segment(0.0, 3.0, twist=(0, 0, 0, 0, 1, 0)),
                             Segment(3.0, 4.0, twist=(0, 0, 0, 0, -1, 0))])
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(script, PERIOD))
    integrator = builder.AddSystem(TwistIntegrator(PERIOD, X_start, max_linear_speed=0.5,
                                                   max_lead_distance=10.0))
    measured = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_start)))
    builder.Connect(source.GetOutputPort("twist"), integrator.GetInputPort("twist"))
    builder.Connect(source.GetOutputPort("buttons"), integrator.GetInputPort("buttons"))
    builder.Connect(measured.get_output_port(), integrator.GetInputPort("X_WG_measured"))
    simulator = Simulator(builder.Build())
    context = integrator.GetMyContextFromRoot(simulator.get_context())

    def distance():
        p = integrator.GetOutputPort("X_WG_goal").Eval(context).translation()
        return float(np.linalg.norm(p - P_W_SHOULDER))

    simulator.AdvanceTo(3.0)
    assert distance() == pytest.approx(REACH_RADIUS)
    simulator.AdvanceTo(4.0)  # 1 s back at 0.5 m/s: all of it taken, none lost at the sphere
    assert distance() == pytest.approx(REACH_RADIUS - 0.5, abs=0.02)


# The whole diagram, driven into each boundary and out again ------------------------------------

def drive(scenario, segments, times):
    """Runs the teleop diagram on an empty table with the scripted `segments`; at each of `times`
    returns (t, the plant's arm joints, the gripper pose X_WG, the goal position)."""
    from teleop_drake.diagram import build_teleop

    teleop = build_teleop(scenario, [], lambda s, m: ScriptedSource(segment_script(segments),
                                                                     s.control.period))
    simulator = teleop.create_simulator()
    root = simulator.get_context()
    plant_context = teleop.plant.GetMyContextFromRoot(root)
    goal_context = teleop.integrator.GetMyContextFromRoot(root)
    samples = []
    for t in times:
        simulator.AdvanceTo(t)
        q = teleop.plant.GetPositions(plant_context, teleop.scene.panda)[:7].copy()
        X_goal = teleop.integrator.GetOutputPort("X_WG_goal").Eval(goal_context)
        samples.append((t, q, teleop.X_WG(root), X_goal.translation().copy()))
    return samples


def at(samples, t):
    return next(s for s in samples if abs(s[0] - t) < 1e-9)


@pytest.fixture(scope="module")
def arm():
    from teleop_drake.robot.model import GRIPPER_FRAME
    from teleop_drake.robot.panda import make_arm_plant

    plant = make_arm_plant()
    return plant, plant.CreateDefaultContext(), plant.GetFrameByName(GRIPPER_FRAME)


def sigma_min(arm, q) -> float:
    plant, context, frame = arm
    plant.SetPositions(context, q)
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3),
                                          plant.world_frame(), plant.world_frame())
    return float(np.linalg.svd(J, compute_uv=False)[-1])


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.parametrize("joint, twist", [
    (3, (0, 0, 0, 0, -1, -1)),  # joint 4 (the elbow), by back and down
    (6, (0, 0, -1, 0, 0, 0)),   # joint 7, by yaw
    (1, (1, 0, 0, 0, 0, 0)),    # joint 2, by roll
], ids=["joint4-back-down", "joint7-yaw", "joint2-roll"])
def test_driving_into_a_joint_limit_keeps_every_joint_inside_and_drives_out(scenario, arm, joint,
                                                                            twist):
    """Into the limit for 4 s, the opposite command for 1.5 s, then Home."""
    # Measured on main before the margin: joint 4 came within 0.031 rad, joint 7 0.030, joint 2
    # 0.021 of their limits with these motions.
    from teleop_drake.diagram import workspace_view_rotation

    twist = np.array(twist, float)
    samples = drive(scenario, [Segment(0.0, 4.0, twist=tuple(twist)),
                               Segment(4.0, 5.5, twist=tuple(-twist)),
                               Segment(5.5, 5.6, buttons=(Button.HOME,))],
                    np.round(np.arange(0.05, 9.501, 0.05), 2))
    lower, upper = arm[0].GetPositionLowerLimits(), arm[0].GetPositionUpperLimits()
    room = np.array([np.minimum(q - lower, upper - q) for _, q, _, _ in samples])
    assert room.min() >= 0.09, np.round(room.min(axis=0), 4)  # on the plant, PD overshoot and all
    pushed = room[[s[0] <= 4.0 for s in samples], joint].min()
    assert pushed < JOINT_LIMIT_MARGIN + 0.02  # this motion does drive that joint to its margin
    # And out again: the opposite command moves the gripper the opposite way, at once.
    X_in, X_out = at(samples, 4.0)[2], at(samples, 5.5)[2]
    R_WD = workspace_view_rotation(scenario).matrix()
    if np.any(twist[3:]):
        moved = (X_out.translation() - X_in.translation()) @ (R_WD @ -twist[3:])
        assert moved > 0.05 * np.linalg.norm(twist[3:])
    else:
        turned = se3.rotation_log(X_out.rotation() @ X_in.rotation().inverse())
        assert turned @ (R_WD @ -twist[:3]) > 0.3
    # And Home takes it all the way back.
    assert se3.pose_distance(at(samples, 9.5)[2], at(samples, 0.05)[2]) < 0.005


@pytest.mark.slow
@pytest.mark.integration
def test_full_extension_stops_short_of_the_singularity_and_down_back_home_drive_out(scenario, arm):
    from teleop_drake.diagram import workspace_view_rotation

    forward_up = (0, 0, 0, 0, 1, 1)  # device forward and up, at full speed
    segments = [Segment(0.0, 3.0, twist=forward_up), Segment(3.0, 4.5, twist=(0, 0, 0, 0, 0, -1)),
                Segment(4.5, 7.0, twist=forward_up), Segment(7.0, 8.5, twist=(0, 0, 0, 0, -1, 0)),
                Segment(8.5, 11.0, twist=forward_up), Segment(11.0, 11.1, buttons=(Button.HOME,))]
    samples = drive(scenario, segments, np.round(np.arange(0.05, 13.001, 0.05), 2))
    sigmas = [sigma_min(arm, q) for _, q, _, _ in samples]
    # On main the arm ran on into the singularity (sigma_min 0.0000); here it stops short of it.
    assert min(sigmas) > SINGULAR_STOP - 0.002, min(sigmas)
    p = {t: at(samples, t)[2].translation() for t in (2.5, 3.0, 4.5, 7.0, 8.5, 11.0, 13.0)}
    # Held off the singularity, it does not stop dead: what the boundary allows of the command
    # goes on, along the command (scaling the whole step to none there froze synthetic trials).
    R_WD = workspace_view_rotation(scenario).matrix()
    commanded = R_WD @ np.array(forward_up[3:], float)
    assert (p[3.0] - p[2.5]) @ commanded > 0.01
    down = p[4.5] - p[3.0]
    assert down[2] < -0.1 and np.linalg.norm(down[:2]) < 0.05
    back = p[8.5] - p[7.0]
    assert back @ (R_WD @ [0, -1.0, 0]) > 0.1 and abs(back[2]) < 0.05
    X_home = at(samples, 0.05)[2].translation()
    assert np.linalg.norm(p[13.0] - X_home) < np.linalg.norm(p[11.0] - X_home) - 0.2
    for _, _, _, p_goal in samples:
        assert np.linalg.norm(p_goal - P_W_SHOULDER) <= REACH_RADIUS + 1e-9


@pytest.mark.slow
@pytest.mark.integration
def test_the_goal_stays_above_the_table_and_up_drives_off_it(scenario):
    samples = drive(scenario, [Segment(0.0, 3.5, twist=(0, 0, 0, 0, 0, -1)),
                               Segment(3.5, 4.5, twist=(0, 0, 0, 0, 0, 1))],
                    np.round(np.arange(0.05, 4.501, 0.05), 2))
    assert min(p_goal[2] for _, _, _, p_goal in samples) >= MIN_GOAL_HEIGHT - 1e-9
    p_low = at(samples, 3.5)[2].translation()
    assert p_low[2] < MIN_GOAL_HEIGHT + 0.01  # it did get down to the table
    assert at(samples, 4.5)[2].translation()[2] > p_low[2] + 0.1  # and up takes it off at once


@pytest.mark.slow
@pytest.mark.integration
def test_the_status_at_a_boundary_is_a_few_lines_not_one_per_step(scenario, caplog):
    with caplog.at_level(logging.WARNING, logger="teleop_drake.control.diff_ik"):
        drive(scenario, [Segment(0.0, 4.0, twist=(0, 0, 0, 0, 1, 1))], [4.0])
    lines = [r for r in caplog.records if r.name == "teleop_drake.control.diff_ik"]
    assert 1 <= len(lines) <= 2, [r.getMessage() for r in lines]
    assert "singularity" in lines[0].getMessage()


# Stop on release ---------------------------------------------------------------------------------

def test_a_release_is_a_twist_falling_to_zero_unless_assistance_drives():
    assert released(np.zeros(6), [0, 0, 0, 0, 0.7, 0])
    assert not released(np.zeros(6), np.zeros(6))  # still
    assert not released([0, 0, 0, 0.7, 0, 0], [0, 0, 0, 0, 0.7, 0])  # one key for another
    assert not released(np.zeros(6), [0, 0, 0, 0, 0.7, 0], engaged=True)


def test_the_stop_is_seen_by_the_updates_of_the_release_tick_alone():
    from pydrake.systems.primitives import ZeroOrderHold

    script = segment_script([Segment(0.1, 0.2, twist=(0, 0, 0, 0, 1, 0))])
    builder = DiagramBuilder()
    source = builder.AddSystem(ScriptedSource(script, PERIOD))
    stop = builder.AddSystem(StopOnRelease(PERIOD))
    hold = builder.AddSystem(ZeroOrderHold(PERIOD, 1))  # samples the stop as the updates see it
    builder.Connect(source.GetOutputPort("twist"), stop.GetInputPort("twist"))
    builder.Connect(stop.GetOutputPort("stop"), hold.get_input_port())
    simulator = Simulator(builder.Build())
    root = simulator.get_context()
    seen = []
    for k in range(30):
        simulator.AdvanceTo(k * PERIOD + PERIOD / 2)
        seen.append(hold.get_output_port().Eval(hold.GetMyContextFromRoot(root))[0])
        assert stop.GetOutputPort("stop").Eval(stop.GetMyContextFromRoot(root))[0] == 0.0
    assert [k for k, value in enumerate(seen) if value > 0.5] == [20]  # the first tick at zero


def test_the_rest_positions_are_where_damping_alone_stops_the_arm():
    M = np.diag([2.0, 0.5]) + np.array([[0.0, 0.3], [0.3, 0.0]])
    q, v, d = np.array([0.1, -0.2]), np.array([0.4, -1.0]), np.array([150.0, 40.0])
    # M dv/dt = -D v from v to 0 travels D^-1 M v.
    np.testing.assert_allclose(rest_positions(q, v, M, d), q + (M @ v) / d)
    np.testing.assert_allclose(rest_positions(q, np.zeros(2), M, d), q)


def test_on_release_the_goal_comes_to_the_rest_pose_and_a_tap_still_moves():
    R = RotationMatrix(np.diag([1.0, -1.0, -1.0]))
    X_press = RigidTransform(R, [0.45, 0.0, 0.35])
    tick = (0.0015, 0.008)
    # Held: the goal led the arm by 8 mm; the rest pose, 10 cm on, is where it stops.
    X_rest, X_goal = (RigidTransform(R, [0.45, y, 0.35]) for y in (0.100, 0.108))
    assert stop_goal(X_goal, X_rest, X_press, tick).IsExactlyEqualTo(X_rest)
    # A tap: the arm had not got going; the goal keeps a tick's worth of the press.
    X_rest, X_goal = (RigidTransform(R, [0.45, y, 0.35]) for y in (0.0002, 0.002))
    X = stop_goal(X_goal, X_rest, X_press, tick)
    np.testing.assert_allclose(X.translation(), [0.45, 0.0015, 0.35], atol=1e-12)


def drive_and_release(scenario, stops_on_release: bool, axis: int = 4):
    """A key's twist (0.7 on `axis`) from 0.5 s to 1.5 s, then released, in the teleop diagram;
    returns (the gripper speeds after the release [(t, m/s)] every tick, the travel after it, m)."""
    from teleop_drake.diagram import build_teleop

    class Keys(ScriptedSource):
        pass

    Keys.stops_on_release = stops_on_release
    twist = [0.0] * 6
    twist[axis] = 0.7
    script = segment_script([Segment(0.5, 1.5, twist=tuple(twist))])
    teleop = build_teleop(scenario, [], lambda s, m: Keys(script, s.control.period))
    simulator = teleop.create_simulator()
    root = simulator.get_context()
    rows = []
    for k in range(140, 221):
        simulator.AdvanceTo(k * PERIOD)
        rows.append((k * PERIOD, teleop.X_WG(root).translation().copy()))
    speeds = [(t1, float(np.linalg.norm(p1 - p0)) / PERIOD)
              for (_, p0), (t1, p1) in zip(rows, rows[1:]) if t1 > 1.5 + 1e-9]
    travel = float(np.linalg.norm(rows[-1][1] - next(p for t, p in rows if abs(t - 1.5) < 1e-9)))
    return speeds, travel


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.parametrize("axis", [3, 4, 5], ids=["x", "y", "z"])
def test_a_released_key_stops_the_gripper_within_a_tenth_of_a_second(scenario, axis):
    """Issue 12: below 5 mm/s within 0.1 s of the release (0.06 s measured), 1 to 2 mm on;
    without the stop the goal's lead and the filter's lag carried it 0.18 s and 7 mm."""
    speeds, travel = drive_and_release(scenario, True, axis)
    moving = [t for t, v in speeds if v >= 0.005]
    assert moving and max(moving) + PERIOD - 1.5 < 0.1 - 1e-9, speeds
    assert travel < 0.003, f"{1000 * travel:.1f} mm after the release"


@pytest.mark.slow
@pytest.mark.integration
def test_a_source_that_passes_through_zero_is_not_stopped(scenario):
    """The synthetic and scripted operators: the goal's lead is followed out, as before."""
    speeds, travel = drive_and_release(scenario, False)
    assert travel > 0.006
    assert max(t for t, v in speeds if v >= 0.005) - 1.5 > 0.1


# Home, in joint space -----------------------------------------------------------------------------

def test_a_joint_space_step_is_straight_paced_by_the_slowest_joint_and_bounded():
    q, target = np.zeros(3), np.array([1.0, -0.5, 0.0])
    v_max, wide = np.array([2.0, 0.5, 1.0]), np.full(3, 10.0)
    dq = joint_step_toward(q, target, -wide, wide, v_max, 0.01)
    assert dq == pytest.approx([1.0, -0.5, 0.0])  # joint 2 at its 0.5 rad/s sets the pace
    assert np.allclose(np.cross(dq, target - q), 0.0)
    assert joint_step_toward(q, [0.001, 0.0, 0.0], -wide, wide, v_max, 0.01) == pytest.approx(
        [0.1, 0.0, 0.0])  # near enough: there in one step
    assert joint_step_toward(q, target, np.full(3, -0.2), wide, v_max, 0.01)[1] == pytest.approx(-0.2)


# A synthetic trial's arm, wound against the limits of joints 4 to 7 with the gripper tilted 16
# degrees and 0.27 m up: the Cartesian servo could not point it down, and the operator tried for
# 5 minutes.
Q_WOUND = np.array([-2.3, 0.33, 2.74, -2.97, 2.8, 3.65, -2.07])


def _from_wound(scenario, home_at, until=8.0):
    """The teleop diagram on an empty table with the arm at Q_WOUND and Home pressed at `home_at`
    (None: never); the arm joints at `until`."""
    from teleop_drake.diagram import build_teleop

    segments = [] if home_at is None else [Segment(home_at, home_at + 0.1, buttons=(Button.HOME,))]
    teleop = build_teleop(scenario, [], lambda s, m: ScriptedSource(segment_script(segments),
                                                                     s.control.period))
    simulator = Simulator(teleop.diagram)
    root = simulator.get_mutable_context()
    teleop.station.set_arm_positions(root, Q_WOUND)
    X_WG = teleop.X_WG(root)
    teleop.integrator.set_goal(teleop.integrator.GetMyMutableContextFromRoot(root), X_WG)
    teleop.pose_filter.set_pose(teleop.pose_filter.GetMyMutableContextFromRoot(root), X_WG)
    teleop.diff_ik.SetPositions(teleop.diff_ik.GetMyMutableContextFromRoot(root), Q_WOUND)
    simulator.Initialize()
    simulator.AdvanceTo(until)
    return teleop.plant.GetPositions(teleop.plant.GetMyContextFromRoot(root), teleop.scene.panda)[:7]


@pytest.mark.slow
def test_home_unwinds_a_wrist_wound_against_its_limits(scenario):
    q = _from_wound(scenario, home_at=0.1)
    assert np.abs(q - np.asarray(scenario.robot.q0)).max() < 0.05  # joints 1 and 3 settle last
    # Without Home the arm stays where it was (held there for 2 s, SAP itself gives up on it).
    untouched = _from_wound(scenario, home_at=None, until=1.5)
    assert np.abs(untouched - Q_WOUND).max() < 0.05
