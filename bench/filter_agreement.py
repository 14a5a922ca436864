"""CPU and CUDA verdicts of the Warp collision filter, side by side, on the same candidates: the
resting hand, its straight approach corridor, and a hand swept along an arbitrary direction (the
placement approach), through `collides` and the pattern path. Needs Warp and numpy only (it runs
on the GPU machine without Drake), and a CUDA device.

    python bench/filter_agreement.py [--n 20000] [--json OUT]

A disagreement is allowed only where float32 rounding decides: the numpy float64 reference for
the hand grown by the filter's tolerance -+ 1e-6 m must bracket both answers. Prints one line per
case and exits 1 on any disagreement outside that bracket.
"""

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from teleop_drake.assist.candidates import apply_pattern, make_pattern  # noqa: E402
from teleop_drake.assist.collision.hand import SweptBoxes, panda_hand_boxes, swept_back  # noqa: E402
from teleop_drake.assist.collision.reference import candidates_collide_reference  # noqa: E402
from teleop_drake.assist.collision.types import Boxes, CandidatePoses  # noqa: E402
from teleop_drake.assist.collision.warp_filter import TOLERANCE, WarpCollisionFilter  # noqa: E402

DELTA = 1e-6


def grown(boxes: Boxes, d: float) -> Boxes:
    fields = dict(centers=boxes.centers, rotations=boxes.rotations,
                  half_extents=boxes.half_extents + d, ids=boxes.ids)
    return SweptBoxes(**fields, sweep=boxes.sweep) if isinstance(boxes, SweptBoxes) else Boxes(**fields)


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)],
                    axis=1)


def compare(name, cpu, cuda, candidates, hand, scene, ignore=()):
    lo, hi = (candidates_collide_reference(candidates, grown(hand, TOLERANCE + d), scene, ignore)
              for d in (-DELTA, DELTA))
    differ = cpu != cuda
    unexplained = differ & (lo == hi)
    print(f"{name:34s} {len(cpu):6d} poses  colliding {int(cuda.sum()):6d}  "
          f"differ {int(differ.sum()):3d}  outside float32 rounding {int(unexplained.sum())}")
    return {"case": name, "poses": len(cpu), "colliding_cuda": int(cuda.sum()),
            "differ": int(differ.sum()), "unexplained": int(unexplained.sum())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    import warp as wp

    if wp.get_cuda_device_count() == 0:
        print("no CUDA device: nothing to compare", file=sys.stderr)
        return 2
    data = np.load(Path(__file__).resolve().parent / "scene_config1.npz")
    scene = Boxes(data["centers"], data["rotations"], data["half_extents"], data["ids"])
    hand = panda_hand_boxes(0.04)
    hands = {"hand": hand, "corridor": swept_back(hand, 0.15),
             "swept hand (placement approach)": SweptBoxes(
                 hand.centers, hand.rotations, hand.half_extents, hand.ids,
                 sweep=np.array([0.03, -0.05, -0.08]))}
    rng = np.random.default_rng(11)
    candidates = CandidatePoses(random_rotations(rng, args.n),
                                rng.uniform([0.3, -0.35, 0.0], [0.75, 0.35, 0.2], (args.n, 3)))
    filters = [WarpCollisionFilter("cpu"), WarpCollisionFilter("cuda")]
    for f in filters:
        f.set_scene(scene)
    pattern = make_pattern()
    records = []
    for name, h in hands.items():
        cpu, cuda = (f.collides(candidates, h) for f in filters)
        records.append(compare(f"collides, {name}", cpu, cuda, candidates, h, scene))
        for block in (0, 3, 10):
            height = (np.abs(scene.rotations[block]) @ scene.half_extents[block])[2]
            top = scene.centers[block] + [0, 0, height]
            R_WA = np.diag([1.0, -1.0, -1.0])
            cpu, cuda = (f.collides_pattern(R_WA, top, pattern, h, [block]) for f in filters)
            pc = CandidatePoses(*apply_pattern(R_WA, top, pattern))
            records.append(compare(f"pattern on block {block}, {name}", cpu, cuda, pc, h, scene, [block]))
    machine = f"{platform.node()} {wp.get_device('cuda').name}"
    print(f"machine: {machine}")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine, "records": records}, indent=1))
    return 1 if any(r["unexplained"] for r in records) else 0


if __name__ == "__main__":
    sys.exit(main())
