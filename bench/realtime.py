"""Real-time rate of the teleop diagram, headless, per clutter configuration and condition.

    .venv/bin/python bench/realtime.py [--duration 10] [--repeats 3] [--json out/realtime.json]

Runs `teleop-drake run --headless --input scripted` as separate processes (so each run pays its own
start-up, as a user does, but only the simulation is timed), prints a table of medians and writes
JSON with the machine it ran on.
"""

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
from pathlib import Path


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform()}


def run_once(config: str, condition: str, duration: float) -> float:
    out = subprocess.run(
        [sys.executable, "-m", "teleop_drake.cli", "run", "--headless", "--input", "scripted",
         "--config", config, "--condition", condition, "--duration", str(duration)],
        capture_output=True, text=True, check=True,
    ).stdout
    return float(re.search(r"real_time_rate=([0-9.]+)", out).group(1))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--configs", default="1,2,3")
    parser.add_argument("--conditions", default="con")
    parser.add_argument("--json", default="out/realtime.json")
    args = parser.parse_args()
    rows = []
    for condition in args.conditions.split(","):
        for config in args.configs.split(","):
            rates = [run_once(config, condition, args.duration) for _ in range(args.repeats)]
            rows.append({"condition": condition, "config": config, "rates": rates,
                         "median": statistics.median(rates)})
    info = machine()
    print(f"machine: {info['cpu']} ({info['cores']} cores)")
    print(f"{'condition':>9} {'config':>6} {'median real-time rate':>22} {'runs':>24}")
    for r in rows:
        runs = " ".join(f"{x:.2f}" for x in r["rates"])
        print(f"{r['condition']:>9} {r['config']:>6} {r['median']:>22.2f} {runs:>24}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(
        {"benchmark": "realtime", "duration_s": args.duration, "machine": info, "results": rows},
        indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
