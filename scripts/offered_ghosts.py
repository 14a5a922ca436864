"""Whether the grasps the operator took from the assist collided, and how those picks ended: the
negative control's mechanism, measured in its logs; and in every condition, how the picks that the
assist had brought the hand to ended, against those made by hand.

    .venv/bin/python scripts/offered_ghosts.py STUDY_DIR [--csv OUT.csv]

For every engagement of the assist on a grasp ghost (the assist button pressed with a grasp on
offer) in the exp and exp-nofilter logs of STUDY_DIR/trials: whether that offered hand pose, with
its approach corridor, collided with the blocks and table as they stood then (the trial's own
collision filter, rebuilt from the scenario in the log: with the filter on it never should), and
the first pick outcome after it (pickt, or a pick failure, erair or erpop; not tied to the ghost's
block, nor cut off at the next engagement). In exp-nofilter
the filter's verdicts were ignored, so its ghosts may collide; if they seldom do on this scene, the
filter cannot make much difference to pick failures, and the negative control cannot show one.

Then, for every pick outcome (pickt, erair, erpop) in every log: whether the gripper's closing
before it came with the assist at work (engaged within ASSISTED_WITHIN seconds before the close)
or by hand, and if by hand, whether a grasp ghost was on offer within OFFERED_WITHIN seconds
before it (in con none ever is), per condition.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from teleop_drake.assist.collision import make_collision_filter
from teleop_drake.assist.collision.types import CandidatePoses, blocks_and_table
from teleop_drake.assist.grasp import GraspPlanner
from teleop_drake.scenario import scenario_from_dict
from teleop_drake.sleep import quaternions_to_rotations
from teleop_drake.study.data.metrics import PAPER_FAILURES, write_csv
from teleop_drake.study.data.trial_log import read_trial_log

ASSISTED_WITHIN = 2.0  # s: a close this soon after the assist moved the hand is the assist's
OFFERED_WITHIN = 1.0  # s: a ghost on offer this soon before a close by hand was there to take
CLOSES = ("assisted", "by hand, ghost on offer", "by hand, no ghost")
PICK_OUTCOMES = ("pickt", *PAPER_FAILURES.pick)


def engagements(log_path: Path) -> list[dict]:
    log = read_trial_log(log_path)
    condition = trial_condition(log)
    scenario = scenario_from_dict(yaml.safe_load(log.metadata["scenario_yaml"]), str(log_path))
    planner = GraspPlanner(make_collision_filter("cpu"), scenario.assist.grasp)
    sizes = np.array([b["size"] for b in log.metadata["blocks"]], float)
    t = log.column("t")
    engaged = log.column("assist_engaged").astype(bool)
    kind = log.column("suggestion_kind")
    pose = log.column("suggestion_pose")
    poses = log.column("block_poses").reshape(len(t), len(sizes), 7)
    outcomes = [(e["t"], e["code"]) for e in log.events if e["code"] in PICK_OUTCOMES]
    rows = []
    for k in np.flatnonzero(engaged & ~np.r_[False, engaged[:-1]]):  # each engagement's first row
        if kind[k] != "grasp":
            continue
        planner.filter.set_scene(blocks_and_table(poses[k, :, :3], quaternions_to_rotations(poses[k, :, 3:]),
                                                   sizes / 2, scenario.table.size,
                                                   scenario.table.center_xy))
        R_WG = quaternions_to_rotations(pose[k, 3:][None])
        collides = bool(planner.filter.collides(CandidatePoses(R_WG, pose[k, :3][None]),
                                                planner.hand_with_corridor, ())[0])
        after = next((code for time, code in outcomes if time >= t[k]), None)
        rows.append({"trial": log_path.stem, "condition": condition, "t": float(t[k]),
                     "collides": collides, "outcome": after})
    return rows


def trial_condition(log) -> str:
    """The study condition of a log: exp-nofilter trials log the assist condition they ran, exp."""
    return "exp-nofilter" if "exp-nofilter" in log.path.stem else log.metadata["condition"]


def pick_outcomes(log_path: Path) -> list[dict]:
    """Every pick outcome of a log, with how the close before it came (one of CLOSES)."""
    log = read_trial_log(log_path)
    t = log.column("t")
    engaged = log.column("assist_engaged").astype(bool)
    closed = log.column("gripper_closed").astype(bool)
    offered = log.column("suggestion_kind") == "grasp"
    close_rows = np.flatnonzero(closed & ~np.r_[False, closed[:-1]])
    rows = []
    for event in log.events:
        if event["code"] not in PICK_OUTCOMES:
            continue
        before = close_rows[t[close_rows] <= event["t"] + 1e-9]
        if len(before) == 0:
            continue
        k = before[-1]
        if engaged[(t >= t[k] - ASSISTED_WITHIN) & (t <= t[k])].any():
            close = CLOSES[0]
        else:
            close = CLOSES[1] if offered[(t >= t[k] - OFFERED_WITHIN) & (t <= t[k])].any() else CLOSES[2]
        rows.append({"trial": log_path.stem, "condition": trial_condition(log), "t": float(event["t"]),
                     "outcome": event["code"], "close": close})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", type=Path)
    parser.add_argument("--csv", type=Path, help="the engagements, one row each")
    args = parser.parse_args(argv)
    # The simulated participants' trials (sim_pNN_...): the noise-free control's are left out.
    logs = sorted((args.study / "trials").glob("sim_p*.arrows"))
    if not logs:
        parser.error(f"no simulated participants' trial logs in {args.study / 'trials'}")
    rows = [row for path in logs if "_exp" in path.stem for row in engagements(path)]
    cells = defaultdict(list)
    for row in rows:
        cells[row["condition"], row["collides"]].append(row["outcome"])
    print(f"{len(rows)} engagements on a grasp ghost in the exp and exp-nofilter logs")
    print("| condition | ghost | engagements | then picked | then a pick failure |")
    print("| --- | --- | --- | --- | --- |")
    for (condition, collides), ends in sorted(cells.items()):
        picked = sum(e == "pickt" for e in ends)
        failed = sum(e in PAPER_FAILURES.pick for e in ends)
        print(f"| {condition} | {'colliding' if collides else 'free'} | {len(ends)} | {picked} | {failed} |")
    picks = defaultdict(list)
    for path in logs:
        for row in pick_outcomes(path):
            picks[row["condition"], CLOSES.index(row["close"])].append(row["outcome"])
    print(f"\nPick outcomes in {len(logs)} logs, by how the gripper's close came: the assist engaged "
          f"within {ASSISTED_WITHIN:g} s before it, or by hand with a grasp ghost on offer within "
          f"{OFFERED_WITHIN:g} s before it or without:")
    print("| condition | close | picks | erair | erpop | failed |")
    print("| --- | --- | --- | --- | --- | --- |")
    for (condition, close), ends in sorted(picks.items()):
        counts = [sum(e == code for e in ends) for code in PICK_OUTCOMES]
        print(f"| {condition} | {CLOSES[close]} | "
              + " | ".join(map(str, counts)) + f" | {sum(counts[1:]) / len(ends):.0%} |")
    if args.csv and rows:
        write_csv(rows, args.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
