"""Reachability check: median time per `solve` and per `reachable` call on random gripper poses
above the table, with the default scenario's block layout (configuration 1), and how many are
reachable.

    .venv/bin/python bench/reach.py [--n 200] [--json out/reach.json]

Poses: x 0.35..0.7, y -0.3..0.3, z 0.02..0.3 (the clutter region), gripper pointing down with a
random yaw; "whole table" rows draw x -0.25..1.05, y -0.7..0.7 instead. Each pose is timed 3
times: the median of all calls, and the median and 90th percentile of each pose's best (the CPU is
shared with other processes). Rows:
  solve               IK within limits only
  reachable table     + arm-table and self-collision, no standoff
  reachable scene     + 35 boxes (34 blocks and the table), standoff 0.1 m: what assistance calls
  out of reach        no IK solution on the 5 degree q7 grid, so the 1 degree grid is tried too
  rejected by pillar  calls that end in None because every solution hits a 60 cm pillar (the
                      worst case: all solutions are tested)
  fk numpy / drake    link poses of one configuration: our batched FK against Drake's
                      (SetPositions + 10 CalcRelativeTransform), which is why we use our own
  q7 step sweep       found fraction and time against the q7 sampling step (whole table)
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from teleop_drake.assist.collision.types import Boxes
from teleop_drake.assist.reach import ReachabilityChecker

HERE = Path(__file__).resolve().parent


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def down(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def poses(rng, n, lo=(0.35, -0.3, 0.02), hi=(0.7, 0.3, 0.3)):
    return [(down(rng.uniform(-np.pi, np.pi)), rng.uniform(lo, hi)) for _ in range(n)]


def timed(f, items, repeats: int = 3):
    """Times (microseconds) of f(*item) over items, each run `repeats` times: the median of all
    calls, the median and 90th percentile of each item's best run (which filters out the other
    processes of a shared CPU), and the results."""
    every, best, results = [], [], []
    for item in items:
        runs = []
        for _ in range(repeats):
            t = time.perf_counter()
            result = f(*item)
            runs.append((time.perf_counter() - t) * 1e6)
        every += runs
        best.append(min(runs))
        results.append(result)
    return statistics.median(every), statistics.median(best), float(np.percentile(best, 90)), results


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200)
    parser.add_argument("--json", default="out/reach.json")
    args = parser.parse_args(argv)

    data = np.load(HERE / "scene_config1.npz")
    scene = Boxes(data["centers"], data["rotations"], data["half_extents"], data["ids"])
    table = scene.select(scene.ids == -1)
    pillar = Boxes(np.vstack([table.centers, [[0.45, 0.0, 0.3]]]),
                   np.repeat(np.eye(3)[None], 2, axis=0),
                   np.vstack([table.half_extents, [[0.05, 0.05, 0.3]]]), np.array([-1, 99]))
    ch = ReachabilityChecker()
    q0 = ch.q_nominal
    rng = np.random.default_rng(0)
    region = poses(rng, args.n)
    whole = poses(rng, args.n, (-0.25, -0.7, 0.02), (1.05, 0.7, 0.3))

    for R, p in region:  # warm up (first calls, caches, CPU clock)
        ch.reachable(R, p, scene, q0, standoff=0.1)
    rows = []

    def row(name, f, items, **extra):
        median, best, p90, results = timed(f, items)
        found = sum(r is not None for r in results) / len(results)
        rows.append(dict(name=name, median_us=median, median_best_of_3_us=best, p90_best_of_3_us=p90,
                         found=found, n=len(items), **extra))
        return results

    row("solve", lambda R, p: ch.solve(R, p, q0), region)
    row("reachable table", lambda R, p: ch.reachable(R, p, table, q0), region)
    row("reachable scene", lambda R, p: ch.reachable(R, p, scene, q0, standoff=0.1), region,
        boxes=len(scene), standoff=0.1)
    row("solve, whole table", lambda R, p: ch.solve(R, p, q0), whole)
    row("reachable scene, whole table", lambda R, p: ch.reachable(R, p, scene, q0, standoff=0.1),
        whole, boxes=len(scene), standoff=0.1)
    far = poses(rng, 50, (0.9, -0.7, 0.02), (1.05, 0.7, 0.1))
    row("solve, out of reach (x > 0.9)", lambda R, p: ch.solve(R, p, q0), far)
    blocked = [(down(y), np.array([0.6, 0.0, 0.05])) for y in np.linspace(-np.pi, np.pi, 20)]
    row("rejected by pillar", lambda R, p: ch.reachable(R, p, pillar, q0), blocked,
        solutions_tested=float(np.mean([len(ch.solutions(R, p, q0)) for R, p in blocked])))

    # FK of one configuration (10 link frames): ours against Drake's.
    from teleop_drake.robot.panda import make_arm_plant

    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    names = [f"panda_link{i}" for i in range(8)] + ["panda_hand", "panda_hand_tcp"]
    frames = [plant.GetFrameByName(n) for n in names]
    Q = rng.uniform(ch.lower, ch.upper, (args.n, 7))

    def drake_fk(q):
        plant.SetPositions(context, q)
        return np.array([plant.CalcRelativeTransform(context, plant.world_frame(), f).GetAsMatrix4()
                         for f in frames])

    row("fk numpy (1 config)", lambda q: ch.model.link_frames(q), [(q,) for q in Q])
    row("fk numpy (batch of 8, per call)", lambda q: ch.model.link_frames(Q[:8]), [(q,) for q in Q])
    row("fk drake (1 config)", drake_fk, [(q,) for q in Q])
    row("fk drake (8 configs)", lambda q: [drake_fk(x) for x in Q[:8]], [(q,) for q in Q[:50]])

    sweep = []
    reference = ReachabilityChecker(q7_step=np.deg2rad(1.0))
    ref = [reference.solve(R, p, q0) is not None for R, p in whole]
    for step in (10.0, 5.0, 2.5, 1.0):
        c = ReachabilityChecker(q7_step=np.deg2rad(step))
        median, _, _, results = timed(lambda R, p, c=c: c.solve(R, p, q0), whole)
        found = [r is not None for r in results]
        sweep.append(dict(q7_step_deg=step, median_us=median, found=float(np.mean(found)),
                          missed_vs_1deg=int(sum(a and not b for a, b in zip(ref, found)))))

    print(f"{'case':34s} {'median us':>10s} {'best-of-3 median':>17s} {'p90':>6s} {'found':>6s}")
    for r in rows:
        print(f"{r['name']:34s} {r['median_us']:10.0f} {r['median_best_of_3_us']:17.0f} "
              f"{r['p90_best_of_3_us']:6.0f} {r['found']:6.2f}")
    print(f"\n{'q7 step (deg)':>14s} {'solve median us':>16s} {'found':>6s} {'missed vs 1 deg':>16s}")
    for s in sweep:
        print(f"{s['q7_step_deg']:14.1f} {s['median_us']:16.0f} {s['found']:6.2f} {s['missed_vs_1deg']:16d}")

    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(machine=dict(cpu=cpu_name(), platform=platform.platform()),
                                   rows=rows, q7_sweep=sweep), indent=2))
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
