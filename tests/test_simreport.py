"""The synthetic study's report (analysis/simreport.py) on fake study directories (study.json as the
simstudy runner writes it, summary.csv rows with made-up failures): the main comparison leaves the
controls out, the negative control's sentence follows the data, a partial study says so, the sweep's
ordering check; and the sweep planner's variants (scripts/sensitivity_sweep.py), without simulating."""

from __future__ import annotations

import argparse
import difflib
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from script_modules import load_script

from teleop_drake.cli import main as cli_main
from teleop_drake.operators.person import SKILLS, Skill, parse_skill
from teleop_drake.study.analysis.report import read_metrics_csv, study_selection
from teleop_drake.study.analysis.simreport import (
    completeness,
    load_study,
    negative_control,
    ordering,
    ordering_text,
    shrink_sentence,
    write_simreport,
)
from teleop_drake.study.data.metrics import write_metrics_csv
from teleop_drake.study.runtime import simstudy

N_BOOT = 100
MAIN_RATES = {"con": 4.0, "imp": 2.5, "exp": 1.0}  # pick failures per trial; place a third


def _sweep_module():
    return load_script("sensitivity_sweep")


def row(trial: simstudy.SimTrial, pick: int, place: int, completed: bool = False) -> dict:
    """A summary row as `simstudy.trial_row` gives it, with made-up metrics."""
    return {"skill": trial.skill, "index": trial.index, "position": trial.position, "error": None,
            "file": f"trials/{trial.name}.arrows", "truncated": False,
            "duration": 300.0 if completed else 420.0,
            "completion": completed, "completion_time": 300.0 if completed else None, "pick_failures": pick,
            "place_failures": place, "assist_engagements": 0, "assist_time": 0.0,
            "participant": trial.participant_label, "condition": trial.condition, "config": trial.config,
            "seed": trial.seed, "trial": trial.name}


def make_study(directory: Path, nofilter_rate: float, participants: int = 12, drop: int = 0) -> Path:
    """A participant study with --controls: study.json from the runner's own planning, summary.csv
    rows with Poisson failures (EXP-NOFILTER at `nofilter_rate`, the noise-free operator none);
    the last `drop` planned trials not run yet."""
    parser = argparse.ArgumentParser()
    simstudy.add_arguments(parser)
    args = parser.parse_args(["--participants", str(participants), "--skill", "calibrated", "--controls",
                              "--out", str(directory)])
    trials, parameters = simstudy.plan_from_arguments(args)
    directory.mkdir(parents=True, exist_ok=True)
    simstudy.write_study_json(trials, directory, parameters)
    rng = np.random.default_rng(3)
    rows = []
    for t in trials[:len(trials) - drop]:
        if t.skill == simstudy.POSITIVE_CONTROL_SKILL:
            rows.append(row(t, 0, 0, completed=True))
            continue
        rate = nofilter_rate if t.condition == simstudy.NEGATIVE_CONTROL else MAIN_RATES[t.condition]
        rows.append(row(t, int(rng.poisson(rate)), int(rng.poisson(rate / 3))))
    write_metrics_csv(sorted(rows, key=lambda r: r["trial"]), directory / simstudy.SUMMARY_CSV)
    return directory


def make_sweep(directory: Path, flipped: str) -> Path:
    """The sweep's plan (sensitivity_sweep.plan) with fixed failures: CON 4, IMP 2, EXP 1 per trial,
    except the variant `flipped` (a parameter name x2), where EXP has the most."""
    trials, parameters = _sweep_module().plan()
    directory.mkdir(parents=True, exist_ok=True)
    simstudy.write_study_json(trials, directory, parameters)
    flip = next(v["skill"] for v in parameters["sweep"]["variants"]
                if v["parameter"] == flipped and v["factor"] == 2)
    picks = {"con": 4, "imp": 2, "exp": 1}
    rows = [row(t, 6 if t.skill == flip and t.condition == "exp" else picks[t.condition], 1) for t in trials]
    write_metrics_csv(rows, directory / simstudy.SUMMARY_CSV)
    return directory


