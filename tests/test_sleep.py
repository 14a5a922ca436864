"""Sleeping blocks (teleop_drake/sleep.py): the policy alone, and in the whole diagram, where a
sleeping block wakes before the gripper reaches it and is then pushed as it is without sleep."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.clutter import BlockSpec
from teleop_drake.diagram import build_teleop, workspace_view_rotation
from teleop_drake.operators.scripted import ScriptedSource, Waypoint, waypoint_script
from teleop_drake.sleep import (
    AWAKE,
    DEEP,
    LOCKED,
    SleepParams,
    applied_sleep_states,
    block_distance_bounds,
    decide,
    point_box_distances,
    quaternions_to_rotations,
)

CUBE = np.full(3, 0.032)
PARAMS = SleepParams()


def scene_of(centers, speeds=None):
    """Cubes (axis-aligned) at `centers`, with these speeds (m/s)."""
    centers = np.asarray(centers, dtype=float)
    n = len(centers)
    speeds = np.zeros(n) if speeds is None else np.asarray(speeds, dtype=float)
    return centers, np.repeat(np.eye(3)[None], n, axis=0), np.tile(CUBE / 2, (n, 1)), speeds, np.zeros(n)


def step(previous, rest, blocks, spheres=((10.0, 0.0, 0.0),), sphere_speed=0.0, elapsed=0.02):
    spheres = np.asarray(spheres, dtype=float)
    return decide(PARAMS, previous, rest, elapsed, *blocks, spheres, np.full(len(spheres), 0.01),
                  np.full(len(spheres), sphere_speed))


def test_point_box_distances_and_block_bounds_are_exact_or_below():
    centers, rotations, half, _, _ = scene_of([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    D = point_box_distances(np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 0.116]]),
                            centers, rotations, half)
    np.testing.assert_allclose(D[0], [0.0, 0.034, 0.1])
    bounds = block_distance_bounds(centers, rotations, half, np.linalg.norm(half, axis=1),
                                   np.array([1]))
    true_gap = 0.1 - 0.032
    assert bounds[1, 0] == np.inf and bounds[0, 0] <= true_gap


def test_quaternions_to_rotations_agrees_with_drake():
    q = np.random.default_rng(0).normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    expected = [RotationMatrix(Quaternion(x)).matrix() for x in q]
    np.testing.assert_allclose(quaternions_to_rotations(q), expected, atol=1e-12)


def test_a_resting_block_sleeps_after_the_rest_time_and_deep_when_far_from_everything():
    blocks = scene_of([[0.5, 0.0, 0.016]])
    states, rest = step([AWAKE], [0.0], blocks, elapsed=0.1)
    assert states[0] == AWAKE and rest[0] == pytest.approx(0.1)
    states, rest = step(states, rest, blocks, elapsed=0.2)
    assert states[0] == DEEP  # the only sphere is 10 m away


def test_the_robot_coming_near_wakes_a_sleeper_and_a_moving_block_wakes_its_neighbour():
    blocks = scene_of([[0.5, 0.0, 0.016], [0.6, 0.0, 0.016]])
    rested = [1.0, 1.0]
    # The robot's sphere 6 cm above block 0: block 0 gets its geometry back but sleeps on; 2 cm
    # above: it wakes.
    states, _ = step([DEEP, DEEP], rested, blocks, spheres=[[0.5, 0.0, 0.102]])
    assert list(states) == [LOCKED, DEEP]
    states, _ = step([LOCKED, DEEP], rested, blocks, spheres=[[0.5, 0.0, 0.06]])  # 2 cm
    assert list(states) == [AWAKE, DEEP]
    # A faster robot wakes blocks from farther away.
    states, _ = step([LOCKED, DEEP], rested, blocks, spheres=[[0.5, 0.0, 0.095]], sphere_speed=0.0)
    assert states[0] == LOCKED
    states, _ = step([LOCKED, DEEP], rested, blocks, spheres=[[0.5, 0.0, 0.095]], sphere_speed=1.0)
    assert states[0] == AWAKE
    # Block 0 awake and sliding toward block 1 (6.8 cm away): block 1 gets its geometry back, and
    # wakes once block 0 comes within reach.
    moving = scene_of([[0.5, 0.0, 0.016], [0.6, 0.0, 0.016]], speeds=[0.3, 0.0])
    states, _ = step([AWAKE, DEEP], [0.0, 1.0], moving)
    assert list(states) == [AWAKE, LOCKED]
    near = scene_of([[0.55, 0.0, 0.016], [0.6, 0.0, 0.016]], speeds=[0.3, 0.0])
    states, _ = step([AWAKE, LOCKED], [0.0, 1.0], near)
    assert list(states) == [AWAKE, AWAKE]


def test_hysteresis_keeps_an_awake_block_awake_a_little_farther_than_a_sleeper_wakes():
    blocks = scene_of([[0.5, 0.0, 0.016]])
    sphere = [[0.5, 0.0, 0.032 + 0.01 + PARAMS.wake_distance + PARAMS.speed_headroom
               * PARAMS.lookahead + 0.005]]  # 5 mm beyond reach
    assert step([LOCKED], [1.0], blocks, spheres=sphere)[0][0] == LOCKED
    assert step([AWAKE], [1.0], blocks, spheres=sphere)[0][0] == AWAKE


def push_run(sleep: bool, scenario, neighbour_y: float = 0.35):
    """Drives the closed gripper beside a cube and pushes it 5 cm sideways (+y), toward a second
    cube at y = `neighbour_y`. Returns, every 20 ms: times, G-to-first-cube distances, the cubes'
    states and positions."""
    blocks = [BlockSpec("blue_0", "blue", CUBE, RigidTransform([0.50, 0.0, 0.0165])),
              BlockSpec("grey_0", "grey", CUBE, RigidTransform([0.50, neighbour_y, 0.0165]))]
    down = RotationMatrix(np.diag([1.0, -1.0, -1.0]))
    script = waypoint_script(
        [Waypoint(0.0, RigidTransform(down, [0.50, -0.07, 0.015]), closed=True),
         Waypoint(3.5, RigidTransform(down, [0.50, 0.03, 0.015]), closed=True)],
        workspace_view_rotation(scenario))
    scenario = dataclasses.replace(
        scenario.with_assist(condition="con"),
        physics=dataclasses.replace(scenario.physics, sleep_resting_blocks=sleep))
    teleop = build_teleop(scenario, blocks,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True))
    simulator = teleop.create_simulator()
    plant = teleop.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    times, distances, states, positions = [], [], [], []
    for t in np.arange(0.02, 5.5001, 0.02):
        teleop.advance_to(simulator, t)
        X = [plant.EvalBodyPoseInWorld(context, body) for body in teleop.scene.block_bodies]
        p_WG = teleop.X_WG(simulator.get_context()).translation()
        distances.append(point_box_distances(p_WG[None], X[0].translation()[None],
                                             X[0].rotation().matrix()[None], CUBE[None] / 2)[0, 0])
        times.append(t)
        positions.append([x.translation() for x in X])
        states.append(applied_sleep_states(teleop.scene, simulator.get_context()))
    return np.array(times), np.array(distances), np.array(states), np.array(positions)


@pytest.mark.slow
@pytest.mark.integration
def test_a_sleeping_block_wakes_before_the_gripper_reaches_it_and_is_pushed_as_without_sleep(
        scenario):
    times, distance, states, positions = push_run(True, scenario)
    asleep = states[:, 0] != AWAKE
    assert asleep[(times > 0.5) & (times < 1.5)].all(), "the cube rested but did not sleep"
    start = positions[0, 0]
    np.testing.assert_allclose(positions[asleep, 0], np.tile(start, (asleep.sum(), 1)), atol=2e-4)
    # The cube wakes while the gripper's centre is still well clear of it (the fingers reach
    # about 1.5 cm from the centre), and stays awake while the gripper is near.
    first_awake = np.argmax(~asleep & (times > 0.5))
    assert distance[first_awake] > 0.05
    assert not asleep[distance < 0.05].any()
    assert positions[-1, 0, 1] - start[1] > 0.04, "the gripper did not push the cube"
    _, _, _, positions_off = push_run(False, scenario)
    np.testing.assert_allclose(positions[-1], positions_off[-1], atol=2e-3)
    # The far cube slept without its geometry throughout, and stayed put.
    assert (states[times > 0.5, 1] == DEEP).all()
    np.testing.assert_allclose(positions[-1, 1], positions_off[-1, 1], atol=2e-4)


@pytest.mark.slow
@pytest.mark.integration
def test_a_pushed_block_wakes_the_one_it_is_pushed_into(scenario):
    """The second cube starts 1.3 cm from the first's path: it gets its geometry back and wakes
    before the first reaches it, and both end where they do without sleep."""
    times, _, states, positions = push_run(True, scenario, neighbour_y=0.045)
    assert (states[(times > 0.5) & (times < 1.5), 1] != AWAKE).all()
    assert positions[-1, 1, 1] - positions[0, 1, 1] > 0.01, "the first cube did not push the second"
    touching = np.flatnonzero(positions[:, 1, 1] - positions[0, 1, 1] > 1e-4)[0]
    assert (states[touching - 5:, 1] == AWAKE).all()  # awake 0.1 s before it first moved, and on
    _, _, _, positions_off = push_run(False, scenario, neighbour_y=0.045)
    np.testing.assert_allclose(positions[-1], positions_off[-1], atol=2e-3)
