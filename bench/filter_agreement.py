"""CPU and CUDA verdicts of the Warp collision filter, side by side, on the same candidates: the
resting hand, its straight approach corridor, and a hand swept along an arbitrary direction (the
placement approach), through `collides` and the pattern path. Needs Warp and numpy only (it runs
on the GPU machine without Drake), and a CUDA device.

    python bench/filter_agreement.py [--n 20000] [--json OUT]

A disagreement is allowed only where float32 rounding decides: the numpy float64 reference for
the hand grown by the filter's tolerance -+ 1e-6 m must bracket both answers. Then the fused
selection of the GPU path (`select_pattern`: best free candidate, free count, snap pose) against
the selection from the same device's verdicts (must be equal), and the whole grasp update of the
CPU path (verdicts) against the CUDA path (fused) on gripper poses above every block. Prints one
line per case and exits 1 on any disagreement outside the float32 bracket or between the
selections.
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
from teleop_drake.assist.collision.types import Boxes, CandidatePoses, SnapSet  # noqa: E402
from teleop_drake.assist.collision.warp_filter import TOLERANCE, WarpCollisionFilter  # noqa: E402
from teleop_drake.assist.grasp import R_BG_SNAP, GraspPlanner  # noqa: E402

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


def compare_selections(filters, scene, pattern, hands):
    """select_pattern on each device against the first free candidate of that device's verdicts,
    in the planner's order, with the snap set of the block below."""
    planner = GraspPlanner(filters[0])
    c = planner.config
    records = []
    for name, h in hands.items():
        for block in (0, 3, 10):
            height = (np.abs(scene.rotations[block]) @ scene.half_extents[block])[2]
            top = scene.centers[block] + [0, 0, height]
            R_WA = np.diag([1.0, -1.0, -1.0])
            snaps = SnapSet(R_BG_SNAP, c.grasp_depth, c.beta, c.snap_distance)
            picks = []
            differ = 0
            for f in filters:
                chosen = f.select_pattern(R_WA, top, pattern, planner.order, h, (), snaps, block)
                colliding = f.collides_pattern(R_WA, top, pattern, h, ())
                free = planner.order[~colliding[planner.order]]
                differ += (chosen.best, chosen.n_free) != ((int(free[0]) if len(free) else None),
                                                           int(np.count_nonzero(~colliding)))
                picks.append((chosen.best, chosen.n_free, chosen.snap))
            case = f"select_pattern on block {block}, {name}"
            print(f"{case:34s} cpu {picks[0]} cuda {picks[1]}  fused vs verdicts differ {differ}")
            records.append({"case": case, "cpu": picks[0], "cuda": picks[1],
                            "differ": int(picks[0] != picks[1]), "unexplained": differ})
    return records


def compare_updates(filters, scene):
    """The whole grasp update 20 cm above every block: the first filter from its verdicts (the CPU
    path), the second fused (the CUDA path)."""
    cpu, cuda = GraspPlanner(filters[0]), GraspPlanner(filters[1], fused_selection=True)
    rng = np.random.default_rng(5)
    differ = total = 0
    for block in range(len(scene) - 1):
        height = (np.abs(scene.rotations[block]) @ scene.half_extents[block])[2]
        for dx, dy in [(0.002, 0.0), (0.002, -0.01), *rng.normal(0, 0.01, (2, 2))]:
            p = scene.centers[block] + [dx, dy, height + 0.2]
            a, b = (planner.suggest(np.diag([1.0, -1.0, -1.0]), p, scene) for planner in (cpu, cuda))
            offers = [(s.kind, s.snapped, s.diagnostics.n_free) for s in (a, b)]
            same = offers[0] == offers[1] and (
                a.R_WG is None and b.R_WG is None
                or a.R_WG is not None and b.R_WG is not None and np.allclose(a.R_WG, b.R_WG, atol=1e-9)
                and np.allclose(a.p_WG, b.p_WG, atol=1e-9))
            differ += not same
            total += 1
    print(f"{'grasp update, cpu vs cuda (fused)':34s} {total:6d} updates  differ {differ}")
    return {"case": "grasp update cpu (verdicts) vs cuda (fused)", "updates": total,
            "cuda_fused": cuda.fused_selection, "differ": differ, "unexplained": differ}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--json", default=None)
    parser.add_argument("--devices", default="cpu,cuda", help="the two devices compared (cpu,cpu: a dry run)")
    args = parser.parse_args(argv)
    import warp as wp

    devices = args.devices.split(",")
    if "cuda" in devices and wp.get_cuda_device_count() == 0:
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
    filters = [WarpCollisionFilter(d) for d in devices]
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
    records += compare_selections(filters, scene, pattern, hands)
    records.append(compare_updates(filters, scene))
    machine = f"{platform.node()} {wp.get_device(devices[1]).name}"
    print(f"machine: {machine}")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine, "records": records}, indent=1))
    return 1 if any(r["unexplained"] for r in records) else 0


if __name__ == "__main__":
    sys.exit(main())
