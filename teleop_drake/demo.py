"""Headless demos driven by a scripted operator through the same input port a person uses.

pick-place: hover above a blue block, hold assist (the robot takes the offered grasp), close, lift,
move above another blue block, hold assist (the robot takes the offered placement), open, leave.
It succeeds when the first block ends resting on the second.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from teleop_drake.diagram import build_teleop, make_blocks, workspace_view_rotation
from teleop_drake.operators.scripted import ScriptedSource, Waypoint, waypoint_script
from teleop_drake.operators.scripted_stack import HOVER, R_WG_DOWN, START, block_tops, top_grasps
from teleop_drake.scenario import Scenario


@dataclass
class PickPlaceResult:
    placed_ok: bool
    picked: str
    onto: str
    reachable_checked: int
    offset: np.ndarray  # final position of the placed block relative to the top of the other


def graspable_from_above(scenario: Scenario, blocks) -> list[int]:
    """Blue blocks for which pointing straight down from above gives a grasp suggestion now."""
    return list(top_grasps(scenario, blocks, colors=("blue",)))


def pick_place_script(tops, A: int, B: int, R_WD, speed: float):
    """Waypoints with times long enough for each move at `speed` (m/s) plus settling."""
    def travel(a, b):
        return float(np.linalg.norm(a - b)) / speed + 1.5

    start = START
    above_A, above_B = tops[A] + [0.004, -0.003, HOVER], tops[B] + [0.004, 0.003, HOVER]
    t_assist_A = travel(start, above_A) + 1.0
    t_close = t_assist_A + 5.0
    t_lift = t_close + 1.0
    t_over_B = t_lift + 2.0
    t_assist_B = t_over_B + travel(above_A, above_B) + 1.0
    t_open = t_assist_B + 5.0
    t_leave = t_open + 1.0
    waypoints = [
        Waypoint(0.0, RigidTransform(R_WG_DOWN, above_A)),
        Waypoint(t_assist_A, None, assist=True),
        Waypoint(t_close, None, closed=True),
        Waypoint(t_lift, RigidTransform(R_WG_DOWN, tops[A] + [0, 0, HOVER]), closed=True),
        Waypoint(t_over_B, RigidTransform(R_WG_DOWN, above_B), closed=True),
        Waypoint(t_assist_B, None, closed=True, assist=True),
        Waypoint(t_open, None, closed=False),
        Waypoint(t_leave, RigidTransform(R_WG_DOWN, tops[B] + [0, 0, HOVER]), closed=False),
    ]
    return waypoint_script(waypoints, R_WD), t_leave + 2.0  # 2 s for the block to settle


def run_pick_place(scenario: Scenario, config: str, seed: int | None = None) -> PickPlaceResult:
    scenario.assist.condition = "exp"
    blocks = make_blocks(scenario, config, seed)
    candidates = graspable_from_above(scenario, blocks)
    if len(candidates) < 2:
        raise RuntimeError(f"configuration {config}: fewer than two blue blocks can be grasped "
                           "from above; the scripted demo needs two.")
    A, B = candidates[0], candidates[1]
    tops = block_tops(blocks)
    script, duration = pick_place_script(tops, A, B, workspace_view_rotation(scenario),
                                         speed=0.8 * scenario.control.max_linear_speed)
    teleop = build_teleop(scenario, blocks,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True))
    simulator = teleop.create_simulator()
    simulator.AdvanceTo(duration)
    plant = teleop.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    p_A = plant.EvalBodyPoseInWorld(context, teleop.scene.block_bodies[A]).translation()
    p_B = plant.EvalBodyPoseInWorld(context, teleop.scene.block_bodies[B]).translation()
    v_A = plant.EvalBodySpatialVelocityInWorld(context, teleop.scene.block_bodies[A])
    half_A = blocks[A].size.min() / 2
    top_B = p_B + [0, 0, blocks[B].size.min() / 2]
    offset = p_A - (top_B + [0, 0, half_A])
    resting = np.linalg.norm(v_A.translational()) < 0.01
    placed = bool(np.linalg.norm(offset[:2]) < 0.01 and abs(offset[2]) < 0.004 and resting)
    checked = teleop.assistance.reachability_checks(
        teleop.assistance.GetMyContextFromRoot(simulator.get_context()))
    return PickPlaceResult(placed, blocks[A].name, blocks[B].name, checked, offset)
