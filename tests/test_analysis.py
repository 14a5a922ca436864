"""Study analysis: hand-computed summaries, Kaplan-Meier, the exact Poisson rate test, paired bootstrap
ratios, CSV round trip, plots and the report (whose EXP-vs-IMP sentence follows the data)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_drake.study.analysis.report import (
    compare,
    completion_curve,
    condition_summary,
    kaplan_meier,
    load_rows,
    main,
    pair_trials,
    pairwise_ratios,
    plot_completion,
    plot_failures,
    poisson_rate_test,
    read_metrics_csv,
    step_value,
    wilson_interval,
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
    assert wilson_interval(0, 4) == pytest.approx((0.0, 0.48989), abs=1e-5)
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
    # Kaplan-Meier: CON reaches half completed at 360 s; IMP at 300 s.
    assert s["con"]["km_median_time"] == 360.0 and s["imp"]["km_median_time"] == 300.0
    for c in s:  # bootstrap CIs bracket the mean
        for key in ("pick_failures", "place_failures", "assist_time"):
            lo, hi = s[c][key]["ci"]
            assert lo <= s[c][key]["mean"] <= hi
    assert s == condition_summary(ROWS + extra, n_boot=N_BOOT)  # deterministic for a seed


def test_kaplan_meier_hand_computed():
    # Completions at 2, 3, 5, 8; censored at 3 (same time as a completion: still at risk) and 7.
    times = [2, 3, 3, 5, 7, 8]
    done = [True, True, False, True, False, True]
    t, s = kaplan_meier(times, done)
    assert t.tolist() == [0, 2, 3, 5, 8]
    # 1; x 5/6 (6 at risk); x 4/5 (5 at risk at 3); x 2/3 (3 at risk at 5); x 0/1 (1 at risk at 8)
    assert s == pytest.approx([1, 5 / 6, 2 / 3, 4 / 9, 0])
    queries = [0, 1.9, 2, 2.5, 3, 4.9, 5, 7, 7.9, 8, 100]
    expected = [1, 1, 5 / 6, 5 / 6, 2 / 3, 2 / 3, 4 / 9, 4 / 9, 4 / 9, 0, 0]
    assert step_value(t, s, queries) == pytest.approx(expected)
    t_c, c = completion_curve(times, done)
    assert t_c.tolist() == t.tolist() and c == pytest.approx(1 - s)
    # No censoring: the empirical distribution function.
    t, s = kaplan_meier([1, 2, 2, 4], [True] * 4)
    assert t.tolist() == [0, 1, 2, 4] and s == pytest.approx([1, 0.75, 0.25, 0])
    # Nothing completed: survival stays 1.
    t, s = kaplan_meier([420, 420], [False, False])
    assert t.tolist() == [0] and s.tolist() == [1]


def test_poisson_rate_test_exact():
    # Equal exposure: 2 vs 8, Binomial(10, 1/2): P(K <= 2) + P(K >= 8) = 2 (1 + 10 + 45) / 1024.
    assert poisson_rate_test(2, 4, 8, 4) == pytest.approx(112 / 1024, rel=1e-12)
    assert poisson_rate_test(8, 4, 2, 4) == pytest.approx(112 / 1024, rel=1e-12)
    # Exposures 2 vs 4: Binomial(6, 1/3) at 0; outcomes no more likely: k = 0, 4, 5, 6 (in 729ths:
    # 64, 60, 12, 1; k = 1, 2, 3 have 192, 240, 160).
    assert poisson_rate_test(0, 2, 6, 4) == pytest.approx((64 + 60 + 12 + 1) / 729, rel=1e-12)
    assert poisson_rate_test(0, 1, 0, 1) == 1.0
    assert poisson_rate_test(5, 2, 5, 2) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        poisson_rate_test(1.5, 1, 2, 1)


def test_pairwise_ratios_hand_computed():
    r = pairwise_ratios(ROWS, "pick_failures", n_boot=N_BOOT)
    assert list(r)[:3] == [("exp", "imp"), ("exp", "con"), ("imp", "con")]  # the paper's table
    assert len(r) == 6
    ei = r[("exp", "imp")]
    assert ei["ratio"] == 0.5 and ei["mean_a"] == 1.0 and ei["mean_b"] == 2.0
    assert ei["paired"] and ei["pair_keys"] == ("config", "seed") and ei["n_pairs"] == 4
    # 4 vs 8 with 4 trials each: 2 P(K <= 4), K ~ Binomial(12, 1/2).
    assert ei["p"] == pytest.approx(2 * sum(math.comb(12, k) for k in range(5)) / 2**12)
    ec = r[("exp", "con")]
    assert ec["ratio"] == 0.25
    assert ec["p"] == pytest.approx(2 * sum(math.comb(20, k) for k in range(5)) / 2**20)
    # (B, A) is the reciprocal, from the same resamples.
    ie = r[("imp", "exp")]
    assert ie["ratio"] == 2.0 and ie["p"] == ei["p"]
    assert ie["ci"][0] == pytest.approx(1 / ei["ci"][1]) and ie["ci"][1] == pytest.approx(1 / ei["ci"][0])
    assert ei["ci"][0] <= 0.5 <= ei["ci"][1]
    # 4 pairs of which one has more EXP than IMP failures: not a clear difference.
    assert "no evidence of a difference" in compare(ei, "pick failures")
    assert pairwise_ratios(ROWS, "pick_failures", n_boot=N_BOOT) == r  # deterministic
    assert pairwise_ratios(ROWS, "pick_failures", n_boot=N_BOOT, seed=1)[("exp", "imp")]["ci"] != ei["ci"]


def test_paired_bootstrap():
    # EXP has exactly half IMP's failures in every matched pair, while trials differ a lot: every
    # paired resample has ratio 1/2; independent resampling does not.
    imp = [trial("imp", i, pick, 0) for i, pick in enumerate([2, 10, 4, 20, 6, 8])]
    exp = [trial("exp", i, pick // 2, 0) for i, pick in enumerate([2, 10, 4, 20, 6, 8])]
    paired = pairwise_ratios(imp + exp, "pick_failures", n_boot=N_BOOT)[("exp", "imp")]
    assert paired["paired"] and paired["ratio"] == 0.5
    assert paired["ci"] == pytest.approx((0.5, 0.5))
    unpaired_rows = [r | {"seed": None} for r in imp + exp]  # no seed: the trials cannot be matched
    unpaired = pairwise_ratios(unpaired_rows, "pick_failures", n_boot=N_BOOT)[("exp", "imp")]
    assert not unpaired["paired"] and unpaired["ratio"] == 0.5
    assert unpaired["ci"][0] < 0.4 and unpaired["ci"][1] > 0.6

    # Simulated: per-pair difficulty shared across conditions, true rate ratio EXP/IMP = 0.5.
    rng = np.random.default_rng(7)
    rows = []
    for i in range(60):
        difficulty = rng.gamma(2.0, 1.0)
        rows += [trial("imp", i, int(rng.poisson(2.0 * difficulty)), 0),
                 trial("exp", i, int(rng.poisson(1.0 * difficulty)), 0)]
    result = pairwise_ratios(rows, "pick_failures", n_boot=1000, seed=3)[("exp", "imp")]
    assert result["paired"] and result["n_pairs"] == 60
    assert result["ci"][0] < 0.5 < result["ci"][1]
    assert result["ci"][1] < 1 and result["p"] < 0.05
    assert pairwise_ratios(rows, "pick_failures", n_boot=1000, seed=3)[("exp", "imp")] == result


def test_pair_trials_keys():
    # A human study: participants do each condition once, on different configurations.
    human = [{"condition": c, "participant": str(p), "config": str(1 + (p + k) % 3), "seed": None}
             for p in range(3) for k, c in enumerate(("con", "imp", "exp"))]
    con = [r for r in human if r["condition"] == "con"]
    exp = [r for r in human if r["condition"] == "exp"]
    keys, pairs = pair_trials(con, exp)
    assert keys == ("participant",)
    assert all(con[i]["participant"] == exp[j]["participant"] for i, j in pairs) and len(pairs) == 3
    # Keys that repeat within a condition do not pair.
    repeated = [{"condition": "exp", "config": "1"}, {"condition": "exp", "config": "1"}]
    assert pair_trials(repeated, [{"condition": "imp", "config": "1"}] * 2) == (None, [])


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
    assert "Wilson" in text and "Poisson" in text and "paired on config, seed" in text

    text = write_report(flipped(rows), tmp_path / "flipped", "Flipped", n_boot=N_BOOT).read_text()
    assert "EXP has more pick failures than IMP" in text
    assert "EXP has fewer pick failures than IMP" not in text
    assert "Produced by" not in text


def test_compare_sentences():
    base = {"a": "exp", "b": "imp", "ratio": 0.6, "total_a": 6, "total_b": 10}
    assert compare(base | {"ci": (0.4, 0.9), "p": 0.01}).endswith("EXP has fewer pick failures than IMP.")
    assert compare(base | {"ci": (0.4, 0.9), "p": 0.01}).startswith(
        "EXP/IMP pick-failure ratio 0.60 [0.40, 0.90], p = 0.01")
    assert "no evidence of a difference" in compare(base | {"ci": (0.4, 1.2), "p": 0.3})
    assert "inconclusive" in compare(base | {"ci": (0.4, 0.9), "p": 0.2})
    none = {"ratio": math.nan, "ci": (math.nan, math.nan), "p": 1.0, "total_a": 0, "total_b": 0}
    assert "no pick failures at all" in compare(base | none)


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
