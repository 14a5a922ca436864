"""Calibrates the synthetic operator on con alone against the paper's con figures (7-minute trials:
4.22 pick failures and 1.22 place failures per trial), with a plain grid:

    .venv/bin/python scripts/calibrate_operator.py run OUT [--workers N] [--time-limit 300] [--scenario study]
    .venv/bin/python scripts/calibrate_operator.py fit OUT [--report docs/simstudy/calibration.md]

`run` runs con trials of the `intermediate` person at each point of the grids of rounds 1 to K
(`GRIDS`, perception noise x place noise x early closing; `--round K`, the last by default) on the
configurations, in the study's scene (the resumable simstudy runner: the trials of rounds already
run are kept, and run it again to finish). A later round is centred where the fit of the earlier
ones points.
`fit` fits Poisson GLMs of each trial's pick and place failures, the trial's duration as exposure,
on the varied parameters (statsmodels), over the trials of every round, takes the grid point of
any round whose fitted 7-minute rates are nearest the paper's (squared log ratio, pick and place
weighted alike), and refines it within the box of all the rounds on the fitted models (scipy's
L-BFGS-B), rounded to two significant digits. imp and
exp are never run here: their predictions come from the study with the chosen skill, unchanged.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

from teleop_drake.operators.person import parse_skill
from teleop_drake.study.runtime.simstudy import plan_trials, run_study

BASE_SKILL = "intermediate"
# The grid: each parameter's levels (one level: held there). Perception noise misplaces grasps,
# place noise placements (where it believes the tower's top is); early closing closes (or opens)
# where it is once patience is spent. The other parameters stay at the intermediate person's.
# Round 1 brackets the choice of the calibration before this one (8.7 mm, 6 mm, 0.22; its place
# noise was at the top of its grid). Its fit put the best point at a corner (12 mm, 4 mm, 0.35;
# 3.45 pick and 2.94 place failures fitted): most place failures were blocks let go of 10 to 25 mm
# off the tower's centre, which place noise and a hasty person's doubled tolerance make. Round 2
# goes toward more perception noise and less place noise and haste.
GRIDS = ({"perception_noise": (0.006, 0.012), "place_noise": (0.004, 0.010), "early_close": (0.1, 0.35)},
         {"perception_noise": (0.012, 0.020), "place_noise": (0.0015, 0.004), "early_close": (0.05, 0.2)})
PARAMETERS = tuple(GRIDS[0])
CONFIGS = ("1", "2", "3")
SCENARIO = "study"  # the study's scenario (models/scenarios/study.yaml): calibrated where it is run
TRIAL_S = 420.0  # the paper's trials
PAPER_CON = {"pick_failures": 4.22, "place_failures": 1.22}  # per 7-minute trial


def levels(name: str) -> list[float]:
    """Every level of parameter `name` over all the rounds."""
    return [value for g in GRIDS for value in g[name]]


def skill_spec(**values: float) -> str:
    return ",".join([BASE_SKILL, *(f"{name}={value:g}" for name, value in values.items())])


def grid(rounds: int = len(GRIDS)) -> list[str]:
    """The skill specs of rounds 1 to `rounds`, in order."""
    return [skill_spec(**dict(zip(g, values)))
            for g in GRIDS[:rounds] for values in itertools.product(*g.values())]


def run(out: Path, workers: int, time_limit: float, trials: int, configs=CONFIGS,
        scenario: str = SCENARIO, rounds: int = len(GRIDS)) -> None:
    plan = plan_trials(trials, conditions=("con",), configs=configs, skills=grid(rounds),
                       time_limit=time_limit, scenario=scenario)
    run_study(plan, out, workers=workers,
              parameters={"calibration": "con only", "rounds": rounds, "grid": grid(rounds)})


def _parameters(spec: str) -> dict[str, float]:
    """The grid parameters' values of a skill spec, as the operator reads it."""
    skill = parse_skill(spec)
    return {name: float(getattr(skill, name)) for name in PARAMETERS}


