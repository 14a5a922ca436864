"""`--input scripted:stack`: an open-loop-planned, closed-loop-servoed script that stacks the task
blocks it can grasp from above into towers, under any condition.

It is a test fixture for the study's plumbing (logs, events, metrics, replay), not a model of a
person (that is the synthetic operator's job): it plans once from the settled clutter. In `exp`
and `imp` it hovers above a block and holds assist, so the assistance takes it in; in `con` it
drives to a collision-free top grasp found by the grasp planner at the start, since nobody helps.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.assist.collision import make_collision_filter
from teleop_drake.assist.collision.types import scene_boxes
from teleop_drake.assist.grasp import GraspPlanner
from teleop_drake.operators.scripted import Waypoint, waypoint_script
from teleop_drake.operators.synthetic import block_top
from teleop_drake.scenario import Scenario
from teleop_drake.se3 import workspace_device_rotation

HOVER = 0.25  # m above a block's top while pointing at it
R_WG_DOWN = RotationMatrix.MakeZRotation(0.3) @ RotationMatrix(np.diag([1.0, -1.0, -1.0]))
START = np.array([0.44, 0.0, 0.38])  # near the gripper's start position


def block_tops(blocks) -> np.ndarray:
    """The centre of each block's top face (world z up), at the blocks' start poses."""
    return np.array([block_top(b.X_WB.translation(), b.X_WB.rotation().matrix(), b.size)
                     for b in blocks])


def top_grasps(scenario: Scenario, blocks, colors=("blue", "pink")) -> dict[int, RigidTransform]:
    """Task blocks that pointing straight down from above gets a grasp of, with that grasp."""
    scene = scene_boxes(blocks, scenario.table.size, scenario.table.center_xy)
    planner = GraspPlanner(make_collision_filter(scenario.assist.device), scenario.assist.grasp)
    tops = block_tops(blocks)
    grasps = {}
    for k, b in enumerate(blocks):
        if b.color in colors:
            s = planner.suggest(R_WG_DOWN.matrix(), tops[k] + [0, 0, HOVER], scene)
            if s.target_id == k:
                grasps[k] = RigidTransform(RotationMatrix(s.R_WG), s.p_WG)
    return grasps


class _Plan:
    """Waypoints appended in time order; `speed` sets how long each move is given."""

    def __init__(self, speed: float):
        self.speed = speed
        self.t = 0.0
        self.p = START.copy()
        self.waypoints: list[Waypoint] = []

    def move(self, X_WG: RigidTransform, closed: bool, settle: float = 1.5):
        self.waypoints.append(Waypoint(self.t, X_WG, closed=closed))
        self.t += float(np.linalg.norm(X_WG.translation() - self.p)) / self.speed + settle
        self.p = X_WG.translation()

    def hold(self, seconds: float, closed: bool, assist: bool = False):
        self.waypoints.append(Waypoint(self.t, None, closed=closed, assist=assist))
        self.t += seconds


def _lifted(X: RigidTransform, dz: float) -> RigidTransform:
    return RigidTransform(X.rotation(), X.translation() + [0, 0, dz])


def stack_script(scenario: Scenario, blocks, condition: str, colors=("blue", "pink")):
    """(script, duration): for each colour, the first graspable block is the base and the others
    that can be grasped from above go on top of it in turn."""
    grasps = top_grasps(scenario, blocks, colors)
    tops = block_tops(blocks)
    plan = _Plan(speed=0.8 * scenario.control.max_linear_speed)
    assisted = condition in ("exp", "imp")
    for color in colors:
        mine = [k for k in grasps if blocks[k].color == color]
        if len(mine) < 2:
            continue
        base, movers = mine[0], mine[1:]
        top_z = tops[base][2]
        for k in movers:
            above_k = RigidTransform(R_WG_DOWN, tops[k] + [0.004, -0.003, HOVER])
            plan.move(above_k, closed=False)
            if assisted:
                plan.hold(5.0, closed=False, assist=True)
            else:
                plan.move(_lifted(grasps[k], 0.10), closed=False)
                plan.move(grasps[k], closed=False, settle=1.0)
            plan.hold(1.0, closed=True)
            plan.move(RigidTransform(R_WG_DOWN, tops[k] + [0, 0, HOVER]), closed=True)
            above_tower = np.r_[tops[base][:2] + [0.004, 0.003], top_z + HOVER]
            plan.move(RigidTransform(R_WG_DOWN, above_tower), closed=True)
            if assisted:
                plan.hold(5.0, closed=True, assist=True)
            else:  # the grasp pose carried over the tower, the block's bottom on its top
                lift = top_z - (tops[k][2] - blocks[k].size.min()) + 0.003
                X_place = RigidTransform(grasps[k].rotation(), grasps[k].translation()
                                         + np.r_[tops[base][:2] - tops[k][:2], lift])
                plan.move(_lifted(X_place, 0.10), closed=True)
                plan.move(X_place, closed=True, settle=1.0)
            plan.hold(1.0, closed=False)
            plan.move(RigidTransform(R_WG_DOWN, above_tower), closed=False)
            top_z += blocks[k].size.min()
    plan.hold(2.0, closed=False)
    m = scenario.meshcat
    R_WD = workspace_device_rotation(m.workspace_camera_position, m.workspace_camera_target)
    return waypoint_script(plan.waypoints, R_WD), plan.t
