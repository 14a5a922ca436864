"""Do towers of turned blocks stand? Three 32 mm cubes stacked alone on the table (the Panda still,
far away), each turned against the one under it, the middle one shifted; the largest change of
each block's height over the run.

    .venv/bin/python bench/towers.py [--duration 8] [--json out/towers.json]

13 towers: 5 chosen (turns 0 to 45 degrees, shifts 0 to 8 mm) and 8 drawn at random (seed 1,
turns within ±46 degrees, the middle block shifted within ±8 mm). Prints a table and writes JSON
with the machine it ran on. BENCHMARKS.md, "Blocks stacked on blocks", has the figures.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

sys.path.insert(0, str(Path(__file__).parent))
from realtime import machine  # noqa: E402

from teleop_drake.clutter import BlockSpec  # noqa: E402
from teleop_drake.scenario import load_scenario  # noqa: E402
from teleop_drake.station import CORNER_PROTRUSION, add_scene  # noqa: E402

CHOSEN = [((0, 0, 0), (0, 0)), ((0, 0.17, 0.35), (0, 0)), ((0, 0.78, 0), (0, 0)),
          ((0, 0.05, 0.1), (0.005, -0.004)), ((0.3, 0.1, 0.5), (0.008, 0.006))]


def towers(seed: int = 1) -> list:
    rng = np.random.default_rng(seed)
    drawn = [(tuple(np.round(rng.uniform(-0.8, 0.8, 3), 2).tolist()),
              tuple(np.round(rng.uniform(-0.008, 0.008, 2), 4).tolist())) for _ in range(8)]
    return CHOSEN + drawn


def height_changes(scenario, yaws, shift, duration: float) -> np.ndarray:
    """The largest |change of height| (m) of each block from where it was put, over `duration`."""
    size = scenario.clutter.unit
    blocks = [BlockSpec(f"blue_{k}", "blue", np.full(3, size), RigidTransform(
        RotationMatrix.MakeZRotation(yaw),
        [0.5 + shift[0] * (k == 1), 0.2 + shift[1] * (k == 1), size / 2 + k * size + CORNER_PROTRUSION]))
        for k, yaw in enumerate(yaws)]
    builder = DiagramBuilder()
    scene = add_scene(builder, scenario, blocks)
    simulator = Simulator(builder.Build())
    context = scene.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    scene.plant.get_actuation_input_port(scene.panda).FixValue(
        context, np.zeros(scene.plant.num_actuated_dofs(scene.panda)))
    start = np.array([b.X_WB.translation()[2] for b in blocks])
    worst = np.zeros(3)
    for t in np.arange(0.1, duration + 1e-9, 0.1):
        simulator.AdvanceTo(t)
        z = np.array([scene.plant.EvalBodyPoseInWorld(context, b).translation()[2]
                      for b in scene.block_bodies])
        worst = np.maximum(worst, np.abs(z - start))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--json", default="out/towers.json")
    args = parser.parse_args()
    scenario = load_scenario("study")
    rows = []
    print(f"{'turns (rad)':>22} {'shift (mm)':>14} {'largest height change per block (mm)':>40}")
    for yaws, shift in towers():
        change = height_changes(scenario, yaws, shift, args.duration)
        rows.append({"yaws": list(yaws), "shift": list(shift), "height_change_m": change.tolist()})
        turns = " ".join(f"{y:+.2f}" for y in yaws)
        shifted = " ".join(f"{1000 * d:+.1f}" for d in shift)
        print(f"{turns:>22} {shifted:>14} {str(np.round(1000 * change, 2)):>40}")
    worst = max(max(r["height_change_m"]) for r in rows)
    print(f"worst: {1000 * worst:.2f} mm")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(
        {"benchmark": "towers", "duration_s": args.duration, "machine": machine(), "results": rows},
        indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
