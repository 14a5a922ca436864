"""The collision filter and the full assistance update, method by method, as in the paper's
Appendix A figure: time per update against the number of candidates.

    .venv/bin/python bench/filter.py [--device cpu|cuda|all] [--json out/filter.json]
        [--png out/filter.png] [--max-n 1000000] [--methods warp,original_trimesh,reference_numpy]
        [--update-repeats 30] [--stages filter,update,other]

Stages, each on the default scenario's real block layout (configuration 1) with anchors on real
block faces (see filter_stage.py):
  filter      one `collides` call on N candidate poses (upload, launch, read-back)
  update      one full `GraspPlanner.suggest`: ray, anchor, N candidates, filter, selection, snap;
              median and p99 (`--update-repeats` updates at 7125 and 9975; on cuda also
              `warp_verdicts`, the selection from the verdicts read back, for comparison)
  smoothness  sweeping the ray across a block in 0.5 mm steps: the suggestion's jump per mm
Methods: `warp` (our oriented-box kernels), `original_trimesh` (the paper's method: 36 hand
triangles against a Warp mesh BVH), `reference_numpy` (float64, single thread). Writes a JSON
list of records with `stage`, `method`, `device`, `n`, `median_ms` and the machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import filter_stage  # noqa: E402

from teleop_drake.assist.candidates import PatternConfig, apply_pattern  # noqa: E402
from teleop_drake.assist.collision.types import CandidatePoses  # noqa: E402
from teleop_drake.assist.grasp import GraspConfig, GraspPlanner
from teleop_drake.messages import NO_SUGGESTION

# Patterns for the update stage, about 10^3.85 ... 10^6 candidates (the default is the paper's).
UPDATE_PATTERNS = {
    7125: PatternConfig(),
    9975: PatternConfig(yaw_count=21),
    99900: PatternConfig(yaw_count=45, ring_radii=[0.005, 0.010, 0.015],
                         depths=list(np.linspace(-0.005, 0.005, 12))),
    988200: PatternConfig(yaw_count=90, tilt_cones_deg=[6.0, 12.0],
                          ring_radii=[0.0025, 0.005, 0.0075, 0.010],
                          depths=list(np.linspace(-0.005, 0.005, 20))),
}


class PatternAdapter:
    """Gives a plain `collides` filter the `collides_pattern` the planner calls. Such filters have
    no broad phase: the near count they report is the scene's size."""

    def __init__(self, inner):
        self.inner = inner
        self.scene_size = 0  # of the scene set last (the adapter is a benchmark's, used once)

    def set_scene(self, scene):
        self.inner.set_scene(scene)
        self.scene_size = len(scene)

    def collides(self, candidates, hand, ignore_ids=(), return_near_count=False):
        colliding = self.inner.collides(candidates, hand)
        return (colliding, self.scene_size) if return_near_count else colliding

    def collides_pattern(self, R_WA, p_WA, pattern, hand, ignore_ids=(), return_near_count=False):
        return self.collides(CandidatePoses(*apply_pattern(R_WA, p_WA, pattern)), hand, ignore_ids,
                             return_near_count)


def make_filter(method: str, device: str):
    inner = filter_stage.METHODS[method](device)
    if inner is None or hasattr(inner, "collides_pattern"):
        return inner
    return PatternAdapter(inner)


def pointing_poses(anchors, back: float = 0.2):
    """Gripper poses `back` metres behind each anchor along its approach axis, pointing at it."""
    return [(R, p - back * R[:, 2]) for R, p in anchors]


def time_updates(planner, scene, poses, repeats: int = 30, budget_s: float = 4.0, warm_up: int = 20):
    """Times `repeats` updates after `warm_up` (kernel load, buffers, CUDA graphs), or fewer (at
    least 3) once `budget_s` is spent: (median ms, p99 ms, updates timed, suggestions)."""
    for k in range(warm_up):
        planner.suggest(*poses[k % len(poses)], scene)
    times, suggestions = [], []
    start = time.perf_counter()
    while len(times) < repeats and (time.perf_counter() - start < budget_s or len(times) < 3):
        R, p = poses[len(times) % len(poses)]
        t = time.perf_counter()
        suggestions.append(planner.suggest(R, p, scene))
        times.append(time.perf_counter() - t)
    ms = 1000 * np.array(times)
    return float(np.median(ms)), float(np.percentile(ms, 99)), len(times), suggestions


