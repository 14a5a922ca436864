"""Timing of the collision FILTER stage alone: `collides(candidates, hand)` on the default scene.

    WARP_CACHE_PATH=.warp_cache .venv/bin/python bench/filter_stage.py [--device cpu|cuda|all]
        [--json out/filter_stage.json] [--max-n 100000] [--methods original_trimesh,warp]

Scene: clutter configuration "1" of the default scenario (blocks at their start poses) plus the table.
Candidates: the default pattern (make_pattern) around anchors on real block faces (the top face of
each task block, and a side face of the first three), gripper z = -face normal. Larger N tiles the
pattern over the anchors, jittered by a random in-plane shift and yaw once the anchors run out.
A time is one `collides` call: upload, launch and read-back; the median over repeats after a warm-up.

Methods are a registry name -> factory(device) returning an object with `set_scene(Boxes)` and
`collides(CandidatePoses, Boxes) -> bool array`, or None where the method or device is unavailable.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))

from teleop_drake.assist.candidates import apply_pattern, make_pattern  # noqa: E402
from teleop_drake.assist.collision.hand import panda_hand_boxes  # noqa: E402
from teleop_drake.assist.collision.types import Boxes, CandidatePoses, scene_boxes  # noqa: E402

NS = (7125, 10**4, 10**5, 10**6)
FINGER_OPENING = 0.04  # open hand
MAX_TOTAL_S = 60.0  # skip a combination whose warm-up plus minimum repeats would take longer
TARGET_S = 5.0  # aim the repeats at about this much time per combination
MIN_REPEATS, MAX_REPEATS = 3, 30


# ---- methods ------------------------------------------------------------------------------------

def _original_trimesh(device):
    from teleop_drake.assist.collision.original_trimesh import TrimeshCollisionFilter

    return TrimeshCollisionFilter(device)


def _warp(device):
    try:
        from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
    except ImportError as e:
        print(f"  warp: unavailable ({e})")
        return None
    return WarpCollisionFilter(device)


class _Reference:
    """Adapts the numpy reference function to the filter API."""

    def __init__(self, collide):
        self._collide, self._scene = collide, None

    def set_scene(self, scene: Boxes) -> None:
        self._scene = scene

    def collides(self, candidates: CandidatePoses, hand: Boxes) -> np.ndarray:
        return np.asarray(self._collide(candidates, hand, self._scene), dtype=bool)


def _reference_numpy(device):
    if device != "cpu":
        return None
    try:
        from teleop_drake.assist.collision.reference import candidates_collide_reference
    except ImportError as e:
        print(f"  reference_numpy: unavailable ({e})")
        return None
    return _Reference(candidates_collide_reference)


METHODS = {"original_trimesh": _original_trimesh, "warp": _warp, "reference_numpy": _reference_numpy}


# ---- scene and candidates -----------------------------------------------------------------------

@dataclass(frozen=True)
class BenchScene:
    """The scene boxes, the anchors on block faces, and each block's colour."""

    boxes: Boxes
    anchors: list  # [(R_WA, p_WA)]
    colors: list  # per block (the table, last in `boxes`, has none)


def default_scene(npz: str | None = None) -> BenchScene:
    """Clutter configuration "1" of the default scenario: blocks (ids = block index) and the table
    (id -1), with anchors on block faces. Built with Drake, or read from `npz` (written by
    `save_scene`) where Drake is not installed, as on the GPU machine."""
    if npz:
        data = np.load(npz)
        boxes = Boxes(data["centers"], data["rotations"], data["half_extents"], data["ids"])
        return BenchScene(boxes, list(zip(data["anchor_R"], data["anchor_p"])), list(data["colors"]))
    from teleop_drake.clutter import clutter_seed, generate_blocks
    from teleop_drake.scenario import Scenario

    s = Scenario()
    blocks = generate_blocks(s.clutter, clutter_seed(s.clutter, "1"))
    boxes = scene_boxes(blocks, s.table.size, s.table.center_xy)
    return BenchScene(boxes, block_anchors(boxes, [b.color for b in blocks]),
                      [b.color for b in blocks])


