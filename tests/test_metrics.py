"""Per-trial metrics: hand-checked counts and assist times, CSV output, and metrics of written logs."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from teleop_drake.study.data.metrics import (
    COLUMNS,
    PAPER_FAILURES,
    FailureCodes,
    format_metrics_table,
    metrics_for_logs,
    trial_metrics,
    write_metrics_csv,
)
from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events

EVENTS = [
    {"t": 1.0, "code": "suggestion"},
    {"t": 2.0, "code": "assist_on"},
    {"t": 3.0, "code": "erair"},
    {"t": 4.5, "code": "assist_off"},  # engaged 2.5 s
    {"t": 5.0, "code": "pickt", "block": "blue_1"},
    {"t": 6.0, "code": "erpop"},
    {"t": 7.0, "code": "picko", "block": "pink_2"},
    {"t": 8.0, "code": "release"},
    {"t": 8.5, "code": "erpmi"},
    {"t": 9.0, "code": "pickt", "block": "blue_2"},
    {"t": 10.0, "code": "assist_on"},
    {"t": 11.0, "code": "snap"},
    {"t": 11.5, "code": "assist_off"},  # engaged 1.5 s
    {"t": 12.0, "code": "erfal"},
    {"t": 13.0, "code": "erkno"},
    {"t": 14.0, "code": "ercon"},
    {"t": 15.0, "code": "place"},
    {"t": 16.0, "code": "success"},
    {"t": 18.0, "code": "assist_on"},  # never switched off: engaged to the trial end, 2 s
    {"t": 19.0, "code": "blue2"},  # a milestone code outside CODES
]
METADATA = {"participant": "P01", "condition": "EXP", "config": "1", "seed": 3, "trial": 2, "other": "x"}


def test_hand_checked_metrics():
    m = trial_metrics(EVENTS, METADATA, duration=20.0)
    assert m["completion"] is True and m["completion_time"] == 16.0
    assert m["picks"] == 3 and m["places"] == 1
    assert m["pick_failures"] == 2  # erair + erpop
    assert m["place_failures"] == 2  # erfal + erpmi; erkno and ercon are not place failures
    assert m["assist_engagements"] == 3
    assert m["assist_time"] == pytest.approx(2.5 + 1.5 + 2.0)
    assert m["mean_assist_duration"] == pytest.approx(2.0)
    assert m["count_erkno"] == m["count_ercon"] == m["count_snap"] == m["count_suggestion"] == 1
    assert m["count_pickt"] == 2 and m["count_drop"] == 0 and m["count_timeout"] == 0
    assert m["count_blue2"] == 1
    assert {k: m[k] for k in ("participant", "condition", "config", "seed", "trial")} == {
        "participant": "P01", "condition": "EXP", "config": "1", "seed": 3, "trial": 2}
    assert "other" not in m and m["duration"] == 20.0
    # The events' list order does not matter, only their t.
    assert trial_metrics(EVENTS[::-1], METADATA, 20.0)["assist_time"] == pytest.approx(6.0)


def test_failures_per_attempt_and_per_minute_with_their_codes_named():
    m = trial_metrics(EVENTS, METADATA, duration=30.0)
    assert (m["pick_failure_codes"], m["place_failure_codes"]) == ("erair+erpop", "erfal+erpmi")
    assert m["attempts"] == 3 + 2 and m["placements"] == 1 + 2
    assert m["pick_failures_per_attempt"] == pytest.approx(2 / 5)
    assert m["place_failures_per_placement"] == pytest.approx(2 / 3)
    assert m["pick_failures_per_minute"] == pytest.approx(2 / 0.5)  # 30 s
    assert m["place_failures_per_minute"] == pytest.approx(2 / 0.5)
    assert trial_metrics(EVENTS, METADATA, 30.0, PAPER_FAILURES) == m  # the default
    empty = trial_metrics([], {}, duration=0.0)
    assert empty["pick_failures_per_attempt"] is None and empty["place_failures_per_minute"] is None


def test_the_failure_formula_is_a_parameter():
    # ercon counted as a pick failure, erkno as a place failure (a choice, not the paper's).
    wider = FailureCodes(pick=("erair", "erpop", "ercon"), place=("erfal", "erpmi", "erkno"))
    m = trial_metrics(EVENTS, METADATA, duration=20.0, failures=wider)
    assert m["pick_failures"] == 3 and m["place_failures"] == 3
    assert m["pick_failure_codes"] == "erair+erpop+ercon" and m["attempts"] == 6
    # A drop flagged erbut counts as an erbut too, so a formula may name it.
    events = [{"t": 1.0, "code": "drop", "erbut": True}, {"t": 2.0, "code": "drop"}]
    m = trial_metrics(events, {}, 10.0, FailureCodes(pick=("erbut",), place=()))
    assert m["count_drop"] == 2 and m["count_erbut"] == 1 and m["pick_failures"] == 1
    assert m["place_failure_codes"] == "" and m["place_failures"] == 0


def test_failed_trial_without_assistance():
    m = trial_metrics([{"t": 3.0, "code": "drop"}, {"t": 420.0, "code": "timeout"}], {}, duration=420.0)
    assert m["completion"] is False and m["completion_time"] is None
    assert m["assist_engagements"] == 0 and m["assist_time"] == 0 and m["mean_assist_duration"] is None
    assert "participant" not in m


def test_repeated_assist_on_starts_a_new_engagement():
    events = [{"t": 1.0, "code": "assist_on"}, {"t": 2.0, "code": "assist_on"},
              {"t": 4.0, "code": "assist_off"}, {"t": 5.0, "code": "assist_off"}]
    m = trial_metrics(events, {}, duration=10.0)
    assert m["assist_engagements"] == 2 and m["assist_time"] == pytest.approx(3.0)


def test_csv_round_trip(tmp_path):
    rows = [{"file": "a.arrows", "truncated": False, **trial_metrics(EVENTS, METADATA, 20.0)},
            {"file": "b.arrows", "truncated": True, **trial_metrics([], {"condition": "CON"}, 5.0)}]
    path = tmp_path / "metrics.csv"
    write_metrics_csv(rows, path)
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        read = list(reader)
    header = reader.fieldnames
    # COLUMNS order first (all present here), then the extra count column.
    assert header == [*COLUMNS, "count_blue2"]
    assert len(read) == 2
    assert read[0]["participant"] == "P01" and read[0]["completion"] == "True"
    assert float(read[0]["assist_time"]) == rows[0]["assist_time"]
    assert read[1]["participant"] == "" and read[1]["completion_time"] == ""  # absent, None
    assert read[1]["count_blue2"] == "" and read[1]["truncated"] == "True"
    for row, back in zip(rows, read):
        for key, value in row.items():
            assert back[key] == ("" if value is None else str(value))
    table = format_metrics_table(rows)
    lines = table.splitlines()
    assert lines[0].split()[:4] == ["trial", "condition", "config", "completed"]
    assert lines[1].split() == ["2", "EXP", "1", "yes", "16.0", "2", "2", "3", "6.0"]
    assert lines[2].split() == ["b.arrows*", "CON", "-", "no", "-", "0", "0", "0", "0.0"]
    assert "truncated" in lines[-1]


def test_metrics_for_logs(tmp_path):
    (tmp_path / "p01").mkdir()
    path = tmp_path / "p01" / "trial_01.arrows"
    by_row = {round(e["t"] * 2): e for e in EVENTS}  # rows every 0.5 s carry the events at their t
    with TrialLogWriter(path, METADATA, flush_period=1.0) as writer:
        for i in range(43):  # t = 0 ... 21
            t = 0.5 * i
            events = [by_row[i]] if i in by_row else []
            writer.write_row({"t": t, "q": np.zeros(7), "events": encode_events(events)})
    # A second, cut log (its writer was killed): same events up to the last complete batch.
    cut = tmp_path / "p01" / "trial_02.arrows"
    cut.write_bytes(path.read_bytes()[:-300])
    (tmp_path / "notes.txt").write_text("not a log")

    rows = metrics_for_logs(tmp_path)
    assert [r["file"] for r in rows] == [str(path), str(cut)]
    full, partial = rows
    assert full["truncated"] is False and full["duration"] == 21.0
    expected = trial_metrics(EVENTS, METADATA, 21.0)
    assert {k: full[k] for k in expected} == pytest.approx(expected)
    assert full["assist_time"] == pytest.approx(2.5 + 1.5 + 3.0)  # the last engagement runs to t = 21
    assert partial["truncated"] is True and partial["duration"] < 21.0
    assert metrics_for_logs([path]) == [full]
    assert metrics_for_logs(path) == [full]
    only_air = metrics_for_logs(path, FailureCodes(pick=("erair",), place=("erpmi",)))[0]
    assert (only_air["pick_failures"], only_air["place_failures"]) == (1, 1)
