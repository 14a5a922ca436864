"""Study analysis: hand-computed summaries, the failure models as the report uses them, CSV round trip,
plots and the report (whose EXP-vs-IMP sentence follows the data, beside the paper's numbers). The
models themselves: tests/test_models.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_drake.study.analysis.models import RateRatio
from teleop_drake.study.analysis.report import (
    PAPER_FAILURE_COUNTS,
    compare,
    condition_summary,
    failure_models,
    load_rows,
    main,
    plot_completion,
    plot_failures,
    read_metrics_csv,
    write_report,
)
from teleop_drake.study.data.metrics import write_metrics_csv
from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
N_BOOT = 300


def trial(condition, i, pick, place, time=None, duration=420.0, assists=0, assist_time=0.0, **extra):
    """A metrics row; trial i of a condition has config 1 + i % 2 and seed i // 2 (pairs across
    conditions)."""
    return {"file": f"{condition}_{i}.arrows", "truncated": False, "participant": "none",
            "condition": condition, "config": str(1 + i % 2), "seed": i // 2, "trial": "trial",
            "duration": time if time is not None else duration, "completion": time is not None,
            "completion_time": time, "pick_failures": pick, "place_failures": place,
            "assist_engagements": assists, "assist_time": assist_time} | extra


# 3 conditions x 4 trials. Totals: pick CON 16, IMP 8, EXP 4; place CON 4, IMP 2, EXP 1.
ROWS = [
    trial("con", 0, 4, 1, time=300.0), trial("con", 1, 5, 2), trial("con", 2, 3, 1),
    trial("con", 3, 4, 0, time=360.0),
    trial("imp", 0, 2, 1, time=240.0, assists=3, assist_time=10.0),
    trial("imp", 1, 3, 0, time=300.0, assists=2, assist_time=6.0),
    trial("imp", 2, 2, 1, assists=4, assist_time=20.0),
    trial("imp", 3, 1, 0, time=330.0, assists=3, assist_time=8.0),
    trial("exp", 0, 1, 0, time=200.0, assists=2, assist_time=5.0, count_tower=2),
    trial("exp", 1, 1, 1, time=250.0, assists=2, assist_time=5.0, count_tower=2),
    trial("exp", 2, 0, 0, time=280.0, assists=1, assist_time=2.0, count_tower=2),
    trial("exp", 3, 2, 0, duration=400.0, assists=3, assist_time=8.0, count_tower=1),
]


def test_condition_summary_hand_computed():
    extra = [{"condition": "exp", "error": "simulation diverged", "trial": "trial"},
             trial("imp", 9, 50, 50, trial="1-warmup")]  # excluded: an error, a warm-up
    s = condition_summary(ROWS + extra, n_boot=N_BOOT)
    assert list(s) == ["con", "imp", "exp"]
    assert [s[c]["trials"] for c in s] == [4, 4, 4]
    assert s["exp"]["errors"] == 1 and s["imp"]["warmups"] == 1 and s["con"]["errors"] == 0
    assert [s[c]["completion_rate"] for c in s] == [0.5, 0.75, 0.75]
    lo, hi = s["con"]["completion_rate_ci"]  # Wilson 2/4
    assert lo == pytest.approx(0.15004, abs=1e-5) and hi == pytest.approx(0.84996, abs=1e-5)
    assert s["imp"]["completion_rate_ci"] == pytest.approx((0.30064, 0.95441), abs=1e-5)
    assert [s[c]["pick_failures"]["mean"] for c in s] == [4.0, 2.0, 1.0]
    assert [s[c]["place_failures"]["mean"] for c in s] == [1.0, 0.5, 0.25]
    assert [s[c]["pick_failures"]["total"] for c in s] == [16, 8, 4]
    assert s["con"]["pick_failures"]["se"] == pytest.approx(math.sqrt(2 / 3) / 2)  # sd of 4,5,3,4 / 2
    assert [s[c]["assist_engagements"]["mean"] for c in s] == [0.0, 3.0, 2.0]
    assert s["imp"]["assist_time"]["mean"] == 11.0
    assert [s[c]["completion_time"]["median"] for c in s] == [330.0, 300.0, 250.0]
    assert s["imp"]["completion_time"]["mean"] == pytest.approx(290.0)
    # count_tower appears only in the rows where towers occurred; elsewhere it is 0.
    assert [s[c]["towers"]["mean"] for c in s] == [0.0, 0.0, 1.75]
    # Kaplan-Meier: CON reaches half completed at 360 s; IMP at 300 s; EXP's upper bound is not reached.
    assert s["con"]["km_median_time"] == 360.0 and s["imp"]["km_median_time"] == 300.0
    assert s["exp"]["km_median_time"] == 250.0 and s["exp"]["km_median_ci"][1] is None
    for c in s:  # bootstrap CIs bracket the mean
        for key in ("pick_failures", "place_failures", "assist_time"):
            lo, hi = s[c][key]["ci"]
            assert lo <= s[c][key]["mean"] <= hi
    assert s == condition_summary(ROWS + extra, n_boot=N_BOOT)  # deterministic for a seed


def test_failure_models_of_the_report():
    fits = failure_models(ROWS)
    pick = fits["pick_failures"]
    assert list(pick.ratios) == [("exp", "imp"), ("exp", "con"), ("imp", "con")]  # the paper's table
    # One participant ("none"): a Poisson GLM, config its only other term (no position column).
    assert pick.model == "GLM" and pick.terms == ("config",)
    assert any("no order term" in note for note in pick.notes)
    ei = pick.ratios[("exp", "imp")]
    # Balanced configs, no interaction: the GLM's ratio is the ratio of the totals, 4 / 8.
    assert ei.ratio == pytest.approx(0.5) and ei.ci[0] < 0.5 < ei.ci[1]
    assert (ei.total_a, ei.total_b) == (4, 8) and ei.method == "model"
    assert pick.means["con"].mean == pytest.approx(4.0, rel=0.05)
    # Place failures: the same model; p-values Holm-adjusted (never below the raw ones).
    place = fits["place_failures"]
    assert all(r.p_adjusted >= r.p for r in place.ratios.values())
    assert failure_models(ROWS) == fits  # deterministic
    assert failure_models([r for r in ROWS if r["condition"] == "con"]) == {}


def test_csv_round_trip_and_directory_sources(tmp_path):
    write_metrics_csv(ROWS, tmp_path / "summary.csv")
    back = read_metrics_csv(tmp_path / "summary.csv")
    assert len(back) == len(ROWS)
    for original, read in zip(ROWS, back):
        assert read == {"count_tower": None} | original
    assert back[0]["config"] == "1" and back[0]["seed"] == 0 and back[1]["completion_time"] is None
    assert back[0]["completion"] is True and isinstance(back[0]["duration"], float)
    assert load_rows(tmp_path) == back  # a directory with summary.csv

    logs = tmp_path / "logs"
    logs.mkdir()
    logged = (("a", "exp", [{"t": 1.0, "code": "erair"}, {"t": 2.0, "code": "success"}]),
              ("b", "con", [{"t": 1.0, "code": "erfal"}]))
    for name, condition, events in logged:
        metadata = {"participant": "p", "condition": condition, "config": "1", "seed": None, "trial": "t"}
        with TrialLogWriter(logs / f"{name}.arrows", metadata) as writer:
            for i in range(7):
                now = [e for e in events if e["t"] == 0.5 * i]
                writer.write_row({"t": 0.5 * i, "events": encode_events(now)})
    rows = load_rows(logs)  # no summary.csv: the trial logs
    assert [(r["condition"], r["pick_failures"], r["place_failures"], r["completion"]) for r in rows] == [
        ("exp", 1, 0, True), ("con", 0, 1, False)]


def test_plots_are_pngs(tmp_path):
    for plot in (plot_completion, plot_failures):
        path = plot(ROWS, tmp_path / f"{plot.__name__}.png")
        assert path.read_bytes()[:8] == PNG_MAGIC


def flipped(rows):
    swap = {"exp": "imp", "imp": "exp"}
    return [r | {"condition": swap.get(r["condition"], r["condition"])} for r in rows]


def test_report(tmp_path):
    # 8 trials a condition: EXP 0-1 pick failures, IMP 4-6, CON 3-5.
    rows = [trial("exp", i, i % 2, 0, time=200.0 + 10 * i) for i in range(8)]
    rows += [trial("imp", i, 4 + i % 3, i % 2, time=250.0 + 10 * i if i % 4 else None) for i in range(8)]
    rows += [trial("con", i, 3 + i % 3, 1) for i in range(8)]
    rows.append({"condition": "con", "error": "crashed", "file": "x.arrows"})
    path = write_report(rows, tmp_path / "out", "Test study", command="teleop-drake analyze d", n_boot=N_BOOT)
    text = path.read_text()
    assert path.name == "report.md"
    assert "# Test study" in text and "`teleop-drake analyze d`" in text
    for condition in ("CON", "IMP", "EXP"):
        assert f"| {condition} |" in text
    for png in ("completion.png", "failures.png"):
        assert f"]({png})" in text
        assert (tmp_path / "out" / png).read_bytes()[:8] == PNG_MAGIC
    assert "1 with an error" in text and "crashed" in text
    assert "EXP has fewer pick failures than IMP" in text
    assert "EXP has fewer pick failures than CON" in text
    assert "Wilson" in text and "Poisson GEE" in text and "lifelines" in text and "Holm" in text
    # The paper's Table "Failure Counts" beside the study's numbers.
    assert "| EXP/IMP |" in text and ".46 (.23, .91) | .028 |" in text and "4.22 (1.15)" in text
    assert ".93 (.38, 2.29) | .980 |" in text
    assert PAPER_FAILURE_COUNTS["place_failures"]["means"]["con"] == (1.22, 0.30)
    assert "no order term" in text and "Log-rank test across conditions" in text

    text = write_report(flipped(rows), tmp_path / "flipped", "Flipped", n_boot=N_BOOT).read_text()
    assert "EXP has more pick failures than IMP" in text
    assert "EXP has fewer pick failures than IMP" not in text
    assert "Produced by" not in text


def test_report_of_a_participant_study(tmp_path):
    # 12 simulated participants, each doing the three conditions in a rotating order (position 1..3)
    # on rotating configurations: the GEE with order and configuration, and the GLMM check.
    rng = np.random.default_rng(2)
    rows = []
    for p in range(12):
        effect = rng.normal(0, 0.4)
        for k in range(3):
            condition = ("con", "imp", "exp")[(p + k) % 3]
            rate = {"con": 4.0, "imp": 2.5, "exp": 1.0}[condition] * math.exp(effect)
            rows.append(trial(condition, p, int(rng.poisson(rate)), int(rng.poisson(rate / 3)),
                              time=300.0 + k, participant=f"sim-{p:02d}", position=k + 1,
                              config=str(1 + (p // 3 + k) % 3)))
    text = write_report(rows, tmp_path, "Participants", n_boot=N_BOOT).read_text()
    assert "GEE (condition + order + configuration; exchangeable within 12 participants)" in text
    pick = text[text.index("### Pick failures"):text.index("### Place failures")]
    exp_imp = next(line for line in pick.splitlines() if line.startswith("| EXP/IMP |"))
    cells = [c.strip() for c in exp_imp.strip("|").split("|")]
    assert cells[5] == "GEE" and cells[6] != "-" and cells[7:] == [".46 (.23, .91)", ".028"]


def test_compare_sentences():
    def ratio(ci, p, total_a=6, total_b=10, value=0.6):
        return RateRatio("exp", "imp", value, ci, p, p, "model", total_a, total_b)
    assert compare(ratio((0.4, 0.9), 0.01)).endswith("EXP has fewer pick failures than IMP.")
    assert compare(ratio((0.4, 0.9), 0.01)).startswith(
        "EXP/IMP pick-failure ratio 0.60 [0.40, 0.90], p = 0.010")
    assert "no evidence of a difference" in compare(ratio((0.4, 1.2), 0.3))
    assert "inconclusive" in compare(ratio((0.4, 0.9), 0.2))
    assert "no pick failures at all" in compare(ratio((0.0, math.inf), 1.0, 0, 0, math.nan))


def test_analyze_command(tmp_path, capsys):
    """`teleop-drake analyze` is a real subcommand of the CLI; its errors name the fix, as one
    line from the CLI (exit 2), as UsageError from `run`, as a usage error from the module's main."""
    import argparse

    from teleop_drake.cli import main as cli_main
    from teleop_drake.errors import UsageError
    from teleop_drake.study.analysis.report import add_arguments, run

    def parse(*argv):
        parser = argparse.ArgumentParser()
        add_arguments(parser)
        return parser.parse_args(argv)

    study = tmp_path / "study"
    study.mkdir()
    write_metrics_csv(ROWS, study / "summary.csv")
    assert cli_main(["analyze", str(study), "--n-boot", "100", "--title", "CLI"]) == 0
    out = capsys.readouterr().out
    assert "completion rate" in out and "EXP" in out and "CON" in out
    report = study / "analysis" / "report.md"
    assert report.exists() and report.read_text().startswith("# CLI")
    assert f"`teleop-drake analyze {study} --title CLI --n-boot 100`" in report.read_text()
    assert (study / "analysis" / "completion.png").exists()
    assert main([str(study), "--out", str(tmp_path / "elsewhere"), "--n-boot", "50"]) == 0
    assert (tmp_path / "elsewhere" / "report.md").exists()

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UsageError, match="no trials in .*summary.csv or \\*.arrows"):
        run(parse(str(empty)))
    with pytest.raises(UsageError, match="does not exist"):
        run(parse(str(tmp_path / "missing")))
    capsys.readouterr()
    assert cli_main(["analyze", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "no trials in" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as exit_info:
        main([str(study), "--n-boot", "0"])
    assert exit_info.value.code == 2
    assert "--n-boot must be at least 1" in capsys.readouterr().err
