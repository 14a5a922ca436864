"""The scripted pick-and-place plan of `teleop-drake demo pick-place`: hover above a blue block,
hold assist (the robot takes the offered grasp), close, lift, move above another blue block, hold
assist (the robot takes the offered placement), open, leave."""

import numpy as np
from pydrake.math import RigidTransform

from teleop_drake.operators.scripted import Waypoint, waypoint_script
from teleop_drake.operators.scripted_stack import HOVER, R_WG_DOWN, START, top_grasps
from teleop_drake.scenario import Scenario


def graspable_from_above(scenario: Scenario, blocks) -> list[int]:
    """Blue blocks for which pointing straight down from above gives a grasp suggestion now."""
    return list(top_grasps(scenario, blocks, colors=("blue",)))


def pick_place_script(tops, A: int, B: int, R_WD, speed: float):
    """(script, duration): block A onto block B (`tops`: block top centres, world frame), with
    waypoint times long enough for each move at `speed` (m/s) plus settling."""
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