def run_update_benchmarks(methods, devices, max_n, bench_scene, repeats: int = 30):
    """The update per pattern size; at the paper's 7125 (and 9975) `repeats` updates, for a p99.
    On cuda the warp method runs twice: fused selection (the default there) and from the verdicts."""
    scene = bench_scene.boxes
    poses = pointing_poses(bench_scene.anchors)
    records = []
    for device in devices:
        variants = [(m, None) for m in methods]
        if device != "cpu" and "warp" in methods:
            variants.insert(methods.index("warp") + 1, ("warp_verdicts", False))
        for method, fused in variants:
            last_ms = 0.0
            for n, pattern in UPDATE_PATTERNS.items():
                if n > max_n or last_ms * n / 7125 > 20_000:  # would take far too long
                    continue
                collision_filter = make_filter(method.removesuffix("_verdicts"), device)
                if collision_filter is None:
                    break
                planner = GraspPlanner(collision_filter, GraspConfig(pattern=pattern), fused_selection=fused)
                median_ms, p99_ms, timed, suggestions = time_updates(
                    planner, scene, poses, repeats if n <= 10_000 else 30, 4.0 if n <= 10_000 else 1.0)
                last_ms = median_ms
                records.append({
                    "stage": "update", "method": method, "device": device, "n": len(planner.pattern),
                    "median_ms": median_ms, "p99_ms": p99_ms,
                    "candidates_per_s": len(planner.pattern) / median_ms * 1e3,
                    "repeats": timed, "fused_selection": planner.fused_selection,
                    "offered": sum(s.valid for s in suggestions) / len(suggestions),
                })
                print(f"update {method:>16} {device:>4} n={len(planner.pattern):>7} "
                      f"{median_ms:9.3f} ms median {p99_ms:9.3f} ms p99 ({timed} updates)", flush=True)
    return records


def run_reach_update_benchmarks(devices, bench_scene):
    """The full grasp update with the reachability check (IK of the best few candidates and their
    standoffs against the scene), at the paper's 7125 candidates."""
    from teleop_drake.assist.reach import ReachabilityChecker

    q0 = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785])
    records = []
    for device in devices:
        planner = GraspPlanner(make_filter("warp", device), reach=ReachabilityChecker(q_nominal=q0))
        poses = pointing_poses(bench_scene.anchors)
        times, suggestions = [], []
        for k in range(30):
            R, p = poses[k % len(poses)]
            t = time.perf_counter()
            suggestions.append(planner.suggest(R, p, bench_scene.boxes, q_seed=q0))
            times.append(time.perf_counter() - t)
        records.append({"stage": "update_reach", "method": "warp", "device": device,
                        "n": len(planner.pattern), "median_ms": statistics.median(times) * 1000,
                        "repeats": len(times),
                        "offered": sum(s.valid for s in suggestions) / len(suggestions),
                        "reach_checks_mean": float(np.mean([s.diagnostics.reach_checks
                                                            for s in suggestions]))})
        print(f"update_reach warp {device} n={len(planner.pattern)} {records[-1]['median_ms']:.2f} ms")
    return records


def run_place_benchmarks(devices, bench_scene, reach=None):
    """One full placement update (ray past the held block, anchor, 7035 candidates, filter of hand
    and block together, support check, snap, and with `reach` the IK checks) for a cube held
    in the gripper above each anchor, pointing down at it."""
    from teleop_drake.assist.collision.types import Boxes
    from teleop_drake.assist.place import PlacementPlanner
    from teleop_drake.messages import Held

    scene = bench_scene.boxes
    # The held cube: an extra box far above the table (the planner ignores it by id).
    held_box = len(scene)
    scene = Boxes(np.vstack([scene.centers, [0.5, 0.0, 1.0]]),
                  np.concatenate([scene.rotations, np.eye(3)[None]]),
                  np.vstack([scene.half_extents, [0.016] * 3]), np.append(scene.ids, 1000))
    held = Held(held_box, np.eye(3), np.array([0.0, 0.0, 0.0]), 2, 1.0)
    poses = [(np.diag([1.0, -1.0, -1.0]), p + [0.0, 0.0, 0.25]) for _, p in bench_scene.anchors]
    records = []
    for device in devices:
        planner = PlacementPlanner(make_filter("warp", device), reach=reach)
        planner.suggest(held, *poses[0], scene)
        times, offered = [], 0
        for k in range(30):
            R, p = poses[k % len(poses)]
            t = time.perf_counter()
            offered += planner.suggest(held, R, p, scene).valid
            times.append(time.perf_counter() - t)
        stage = "place_update" if reach is None else "place_update_reach"
        records.append({"stage": stage, "method": "warp", "device": device,
                        "n": len(planner.pattern), "median_ms": statistics.median(times) * 1000,
                        "repeats": len(times), "offered": offered / len(times)})
        print(f"{stage} warp {device} n={len(planner.pattern)} {records[-1]['median_ms']:.2f} ms")
    return records