def section(text: str, heading: str) -> str:
    start = text.index(heading)
    following = re.search(r"^## ", text[start + len(heading):], re.M)
    return text[start:start + len(heading) + following.start()] if following else text[start:]


def test_report_keeps_controls_out_of_the_main_comparison(tmp_path):
    study = make_study(tmp_path / "study", nofilter_rate=3.5)
    sweep = make_sweep(tmp_path / "sweep", flipped="patience")
    calibration = tmp_path / "cal" / "calibration.md"
    calibration.parent.mkdir()
    calibration.write_text("# Calibration of the synthetic operator on con\n\nChosen: `calibrated`.\n")
    calibration.with_suffix(".json").write_text(json.dumps({"chosen": "calibrated"}))
    path = write_simreport(study, tmp_path / "docs", calibration=calibration, sweep=sweep,
                           command="teleop-drake simreport study", n_boot=N_BOOT)
    text = path.read_text()
    assert text.startswith("# Synthetic user study: study\n")
    assert "Complete: all 54 planned trials are done (main study 36 of 36; negative control 12 of 12; " \
           "positive control 6 of 6)." in text

    main = section(text, "## Main comparison")
    assert "Rows analysed: skill `calibrated` in conditions CON, IMP, EXP" in main
    left_out = main.split("left out: ")[1].split("\n", 1)
    assert sorted(left_out[0].rstrip(".").split(", ")) == [
        "12 EXP-NOFILTER (skill `calibrated`)", "3 CON (skill `noise_free`)", "3 EXP (skill `noise_free`)"]
    assert "36 trials in 3 conditions (CON: 12, IMP: 12, EXP: 12)." in main
    assert "EXP-NOFILTER" not in left_out[1] and "noise_free" not in left_out[1]
    assert ".27 (.10, .75)" in main  # the paper beside
    assert (tmp_path / "docs" / "completion.png").is_file()

    controls = section(text, "## Controls")
    assert "EXP's pick-failure advantage over CON shrinks" in controls
    assert "advantage over CON does not shrink:" not in controls
    assert "| EXP-NOFILTER/CON |" in controls and "| EXP-NOFILTER/EXP |" in controls
    assert "Matched pairs" in controls and "exact sign test" in controls
    assert "noise-free 100% completed, 0 pick failures per trial; main study 0%" in controls

    cal = section(text, "## Calibration")
    assert "](../cal/calibration.md)" in cal and "### Calibration of the synthetic operator" in cal
    assert "skill of operators/person.py is the chosen `calibrated`." in cal

    sens = section(text, "## Sensitivity")
    assert "Sweep: Complete: all 36 planned trials are done." in sens
    assert "Main study's order by pick failures per trial: EXP < IMP < CON." in sens
    lines = [line for line in sens.splitlines() if line.startswith("| patience ×2 ")]
    assert len(lines) == 1 and lines[0].endswith("| IMP < CON < EXP | no |")
    assert "| perception_noise ×0.5 (" in sens and sens.count("| EXP < IMP < CON | yes |") == 5
    assert "is the main study's in 5 of 6 variants" in sens and "IMP and EXP below CON by pick " \
        "failures per trial in 5 of them." in sens
    assert lines[0].endswith("| no | IMP < CON < EXP | no |")
    pooled = [line for line in sens.splitlines() if line.startswith("| pick failures | EXP/CON |")]
    assert len(pooled) == 1 and "Pooled over the variants" in sens and "36 of the sweep's trials" in sens
    # CON 4 a trial and EXP 1 (6 in one variant): (5 × 1 + 6) / (6 × 4) pooled; the main study's beside.
    assert pooled[0].split(" | ")[2].startswith("0.46 [")

    assert "teleop-drake simstudy --participants 12 --skill calibrated --controls" in text
    assert "python scripts/sensitivity_sweep.py" in text and "`teleop-drake simreport study`" in text


