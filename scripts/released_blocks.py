"""How the blocks hung in the hand when they were let go of over a support, and which fell.

    .venv/bin/python scripts/released_blocks.py STUDY_DIR [--csv OUT.csv]

For every `release` or `drop` event with the block it was meant for, in the logs of STUDY_DIR/trials
(a study's or a calibration's): what followed it (the next of place, erfal, erpmi, erkno), the gap
under the block, how far the held block was tilted (degrees from its nearest face axis to vertical),
and how far its centre was from the gripper's and from its support's, at the event. Prints the share
that fell by tilt, for the blocks let go of within 2 cm of their support.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from teleop_drake.sleep import quaternions_to_rotations
from teleop_drake.study.data.metrics import write_csv
from teleop_drake.study.data.trial_log import read_trial_log

OUTCOMES = ("place", "erfal", "erpmi", "erkno")
NEAR = 0.02  # m: let go of this near its support (not dropped from high up)
TILT_BANDS = ((0, 10), (10, 20), (20, 90))  # degrees


def releases(log_path: Path) -> list[dict]:
    log = read_trial_log(log_path)
    names = [b["name"] for b in log.metadata["blocks"]]
    t = log.column("t")
    poses = log.column("block_poses").reshape(len(t), len(names), 7)  # p_WB, q_WB (wxyz)
    X_WG = log.column("X_WG")
    events = log.events
    rows = []
    for i, event in enumerate(events):
        if event["code"] not in ("release", "drop") or not event.get("meant_for"):
            continue
        after = next((e["code"] for e in events[i + 1:] if e["code"] in OUTCOMES + ("pickt",)), None)
        k = int(np.argmin(np.abs(t - event["t"])))
        b, s = names.index(event["block"]), names.index(event["meant_for"])
        R_WB = quaternions_to_rotations(poses[k, b, 3:][None])[0]
        tilt = np.degrees(np.arccos(min(np.max(np.abs(R_WB[2, :])), 1.0)))
        rows.append({"trial": log_path.stem, "t": event["t"], "event": event["code"], "outcome": after,
                     "gap_mm": 1000 * event.get("gap_below", np.nan), "tilt_deg": float(tilt),
                     "off_gripper_mm": 1000 * float(np.linalg.norm(poses[k, b, :2] - X_WG[k, :2])),
                     "off_support_mm": 1000 * float(np.linalg.norm(poses[k, b, :2] - poses[k, s, :2]))})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", type=Path)
    parser.add_argument("--csv", type=Path)
    args = parser.parse_args(argv)
    logs = sorted((args.study / "trials").glob("*.arrows"))
    if not logs:
        parser.error(f"no trial logs in {args.study / 'trials'}")
    rows = [row for path in logs for row in releases(path)]
    near = [r for r in rows if r["outcome"] in ("place", "erfal") and r["gap_mm"] < 1000 * NEAR]
    print(f"{len(rows)} releases in {len(logs)} logs; {len(near)} within {1000 * NEAR:.0f} mm of "
          f"their support, ending in place or erfal:")
    print("| tilt, degrees | releases | fell (erfal) |\n| --- | --- | --- |")
    for low, high in TILT_BANDS:
        band = [r for r in near if low <= r["tilt_deg"] < high]
        fell = sum(r["outcome"] == "erfal" for r in band)
        print(f"| {low} to {high} | {len(band)} | {fell} ({fell / max(len(band), 1):.0%}) |")
    for outcome in ("place", "erfal"):
        off = [r["off_gripper_mm"] for r in near if r["outcome"] == outcome]
        if off:
            print(f"{outcome}: held {np.median(off):.1f} mm (median) off the gripper's centre")
    if args.csv:
        write_csv(rows, args.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
