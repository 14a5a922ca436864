"""The sensitivity sweep of the synthetic study: does the ordering of the conditions hold when the
calibrated operator is noisier, steadier or more or less patient?

    .venv/bin/python scripts/sensitivity_sweep.py OUT [--workers N] [--time-limit 240] [--dry-run]

Variants of the `calibrated` skill: perception_noise, velocity_noise and patience, each ×0.5 and
×2 of its calibrated value, read from operators/person.py's SKILLS["calibrated"] when the sweep is
planned (so a new calibration gives a new sweep). con, imp and exp on configurations 1 and 2, one
trial per cell (the simstudy cell design: the same simulated person in every condition of a
configuration), run with the resumable simstudy runner: run it again to finish. study.json records
each variant (parameter, factor, value) for `teleop-drake simreport --sweep OUT`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from teleop_drake.operators.person import SKILLS
from teleop_drake.study.runtime.simstudy import SimTrial, parse_shard, plan_trials, run_study

BASE_SKILL = "calibrated"
PARAMETERS = ("perception_noise", "velocity_noise", "patience")
FACTORS = (0.5, 2.0)
CONDITIONS = ("con", "imp", "exp")
CONFIGS = ("1", "2")
TRIALS_PER_CELL = 1
SCENARIO = "study"  # the study's scene (models/scenarios/study.yaml)


def variants(base: str = BASE_SKILL) -> list[dict]:
    """Each swept parameter × factor of `base`'s current value: {skill (the spec), parameter,
    factor, value}, in PARAMETERS then FACTORS order."""
    skill = SKILLS[base]
    out = []
    for parameter in PARAMETERS:
        for factor in FACTORS:
            value = getattr(skill, parameter) * factor
            out.append({"skill": f"{base},{parameter}={value:g}", "parameter": parameter,
                        "factor": factor, "value": value})
    return out


def plan(time_limit: float = 240.0, base_seed: int = 0) -> tuple[list[SimTrial], dict]:
    """The sweep's trials and its parameters for study.json (the simstudy cell design's keys, and
    the variants)."""
    swept = variants()
    skills = [v["skill"] for v in swept]
    trials = plan_trials(TRIALS_PER_CELL, CONDITIONS, CONFIGS, skills, base_seed, time_limit, SCENARIO)
    calibrated = {p: getattr(SKILLS[BASE_SKILL], p) for p in PARAMETERS}
    parameters = {"design": {"kind": "cells", "trials_per_cell": TRIALS_PER_CELL,
                             "conditions": list(CONDITIONS), "configs": list(CONFIGS), "skills": skills},
                  "sweep": {"base_skill": BASE_SKILL, "calibrated": calibrated, "variants": swept},
                  "base_seed": base_seed, "time_limit": time_limit, "scenario": SCENARIO, "device": "cpu"}
    return trials, parameters


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="the sweep's directory (resumable)")
    parser.add_argument("--workers", type=int, default=1, help="parallel trials (default 1)")
    parser.add_argument("--time-limit", type=float, default=240.0,
                        help="simulated seconds per trial (default 240)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the simulated people (default 0)")
    parser.add_argument("--shard", type=parse_shard, default=None, metavar="K[,K...]/N",
                        help="run only the trials whose place in the plan is K (or any of the Ks) modulo N, "
                        "as simstudy's")
    parser.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    if args.time_limit <= 0:
        parser.error("--time-limit must be positive")
    trials, parameters = plan(args.time_limit, args.seed)
    if args.dry_run:
        for v in parameters["sweep"]["variants"]:
            print(f"{v['parameter']} x{v['factor']:g}: {v['skill']}")
        for t in trials:
            print(f"{t.name}  {t.condition} c{t.config} {t.skill} {t.time_limit:g} s")
        print(f"{len(trials)} trials into {args.out}", file=sys.stderr)
        return 0
    rows = run_study(trials, args.out, workers=args.workers, parameters=parameters, shard=args.shard)
    failed = [r for r in rows if r.get("error")]
    print(f"{len(rows) - len(failed)}/{len(trials)} trials done; summary in {args.out / 'summary.csv'}",
          file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