def test_negative_control_sentence_follows_the_data(tmp_path):
    study = load_study(make_study(tmp_path / "study", nofilter_rate=0.5))
    control = negative_control(study.rows, study.main)
    pick = control.fits["pick_failures"].ratios
    exp_con, off_con = pick[("exp", "con")], pick[(simstudy.NEGATIVE_CONTROL, "con")]
    assert off_con.ratio < exp_con.ratio
    sentence = shrink_sentence(exp_con, off_con)
    assert "does not shrink" in sentence and "rigged" in sentence
    assert "shrinks" in shrink_sentence(off_con, exp_con)  # the other way round
    # A shrink that the direct filter-off/on ratio gives no evidence for is within the noise; one
    # it does (more pick failures with the filter off, CI above 1) is not.
    unsure = replace(exp_con, ratio=1.04, ci=(0.72, 1.48), p=0.85, p_adjusted=0.85)
    assert "within the noise: EXP-NOFILTER/EXP 1.04 [0.72, 1.48]" in shrink_sentence(off_con, exp_con, unsure)
    sure = replace(unsure, ratio=1.9, ci=(1.3, 2.8), p=0.001, p_adjusted=0.003)
    assert "within the noise" not in shrink_sentence(off_con, exp_con, sure)
    assert "no pick-failure advantage" in shrink_sentence(replace(exp_con, ratio=1.3), off_con)
    assert sum(control.signs["pick_failures"]) == 12 and control.unmatched == 0


def test_partial_study_is_marked(tmp_path):
    study = load_study(make_study(tmp_path / "study", nofilter_rate=3.5, drop=7))
    text = completeness(study)
    assert text.startswith("**Partial: 47 of 54 trials done**")
    assert "positive control 0 of 6" in text and "negative control 11 of 12" in text
    assert "0 failed, 7 not run yet" in text


def test_analyze_defaults_to_the_main_rows_of_a_simstudy(tmp_path, capsys):
    study = make_study(tmp_path / "study", nofilter_rate=3.5, participants=6)
    selection = study_selection(study)
    assert selection.skills == ("calibrated",) and selection.conditions == ("con", "imp", "exp")
    assert cli_main(["analyze", str(study), "--n-boot", "50"]) == 0
    text = (study / "analysis" / "report.md").read_text()
    assert ("Rows analysed: skill `calibrated` in conditions CON, IMP, EXP (the main study in "
            "study.json)") in text
    assert "18 trials in 3 conditions (CON: 6, IMP: 6, EXP: 6)." in text
    assert cli_main(["analyze", str(study), "--n-boot", "50", "--conditions", "con,exp-nofilter",
                     "--out", str(tmp_path / "nf")]) == 0
    text = (tmp_path / "nf" / "report.md").read_text()
    assert "12 trials in 2 conditions (CON: 6, EXP-NOFILTER: 6)" in text
    assert "--conditions con,exp-nofilter" in text
    capsys.readouterr()
    assert cli_main(["analyze", str(study), "--skill", "expert"]) == 2
    assert "no row of" in capsys.readouterr().err
    assert cli_main(["simreport", str(tmp_path / "nowhere")]) == 2
    assert "has no study.json" in capsys.readouterr().err


def test_ordering_with_ties():
    assert ordering_text(ordering({"con": 4.0, "imp": 2.0, "exp": 1.0})) == "EXP < IMP < CON"
    assert ordering_text(ordering({"con": 4.0, "imp": 1.0, "exp": 1.0})) == "IMP = EXP < CON"
    assert ordering({"con": 4.0, "imp": float("nan"), "exp": 1.0}) is None


def test_sweep_variants_follow_the_calibrated_skill(monkeypatch):
    sweep = _sweep_module()
    monkeypatch.setitem(SKILLS, "calibrated", Skill(perception_noise=0.01, velocity_noise=0.3, patience=5.0))
    variants = sweep.variants()
    assert [(v["parameter"], v["factor"]) for v in variants] == [
        (p, f) for p in ("perception_noise", "velocity_noise", "patience") for f in (0.5, 2.0)]
    assert [v["skill"] for v in variants[:2]] == ["calibrated,perception_noise=0.005",
                                                  "calibrated,perception_noise=0.02"]
    for v in variants:
        assert getattr(parse_skill(v["skill"]), v["parameter"]) == pytest.approx(v["value"])
    trials, parameters = sweep.plan()
    assert len(trials) == 6 * 3 * 2
    assert {(t.skill, t.condition, t.config) for t in trials} == {
        (v["skill"], c, k) for v in variants for c in ("con", "imp", "exp") for k in ("1", "2")}
    assert {t.time_limit for t in trials} == {240.0}
    assert parameters["sweep"]["calibrated"] == {"perception_noise": 0.01, "velocity_noise": 0.3,
                                                 "patience": 5.0}
    assert parameters["design"]["skills"] == [v["skill"] for v in variants]


