"""Headless demos driven by a scripted operator through the same input port a person uses.

pick-place: hover above a blue block, hold assist (the robot takes the offered grasp), close, lift,
move above another blue block, hold assist (the robot takes the offered placement), open, leave.
It succeeds when the first block ends resting on the second.
"""

from dataclasses import dataclass

import numpy as np

from teleop_drake.diagram import build_teleop, make_blocks, workspace_view_rotation
from teleop_drake.errors import UsageError
from teleop_drake.operators.demo_plan import graspable_from_above, pick_place_script
from teleop_drake.operators.scripted import ScriptedSource
from teleop_drake.operators.scripted_stack import block_tops
from teleop_drake.scenario import Scenario


@dataclass
class PickPlaceResult:
    placed_ok: bool
    picked: str
    onto: str
    reachable_checked: int
    offset: np.ndarray  # final position of the placed block relative to the top of the other


def run_pick_place(scenario: Scenario, config: str, seed: int | None = None) -> PickPlaceResult:
    """Runs the pick-and-place plan (`operators.demo_plan`) headless under explicit pointing, on a
    copy of `scenario` (the caller's is left as it is). Raises UsageError when the configuration
    has fewer than two blue blocks graspable from above."""
    scenario = scenario.with_assist(condition="exp")
    blocks = make_blocks(scenario, config, seed)
    candidates = graspable_from_above(scenario, blocks)
    if len(candidates) < 2:
        raise UsageError(f"configuration {config}: fewer than two blue blocks can be grasped "
                         "from above; the scripted demo needs two: pick another configuration.")
    A, B = candidates[0], candidates[1]
    tops = block_tops(blocks)
    script, duration = pick_place_script(tops, A, B, workspace_view_rotation(scenario),
                                         speed=0.8 * scenario.control.max_linear_speed)
    teleop = build_teleop(scenario, blocks,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True))
    simulator = teleop.create_simulator()
    teleop.advance_to(simulator, duration)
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