def fit(out: Path) -> dict:
    import pandas as pd
    import statsmodels.api as sm
    import statsmodels.formula.api as smf

    rows = pd.read_csv(out / "summary.csv", dtype={"config": str})
    rows = rows[rows["error"].isna() & (rows["condition"] == "con")].copy()
    params = pd.DataFrame([_parameters(s) for s in rows["skill"]], index=rows.index)
    rows = rows.join(params)
    candidates = pd.DataFrame([_parameters(s) for s in grid()])
    fitted, models = {}, {}
    for metric in PAPER_CON:
        if rows[metric].sum() == 0:  # no failure at all: nothing to fit (a smoke run)
            fitted[metric] = pd.Series(np.zeros(len(candidates)))
            continue
        varied = [name for name in PARAMETERS if len(set(levels(name))) > 1]
        model = smf.glm(f"{metric} ~ {' + '.join(varied)}", rows,
                        family=sm.families.Poisson(), exposure=rows["duration"]).fit()
        models[metric] = model
        fitted[metric] = model.predict(candidates, exposure=np.full(len(candidates), TRIAL_S))
    loss = sum(np.log(np.maximum(fitted[m], 1e-3) / PAPER_CON[m]) ** 2 for m in PAPER_CON)
    best = int(np.argmin(loss.to_numpy()))
    refined = _refine(models, candidates.iloc[best])
    observed = rows.groupby("skill").apply(
        lambda g: pd.Series({m: g[m].sum() / g["duration"].sum() * TRIAL_S for m in PAPER_CON}
                            | {"trials": len(g), "minutes": g["duration"].sum() / 60}),
        include_groups=False)
    return {"chosen": refined["skill"], "best_grid_point": grid()[best], "refined": refined,
            "trials": int(len(rows)),
            "grid": [{"skill": s, **{f"fitted_{m}": float(fitted[m].iloc[i]) for m in PAPER_CON},
                      "loss": float(loss.iloc[i]),
                      **({f"observed_{k}": float(v) for k, v in observed.loc[s].items()}
                         if s in observed.index else {})}
                     for i, s in enumerate(grid())],
            "models": {m: {k: float(v) for k, v in model.params.items()} for m, model in models.items()}}


def _refine(models: dict, start) -> dict:
    """The parameters within the grid's box that minimise the loss on the fitted models, from the
    best grid point; rounded to two significant digits, with the fitted rates there."""
    import pandas as pd
    from scipy.optimize import minimize

    names = list(start.index)

    def rates(x) -> dict[str, float]:
        frame = pd.DataFrame([dict(zip(names, x))])
        return {m: float(model.predict(frame, exposure=np.array([TRIAL_S])).iloc[0])
                for m, model in models.items()}

    def loss(x) -> float:
        return sum(np.log(max(r, 1e-3) / PAPER_CON[m]) ** 2 for m, r in rates(x).items())

    box = [(min(levels(n)), max(levels(n))) for n in names]
    x = minimize(loss, start.to_numpy(float), bounds=box, method="L-BFGS-B").x
    x = np.array([float(f"{v:.2g}") for v in x])
    return {"skill": skill_spec(**dict(zip(names, x))), "loss": float(loss(x)),
            **{f"fitted_{m}": r for m, r in rates(x).items()}}


def report(result: dict, command: str) -> str:
    lines = ["# Calibration of the synthetic operator on con", "",
             f"Produced by `{command}` from {result['trials']} con trials.", "",
             f"Chosen: `{result['chosen']}` (the `calibrated` skill in operators/person.py): the best "
             f"grid point, `{result['best_grid_point']}`, refined within the grid's box on the fitted "
             f"models, where they give {result['refined']['fitted_pick_failures']:.2f} pick and "
             f"{result['refined']['fitted_place_failures']:.2f} place failures per 7-minute trial "
             f"(loss {result['refined']['loss']:.3f}).", "",
             "Fitted failures per 7-minute con trial (Poisson GLM on the varied parameters, the trial's "
             "duration as exposure), and what the trials at each grid point showed:", "",
             "| skill | fitted pick | fitted place | observed pick | observed place | trials | loss |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for g in result["grid"]:
        nan = float("nan")
        lines.append(f"| `{g['skill']}` | {g['fitted_pick_failures']:.2f} | "
                     f"{g['fitted_place_failures']:.2f} | {g.get('observed_pick_failures', nan):.2f} | "
                     f"{g.get('observed_place_failures', nan):.2f} | "
                     f"{g.get('observed_trials', 0):.0f} | {g['loss']:.3f} |")
    lines += ["", f"The paper's con: {PAPER_CON['pick_failures']} pick and "
              f"{PAPER_CON['place_failures']} place failures per trial.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--time-limit", type=float, default=300.0)
    r.add_argument("--trials", type=int, default=1, help="per (grid point, config)")
    r.add_argument("--configs", default=",".join(CONFIGS))
    r.add_argument("--scenario", default=SCENARIO)
    r.add_argument("--round", type=int, default=len(GRIDS), choices=range(1, len(GRIDS) + 1),
                   help="run the grids of rounds 1 to this one (default: all)")
    f = sub.add_parser("fit")
    f.add_argument("out", type=Path)
    f.add_argument("--report", type=Path)
    args = parser.parse_args(argv)
    if args.command == "run":
        run(args.out, args.workers, args.time_limit, args.trials, args.configs.split(","),
            args.scenario, args.round)
        return 0
    result = fit(args.out)
    print(json.dumps(result, indent=1))
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(report(result, "python " + " ".join(sys.argv)))
        (args.report.with_suffix(".json")).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