def save_scene(scene: BenchScene, path) -> None:
    b = scene.boxes
    np.savez(path, centers=b.centers, rotations=b.rotations, half_extents=b.half_extents, ids=b.ids,
             anchor_R=np.array([R for R, _ in scene.anchors]),
             anchor_p=np.array([p for _, p in scene.anchors]), colors=np.array(scene.colors))


def face_anchor(boxes: Boxes, k: int, axis: int, sign: float, finger_axis: int):
    """Anchor (R_WA, p_WA) on the face of box k with outward normal sign * (box axis `axis`):
    z_A = -normal, the closing axis y_A along box axis `finger_axis`, p_WA the face centre."""
    R_WB, p_WB = boxes.rotations[k], boxes.centers[k]
    normal = sign * R_WB[:, axis]
    z, y = -normal, R_WB[:, finger_axis]
    return np.column_stack([np.cross(y, z), y, z]), p_WB + normal * boxes.half_extents[k, axis]


def block_anchors(boxes: Boxes, colors, side_faces: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """Top-face anchors of every task block, then side-face anchors of the first `side_faces`."""
    anchors, sides = [], []
    for k, color in enumerate(colors):
        if color == "grey":
            continue
        R_WB = boxes.rotations[k]
        up = int(np.argmax(np.abs(R_WB[2])))  # the block axis closest to world z
        a, c = (up + 1) % 3, (up + 2) % 3
        anchors.append(face_anchor(boxes, k, up, np.sign(R_WB[2, up]), a))
        sides.append(face_anchor(boxes, k, a, 1.0, c))  # horizontal approach, across the block
    return anchors + sides[:side_faces]


def make_candidates(anchors, n: int, seed: int = 0) -> CandidatePoses:
    """n candidates: the default pattern around each anchor in turn, then around jittered anchors."""
    pattern, rng = make_pattern(), np.random.default_rng(seed)
    rotations, positions, count, k = [], [], 0, 0
    while count < n:
        R_WA, p_WA = anchors[k % len(anchors)]
        if k >= len(anchors):  # jitter: shift in the face plane by ~3 mm, yaw about the approach axis
            yaw = rng.uniform(-np.pi, np.pi)
            c, s = np.cos(yaw), np.sin(yaw)
            R_WA = R_WA @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            p_WA = p_WA + R_WA[:, :2] @ rng.normal(0.0, 0.003, 2)
        R, p = apply_pattern(R_WA, p_WA, pattern)
        rotations.append(R)
        positions.append(p)
        count, k = count + len(p), k + 1
    return CandidatePoses(np.concatenate(rotations)[:n], np.concatenate(positions)[:n])


# ---- timing -------------------------------------------------------------------------------------

def machine(devices) -> dict:
    cpu = platform.processor()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    info = {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform()}
    import warp as wp

    info["warp"] = wp.__version__
    if "cuda" in devices and wp.is_cuda_available():
        info["gpu"] = wp.get_device("cuda").name
    return info


def _timed(f, candidates, hand) -> tuple[float, np.ndarray]:
    start = time.perf_counter()
    result = f.collides(candidates, hand)
    return time.perf_counter() - start, result


def run_filter_benchmarks(methods: dict, devices, ns, bench_scene: BenchScene | None = None):
    """One record per (method, device, n) that is available and fits the time limit."""
    bench_scene = bench_scene or default_scene()
    scene, anchors = bench_scene.boxes, bench_scene.anchors
    hand = panda_hand_boxes(FINGER_OPENING)
    candidates = {n: make_candidates(anchors, n) for n in ns}
    records = []
    for name, factory in methods.items():
        for device in devices:
            f = factory(device)
            if f is None:
                continue
            f.set_scene(scene)
            seconds_per_candidate = None
            for n in sorted(ns):
                if seconds_per_candidate and (2 + MIN_REPEATS) * n * seconds_per_candidate > MAX_TOTAL_S:
                    print(f"  skip {name} {device} n={n}: would take > {MAX_TOTAL_S:.0f} s")
                    continue
                f.collides(candidates[n], hand)  # warm-up (compiles kernels on first use)
                first, result = _timed(f, candidates[n], hand)
                repeats = int(np.clip(TARGET_S / max(first, 1e-9), MIN_REPEATS, MAX_REPEATS))
                times = [first] + [_timed(f, candidates[n], hand)[0] for _ in range(repeats - 1)]
                median = statistics.median(times)
                seconds_per_candidate = median / n
                records.append({"stage": "filter", "method": name, "device": device, "n": n,
                                "median_ms": 1e3 * median, "candidates_per_s": n / median,
                                "repeats": repeats, "colliding_fraction": float(np.mean(result))})
                if name == "warp" and device != "cpu" and n == max(ns):
                    records[-1].update(upload_breakdown(f, candidates[n]))
    return records


def upload_breakdown(f, candidates: CandidatePoses, repeats: int = 10) -> dict:
    """Where a large `collides` call on a GPU spends its time: the threaded cast and upload of the
    poses alone (`upload_ms`, the filter's own `_fill_poses`, synchronised), and a bare pinned
    host-to-device copy of the same bytes (`bare_copy_ms`, the bus's floor). The rest of the call
    is the kernel, the read-back and Python."""
    import warp as wp

    n = len(candidates)
    inputs = f._inputs
    inputs.reserve(p=n, R=n)
    R = np.asarray(candidates.rotations)[:, :, : inputs.rotation_columns]
    p = np.asarray(candidates.positions)

    def timed(work) -> float:
        times = []
        for _ in range(repeats):
            wp.synchronize_device(f.device)
            start = time.perf_counter()
            work()
            wp.synchronize_device(f.device)
            times.append(time.perf_counter() - start)
        return 1e3 * statistics.median(times)

    upload = timed(lambda: f._fill_poses(R, p, n))
    nbytes = n * (inputs.itemsize["p"] + inputs.itemsize["R"])

    def copy() -> None:
        inputs.send("p", "p", n)
        inputs.send("R", "R", n)

    bare = timed(copy)
    return {"upload_ms": upload, "bare_copy_ms": bare, "upload_bytes": int(nbytes),
            "bare_copy_GBps": nbytes / bare / 1e6}


def print_table(records, info) -> None:
    print(f"machine: {info['cpu']} ({info['cores']} cores)" + (f", {info['gpu']}" if "gpu" in info else ""))
    print(f"{'method':>16} {'device':>6} {'n':>8} {'median ms':>10} {'cand/s':>10} {'reps':>5} {'coll.':>6}")
    for r in records:
        print(f"{r['method']:>16} {r['device']:>6} {r['n']:>8} {r['median_ms']:>10.3f} "
              f"{r['candidates_per_s']:>10.3g} {r['repeats']:>5} {r['colliding_fraction']:>6.2f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", choices=["cpu", "cuda", "all"], default="all")
    parser.add_argument("--json", default="out/filter_stage.json")
    parser.add_argument("--max-n", type=int, default=max(NS))
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated registry names")
    args = parser.parse_args()
    import warp as wp

    devices = ["cpu", "cuda"] if args.device == "all" else [args.device]
    if "cuda" in devices and not wp.is_cuda_available():
        print("cuda: not available, skipped")
        devices.remove("cuda")
    methods = {name: METHODS[name] for name in args.methods.split(",")}
    records = run_filter_benchmarks(methods, devices, [n for n in NS if n <= args.max_n])
    info = machine(devices)
    print_table(records, info)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"benchmark": "filter_stage", "machine": info, "records": records},
                                          indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