def run_implicit_benchmarks(devices, bench_scene, reach=None):
    """One imp update (collision filter over the whole snap set, scores, and with `reach` the IK
    of the best few) while the gripper moves through the anchors' pointing poses at 30 Hz,
    empty-handed and holding a cube (placements)."""
    from teleop_drake.assist.collision.types import Boxes
    from teleop_drake.assist.implicit import ImplicitPlanner, MotionWindow
    from teleop_drake.messages import Held

    base = bench_scene.boxes
    held_box = len(base)  # a held cube, an extra box the planner ignores by id
    holding_scene = Boxes(np.vstack([base.centers, [0.5, 0.0, 1.0]]),
                          np.concatenate([base.rotations, np.eye(3)[None]]),
                          np.vstack([base.half_extents, [0.016] * 3]), np.append(base.ids, 1000))
    held = Held(held_box, np.eye(3), np.array([0.0, 0.0, 0.0]), 2, 1.0)
    poses = pointing_poses(bench_scene.anchors)
    records = []
    for device in devices:
        for stage, scene, holding in (("imp_update", base, None),
                                      ("imp_place_update", holding_scene, held)):
            if reach is not None:
                stage += "_reach"
            planner = ImplicitPlanner(make_filter("warp", device), reach=reach)
            times, offered, goals, window = [], 0, 0, MotionWindow()
            for k in range(60):
                R, p = poses[k % len(poses)]
                t = time.perf_counter()
                s, window, inference = planner.update(window, k / 30.0, R, p, True, scene, holding)
                times.append(time.perf_counter() - t)
                offered += s.valid
                goals = len(inference.goals)
            times = times[1:]  # the first builds buffers and loads kernels
            records.append({"stage": stage, "method": "warp", "device": device, "n": goals,
                            "median_ms": statistics.median(times) * 1000, "repeats": len(times),
                            "offered": offered / 60})
            print(f"{stage} warp {device} goals={goals} {records[-1]['median_ms']:.2f} ms")
    return records


def run_smoothness(device: str, bench_scene, step: float = 0.0005):
    """Sweep the gripper sideways 20 cm above a task block, across it, and measure the suggestion's
    jumps (pose distance d) per millimetre of cursor motion where consecutive suggestions exist."""
    scene = bench_scene.boxes
    planner = GraspPlanner(make_filter("warp", device))
    k = bench_scene.colors.index("blue")
    half_height = (np.abs(scene.rotations[k]) @ scene.half_extents[k])[2]
    top = scene.centers[k] + [0.0, 0.0, half_height]
    R_WG = np.diag([1.0, -1.0, -1.0])
    jumps, previous = [], NO_SUGGESTION
    for dy in np.arange(-0.03, 0.03 + 1e-9, step):
        p = top + [0.0, dy, 0.2]
        s = planner.suggest(R_WG, p, scene, previous=previous)
        if s.valid and previous.valid:
            dp = s.p_WG - previous.p_WG
            trace = np.trace(previous.R_WG.T @ s.R_WG)
            d = np.sqrt(dp @ dp + 2 * 0.15**2 * max(0.0, 1 - trace / 3))
            jumps.append(d / (step * 1000))
        previous = s
    jumps = np.array(jumps) if jumps else np.zeros(1)
    return {"stage": "smoothness", "method": "warp", "device": device, "n": len(planner.pattern),
            "block": f"blue block {k}", "steps": len(jumps), "mean_jump_per_mm": float(jumps.mean()),
            "max_jump_per_mm": float(jumps.max()), "median_ms": float("nan")}