def test_trials_ended_early_by_the_solver_are_named():
    from teleop_drake.study.analysis.simreport import SimStudy, ended_early

    planned = [{"name": n, "time_limit": 420.0} for n in ("short", "full", "completed", "failed")]
    rows = [{"trial": "short", "completion": False, "duration": 406.3, "error": None},
            {"trial": "full", "completion": False, "duration": 420.0, "error": None},
            {"trial": "completed", "completion": True, "duration": 204.0, "error": None},
            {"trial": "failed", "error": "RuntimeError: boom"}]
    study = SimStudy(Path("."), {}, planned, rows, None)
    sentence = ended_early(study)
    assert sentence.startswith("1 trial(s) ended before their time limit") and "`short`" in sentence
    assert "`full`" not in sentence and "`completed`" not in sentence
    assert ended_early(SimStudy(Path("."), {}, planned, rows[1:], None)) is None


def test_the_platform_each_trial_ran_on_is_reported_and_adjusted_for(tmp_path):
    """A study shared between two machines: the report tabulates each platform's trials and gives
    the main ratios adjusted for the platform beside the plain ones."""
    directory = make_study(tmp_path / "study", nofilter_rate=3.0)
    rows = read_metrics_csv(directory / simstudy.SUMMARY_CSV)
    for k, r in enumerate(rows):
        r["platform"] = "python 3.12.3, numpy 2.5.2, drake 1.51.1" if k % 2 else \
            "python 3.11.7, numpy 2.4.6, drake 1.51.1"
    write_metrics_csv(rows, directory / simstudy.SUMMARY_CSV)
    text = write_simreport(directory, tmp_path / "out", n_boot=N_BOOT).read_text()
    part = section(text, "## Where the trials ran")
    assert "ran on 2 platforms" in part and "python 3.11.7, numpy 2.4.6" in part
    assert "adjusted for the platform" in part and "could not be fitted" not in part
    assert part.count("| pick failures | ") == 3  # EXP/IMP, EXP/CON, IMP/CON

    for r in rows:
        r["platform"] = "python 3.11.7, numpy 2.4.6, drake 1.51.1"
    write_metrics_csv(rows, directory / simstudy.SUMMARY_CSV)
    text = write_simreport(directory, tmp_path / "out", n_boot=N_BOOT).read_text()
    assert "Every main trial ran on one platform: python 3.11.7" in section(text, "## Where the trials ran")


def test_the_committed_report_is_what_its_committed_data_give(tmp_path):
    """docs/simstudy/report.md, regenerated from the summaries committed beside it (the study's and
    the sweep's), is the committed text but for the lines that name directories: the figures the
    README quotes come from the data in git, by the code in git."""
    docs = Path(__file__).resolve().parent.parent / "docs" / "simstudy"
    path = write_simreport(docs, tmp_path, title="Synthetic user study: study",
                           calibration=docs / "calibration.md", sweep=docs / "sweep",
                           command="teleop-drake simreport out/study --out docs/simstudy --sweep out/sweep")

    def comparable(text: str) -> list[str]:
        body = text.split("\n## Reproduce", 1)[0].splitlines()
        return [line for line in body if not line.startswith("Fitted on con alone")]  # a relative link
    fresh, committed = comparable(path.read_text()), comparable((docs / "report.md").read_text())
    changed = "\n".join(difflib.unified_diff(committed, fresh, "committed", "regenerated", lineterm=""))
    assert fresh == committed, (f"docs/simstudy/report.md is not what its data give now; if the change "
                                f"is meant, regenerate it (Reproduce, its last line):\n{changed}")
