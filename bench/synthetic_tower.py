"""The synthetic operator builds a tower in the dense clutter of configuration 1 (exp condition):
a whole-task run of about 200 simulated seconds, too long for the test suite (tests simulate
seconds), kept here as an end-to-end check with its figures.

    .venv/bin/python bench/synthetic_tower.py [--seeds 1 2] [--time-limit 215] [--json OUT]

For each seed it prints whether the pink tower stood, when, the trial's pick and place failures and
the wall time, and writes JSON records with the machine they ran on. Exit status 1 when a seed's
tower did not stand (BENCHMARKS.md has the figures, and says which operator they are from).
"""

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path


def run(seed: int, time_limit: float, out_dir: Path) -> dict:
    from teleop_drake.diagram import make_blocks
    from teleop_drake.operators.synthetic import make_synthetic_factory
    from teleop_drake.scenario import load_scenario
    from teleop_drake.study.runtime.events import TaskSpec
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    scenario = load_scenario("default").with_assist(device="cpu")
    blocks = make_blocks(scenario, "1")
    spec = TrialSpec("exp", "1", trial=f"tower_s{seed}", task=TaskSpec(("pink",), 3),
                     time_limit=time_limit)
    start = time.perf_counter()
    result = run_trial(scenario, spec, make_synthetic_factory(blocks, "exp", "intermediate", seed),
                       out_dir, blocks=blocks)
    codes = [e["code"] for e in result.events]
    towers = [e for e in result.events if e["code"] == "tower"]
    return {"stage": "synthetic_tower", "seed": seed, "success": bool(result.success),
            "tower_t": towers[0]["t"] if towers else None,
            "pick_failures": codes.count("erair") + codes.count("erpop"),
            "place_failures": codes.count("erfal") + codes.count("erpmi"),
            "sim_s": result.duration, "wall_s": time.perf_counter() - start,
            "machine": f"{platform.node()} {platform.processor() or platform.machine()}"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--time-limit", type=float, default=215.0, help="simulated seconds")
    parser.add_argument("--json", default=None, metavar="OUT")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as out:
        records = [run(seed, args.time_limit, Path(out)) for seed in args.seeds]
    print(f"{'seed':>4}  {'tower':>5}  {'at (s)':>7}  {'pick f.':>7}  {'place f.':>8}  {'wall (s)':>8}")
    for r in records:
        at = "-" if r["tower_t"] is None else f"{r['tower_t']:.1f}"
        print(f"{r['seed']:>4}  {'yes' if r['success'] else 'no':>5}  {at:>7}  {r['pick_failures']:>7}  "
              f"{r['place_failures']:>8}  {r['wall_s']:>8.0f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(records, indent=1))
    return 0 if all(r["success"] for r in records) else 1


if __name__ == "__main__":
    sys.exit(main())