def plot(records, png: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, stage in zip(axes, ("update", "filter")):
        keys = sorted({(r["method"], r["device"]) for r in records if r["stage"] == stage})
        for method, device in keys:
            rows = sorted((r["n"], r["median_ms"]) for r in records
                          if (r["stage"], r["method"], r["device"]) == (stage, method, device))
            ax.plot(*zip(*rows), marker="o", label=f"{method} ({device})")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("candidates")
        ax.set_title("full assistance update" if stage == "update" else "collision filter alone")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("median time per call (ms)")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda", "all"))
    parser.add_argument("--json", default="out/filter.json")
    parser.add_argument("--png", default="out/filter.png")
    parser.add_argument("--max-n", type=int, default=1_000_000)
    parser.add_argument("--methods", default="warp,original_trimesh,reference_numpy")
    parser.add_argument("--update-repeats", type=int, default=30,
                        help="updates timed at 7125 and 9975 candidates (the p99 wants >= 1000)")
    parser.add_argument("--stages", default="filter,update,other",
                        help="which to run: filter, update, other (smoothness, place, imp, reach)")
    parser.add_argument("--scene", default=None, help="a scene .npz (for machines without Drake)")
    parser.add_argument("--save-scene", default=None, help="write the scene .npz and exit")
    parser.add_argument("--plot", nargs="+", default=None, metavar="JSON",
                        help="only draw --png from earlier runs' JSON (e.g. a CPU and a GPU run)")
    args = parser.parse_args(argv)
    if args.plot:
        records = [r for path in args.plot for r in json.loads(Path(path).read_text())]
        plot(records, Path(args.png))
        print(f"wrote {args.png}")
        return
    bench_scene = filter_stage.default_scene(args.scene)
    if args.save_scene:
        filter_stage.save_scene(bench_scene, args.save_scene)
        return
    devices = ["cpu", "cuda"] if args.device == "all" else [args.device]
    methods = args.methods.split(",")
    info = filter_stage.machine(devices)
    ns = [n for n in (7125, 10_000, 100_000, 1_000_000) if n <= args.max_n]
    stages = args.stages.split(",")
    records = []
    if "filter" in stages:
        records += filter_stage.run_filter_benchmarks(
            {m: filter_stage.METHODS[m] for m in methods}, devices, ns, bench_scene)
    if "update" in stages:
        records += run_update_benchmarks(methods, devices, args.max_n, bench_scene, args.update_repeats)
    if "warp" in methods and "other" in stages:
        records += [run_smoothness(d, bench_scene) for d in devices]
        records += run_place_benchmarks(devices, bench_scene)
        records += run_implicit_benchmarks(devices, bench_scene)
        if importlib.util.find_spec("frankik") is not None:  # not on the GPU machine
            from teleop_drake.assist.reach import ReachabilityChecker

            records += run_reach_update_benchmarks(devices, bench_scene)
            records += run_place_benchmarks(devices, bench_scene, ReachabilityChecker())
            records += run_implicit_benchmarks(devices, bench_scene, ReachabilityChecker())
    for r in records:
        r["machine"] = info
    print(f"\nmachine: {info}")
    print(f"{'stage':>10} {'method':>16} {'device':>6} {'n':>8} {'median ms':>10}")
    for r in records:
        if r["stage"] != "smoothness":
            p99 = f" p99 {r['p99_ms']:.3f}" if "p99_ms" in r else ""
            rate = f" {r['candidates_per_s']:.3g}/s" if "candidates_per_s" in r else ""
            print(f"{r['stage']:>10} {r['method']:>16} {r['device']:>6} {r['n']:>8} "
                  f"{r['median_ms']:>10.3f}{p99}{rate}")
        else:
            print(f"smoothness on {r['block']}: mean {r['mean_jump_per_mm']:.4f}, "
                  f"max {r['max_jump_per_mm']:.4f} (pose distance per mm of cursor motion)")
    by = {(r["stage"], r["method"], r["device"], r["n"]): r["median_ms"] for r in records}
    for device in devices:
        if ("filter", "warp", device, 7125) in by and ("filter", "original_trimesh", device, 7125) in by:
            ratio = by[("filter", "original_trimesh", device, 7125)] / by[("filter", "warp", device, 7125)]
            print(f"original_trimesh / warp, filter, {device}, n=7125: {ratio:.1f}x")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(records, indent=1))
    if args.png:  # (--png "": no plot, where matplotlib is missing)
        plot(records, Path(args.png))
    print(f"wrote {args.json}" + (f" and {args.png}" if args.png else ""))


if __name__ == "__main__":
    main()
