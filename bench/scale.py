"""How the assistance and the physics scale with the scene: the grasp update against the number of
boxes, and the real-time rate of the interactive diagram against the number of blocks.

    .venv/bin/python bench/scale.py [--json out/scale.json] [--duration 10] [--repeats 3]
        [--blocks 34,70,106] [--tiles 1,3,10,30] [--sleep off,on]

Stages:
  update  one `GraspPlanner.suggest` (warp on the CPU, the paper's 7125 candidates) pointing at the
          task blocks of clutter configuration 1, its 34 blocks tiled k times over a table grown to
          hold them (34 k + 1 boxes: 35 ... 1021); the median over 30 calls.
  rtf     the teleop diagram headless (the scripted `--input scripted` drive, condition exp on the
          CPU) with 28, 64 and 100 distractors over a 0.48 x 1.0 m region (x 0.30..0.78, y
          -0.5..0.5): simulated seconds per wall second over `--duration` s, after settling, for
          `physics.sleep_resting_blocks` off and on, taken in turn (off, on, off, on, ...) in one
          process so that the machine's load falls on both alike; the median of `--repeats`,
          against wall time and against this process's CPU time.
Writes a JSON list of records, each with its machine (CPU, cores, load average when it ran).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import filter_stage  # noqa: E402  (sets the Warp kernel cache)

from teleop_drake.assist.collision.types import Boxes  # noqa: E402

REGION = ([0.30, -0.5], [0.78, 0.5])  # 0.48 x 1.0 m


def machine() -> dict:
    info = filter_stage.machine(["cpu"])
    info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    return info


def tiled_scene(bench: filter_stage.BenchScene, tiles: int) -> Boxes:
    """The blocks of `bench` (its table last) copied into a grid of `tiles` cells of the clutter
    region's size, cell 0 where the blocks are, on one table under them all."""
    b = bench.boxes
    blocks = b.select(b.ids >= 0)
    table = b.select(b.ids == -1)
    lo, hi = blocks.centers[:, :2].min(axis=0), blocks.centers[:, :2].max(axis=0)
    cell = hi - lo + 0.1
    side = int(np.ceil(np.sqrt(tiles)))
    offsets = [np.array([i % side, i // side]) * cell for i in range(tiles)]
    centers = np.vstack([blocks.centers + [*o, 0.0] for o in offsets])
    extent = cell * side + 0.2
    table_center = np.array([*(lo - 0.1 + extent / 2), table.centers[0, 2]])
    half_table = np.array([*(extent / 2), table.half_extents[0, 2]])
    n = len(centers)
    return Boxes(np.vstack([centers, table_center]),
                 np.concatenate([np.tile(blocks.rotations, (tiles, 1, 1)), np.eye(3)[None]]),
                 np.vstack([np.tile(blocks.half_extents, (tiles, 1)), half_table]),
                 np.concatenate([np.arange(n), [-1]]))


def update_records(tile_counts, info) -> list[dict]:
    from teleop_drake.assist.collision import make_collision_filter
    from teleop_drake.assist.grasp import GraspPlanner

    bench = filter_stage.default_scene()
    poses = [(R, p - 0.2 * R[:, 2]) for R, p in bench.anchors]  # 20 cm back, pointing at each
    records = []
    for tiles in tile_counts:
        scene = tiled_scene(bench, tiles)
        planner = GraspPlanner(make_collision_filter("cpu"))
        planner.suggest(*poses[0], scene)  # warm-up: kernels, buffers
        times, offered = [], 0
        for k in range(30):
            R, p = poses[k % len(poses)]
            t = time.perf_counter()
            offered += planner.suggest(R, p, scene).valid
            times.append(time.perf_counter() - t)
        records.append({"stage": "update", "boxes": len(scene), "candidates": len(planner.pattern),
                        "median_ms": 1e3 * statistics.median(times),
                        "p90_ms": 1e3 * float(np.percentile(times, 90)), "offered": offered / 30,
                        "machine": info})
        print(f"update boxes={len(scene):5d} {records[-1]['median_ms']:.3f} ms", flush=True)
    return records


def scale_scenario(num_blocks: int, sleep: bool):
    from teleop_drake.scenario import load_scenario

    s = load_scenario("default").with_assist(condition="exp", device="cpu")
    clutter = dataclasses.replace(s.clutter, num_distractors=num_blocks - 6,
                                  region_min=REGION[0], region_max=REGION[1])
    return dataclasses.replace(s, clutter=clutter, physics=dataclasses.replace(
        s.physics, sleep_resting_blocks=sleep))


def real_time_rate(scenario, blocks, duration: float) -> tuple[float, float]:
    """Simulated over wall seconds of the headless teleop diagram with the scripted drive, as
    `teleop-drake run --headless --input scripted` times it, and simulated over CPU seconds of
    this process (the simulation runs on one thread, so on an idle machine the two agree; on a
    shared one the CPU figure is the one other jobs disturb less)."""
    from teleop_drake.diagram import build_teleop
    from teleop_drake.operators.scripted import ScriptedSource, demo_script

    teleop = build_teleop(scenario, blocks,
                          lambda s, m: ScriptedSource(demo_script, s.control.period))
    simulator = teleop.create_simulator()
    start, start_cpu = time.perf_counter(), time.process_time()
    teleop.advance_to(simulator, duration)
    return duration / (time.perf_counter() - start), duration / (time.process_time() - start_cpu)


def rtf_records(block_counts, sleeps, duration, repeats, info) -> list[dict]:
    from teleop_drake.diagram import make_blocks
    from teleop_drake.run import load_collision_kernels

    load_collision_kernels(scale_scenario(34, False))
    records = []
    for n in block_counts:
        blocks = make_blocks(scale_scenario(n, False), "1")  # sleep plays no part in settling
        rates = {sleep: [] for sleep in sleeps}
        for _ in range(repeats):
            for sleep in sleeps:
                rates[sleep].append(real_time_rate(scale_scenario(n, sleep), blocks, duration))
        for sleep in sleeps:
            wall, cpu = zip(*rates[sleep])
            records.append({"stage": "rtf", "blocks": len(blocks), "condition": "exp",
                            "sleep_resting_blocks": sleep, "duration_s": duration,
                            "real_time_rate": statistics.median(wall), "runs": list(wall),
                            "cpu_time_rate": statistics.median(cpu), "cpu_runs": list(cpu),
                            "load_average": [round(x, 2) for x in os.getloadavg()], "machine": info})
            print(f"rtf blocks={len(blocks):4d} sleep={'on ' if sleep else 'off'} "
                  f"{records[-1]['real_time_rate']:.2f} ({' '.join(f'{r:.2f}' for r in wall)}); "
                  f"per CPU second {records[-1]['cpu_time_rate']:.2f}", flush=True)
    return records


def print_table(records) -> None:
    info = records[0]["machine"]
    print(f"\nmachine: {info['cpu']} ({info['cores']} cores), load average {info['load_average']}")
    print(f"{'stage':>6} {'size':>6} {'sleep':>5} {'median':>12}")
    for r in records:
        if r["stage"] == "update":
            print(f"{'update':>6} {r['boxes']:>6} {'':>5} {r['median_ms']:>9.3f} ms")
        else:
            print(f"{'rtf':>6} {r['blocks']:>6} {'on' if r['sleep_resting_blocks'] else 'off':>5} "
                  f"{r['real_time_rate']:>9.2f} x  (per CPU second {r['cpu_time_rate']:.2f} x)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="out/scale.json")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--blocks", default="34,70,106")
    parser.add_argument("--tiles", default="1,3,10,30", help="update stage: 34 k + 1 boxes each")
    parser.add_argument("--sleep", default="off,on", help="rtf stage: sleep_resting_blocks off, on")
    args = parser.parse_args(argv)
    info = machine()
    tiles = [int(k) for k in args.tiles.split(",") if k]
    blocks = [int(n) for n in args.blocks.split(",") if n]
    sleeps = [{"off": False, "on": True}[s] for s in args.sleep.split(",") if s]
    records = update_records(tiles, info)
    if blocks:
        records += rtf_records(blocks, sleeps, args.duration, args.repeats, info)
    print_table(records)
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(records, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
