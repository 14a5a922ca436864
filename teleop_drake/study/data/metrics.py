"""Per-trial metrics from a trial's events, following the event coding of "Fast Explicit-Input
Assistance for Teleoperation in Clutter" (Appendix B, Table "Event Codes and Descriptions").

The paper reports pick-failure and place-failure counts (its Table "Failure Counts") but gives no
formula; its code table labels exactly two codes "Unsuccessful pick attempt" and two "Unsuccessful
place attempt", and those are what the counts sum here:

- pick failures  = erair (air grasp) + erpop (popped or slipped out of the gripper)
- place failures = erfal (contacted the tower but fell) + erpmi (missed the tower)

The other error codes are counted (``count_<code>``) but belong to neither failure count: erkno
(knocked over an existing tower), erbut (accidental button press), ercon (object lost through
contact with the scene). The paper says only a subset of the coded events were analysed.

That choice is a parameter (`FailureCodes`; `PAPER_FAILURES` is the default above), and every row
names the codes it summed (pick_failure_codes, place_failure_codes). Because a faster condition has
less time to fail, failures are also reported per attempt (attempts = picks + pick failures,
placements = places + place failures) and per minute of the trial.
A drop flagged ``"erbut": true`` counts as a drop and as an erbut (`labels.label_codes`).
"""

from __future__ import annotations

import csv
import json
import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from teleop_drake.study.data.labels.codes import label_codes
from teleop_drake.study.data.trial_log import TrialLog, read_trial_log


@dataclass(frozen=True)
class FailureCodes:
    """Which event codes count as pick failures and as place failures."""

    pick: tuple[str, ...]
    place: tuple[str, ...]


PAPER_FAILURES = FailureCodes(pick=("erair", "erpop"), place=("erfal", "erpmi"))
# Paper codes (Appendix B; erbut is the paper's, too), then the ones this system logs itself.
CODES = (
    "pickt", "picko", "release", "drop", "place",
    "erkno", "erbut", "erair", "erpop", "erfal", "erpmi", "ercon",
    "assist_on", "assist_off", "suggestion", "snap", "success", "timeout",
)  # fmt: skip
PathsLike = str | os.PathLike[str] | Iterable[str | os.PathLike[str]]
METADATA_FIELDS = ("participant", "condition", "config", "seed", "trial")
COLUMNS = (
    "file", "truncated", *METADATA_FIELDS, "duration", "completion", "completion_time",
    "picks", "places", "pick_failures", "place_failures",
    "pick_failure_codes", "place_failure_codes", "attempts", "placements",
    "pick_failures_per_attempt", "place_failures_per_placement",
    "pick_failures_per_minute", "place_failures_per_minute",
    "assist_engagements", "assist_time", "mean_assist_duration",
    *(f"count_{code}" for code in CODES),
)  # fmt: skip


def _assist_intervals(events: list[dict[str, Any]], duration: float) -> list[tuple[float, float]]:
    """Engaged intervals. Each assist_on starts one, ending at the next assist_off, at the next
    assist_on (a missed off: the engagement count stays the number of assist_on) or at the trial end."""
    intervals, start = [], None
    for event in sorted(events, key=lambda e: e["t"]):  # stable: same-t events keep their order
        if event["code"] == "assist_on":
            if start is not None:
                intervals.append((start, event["t"]))
            start = event["t"]
        elif event["code"] == "assist_off" and start is not None:
            intervals.append((start, event["t"]))
            start = None
    if start is not None:
        intervals.append((start, max(start, duration)))
    return intervals


def _ratio(count: int, total: float) -> float | None:
    return count / total if total else None


def trial_metrics(events: list[dict[str, Any]], metadata: dict[str, Any], duration: float,
                  failures: FailureCodes = PAPER_FAILURES) -> dict[str, Any]:
    """Metrics of one trial from its events (dicts with "t", seconds since the trial start, and "code").

    completion: a "success" event occurred; completion_time: the t of the first one (else None).
    picks = pickt + picko; places = place; pick_failures and place_failures sum the codes of
    `failures` (by default erair + erpop and erfal + erpmi, see the module docstring), which
    pick_failure_codes and place_failure_codes name ("erair+erpop"). attempts = picks +
    pick_failures, placements = places + place_failures; pick_failures_per_attempt =
    pick_failures / attempts, place_failures_per_placement = place_failures / placements (None
    without any); pick_failures_per_minute and place_failures_per_minute over ``duration`` (None for
    a trial of no time). assist_engagements = number of assist_on; assist_time = total
    engaged seconds (an assist_on without assist_off lasts to ``duration``); mean_assist_duration =
    assist_time / assist_engagements (None without engagements). count_<code> for every code in
    CODES, and for any other code that occurs. Metadata fields participant, condition, config, seed,
    trial are copied when present (non-scalar values as JSON).
    """
    counts = Counter(code for event in events for code in label_codes(event))
    successes = [event["t"] for event in events if event["code"] == "success"]
    intervals = _assist_intervals(events, duration)
    assist_time = sum((end - start for start, end in intervals), 0.0)
    picks = counts["pickt"] + counts["picko"]
    pick_failures = sum(counts[c] for c in failures.pick)
    place_failures = sum(counts[c] for c in failures.place)
    row: dict[str, Any] = {}
    for key in METADATA_FIELDS:
        if key in metadata:
            value = metadata[key]
            row[key] = value if value is None or isinstance(value, str | int | float) else json.dumps(value)
    row |= {
        "duration": float(duration),
        "completion": bool(successes),
        "completion_time": min(successes) if successes else None,
        "picks": picks,
        "places": counts["place"],
        "pick_failures": pick_failures,
        "place_failures": place_failures,
        "pick_failure_codes": "+".join(failures.pick),
        "place_failure_codes": "+".join(failures.place),
        "attempts": picks + pick_failures,
        "placements": counts["place"] + place_failures,
        "pick_failures_per_attempt": _ratio(pick_failures, picks + pick_failures),
        "place_failures_per_placement": _ratio(place_failures, counts["place"] + place_failures),
        "pick_failures_per_minute": _ratio(pick_failures, duration / 60.0),
        "place_failures_per_minute": _ratio(place_failures, duration / 60.0),
        "assist_engagements": counts["assist_on"],
        "assist_time": assist_time,
        "mean_assist_duration": assist_time / counts["assist_on"] if counts["assist_on"] else None,
    }
    row |= {f"count_{code}": counts[code] for code in CODES}
    # Unknown codes (e.g. the paper's milestone codes blue1...) are counted rather than dropped unseen.
    row |= {f"count_{code}": n for code, n in sorted(counts.items()) if code not in CODES}
    return row


def _log_paths(paths: PathsLike) -> list[Path]:
    if isinstance(paths, str | os.PathLike):
        paths = [paths]
    found = []
    for path in map(Path, paths):
        found += sorted(path.rglob("*.arrows")) if path.is_dir() else [path]
    return found


def metrics_for_logs(paths: PathsLike, failures: FailureCodes = PAPER_FAILURES) -> list[dict[str, Any]]:
    """trial_metrics of each trial log (a directory stands for every ``*.arrows`` file under it,
    sorted, questionnaire answer files left out) with `failures`, with "file" and "truncated"
    added. The duration is the t of the log's last row."""
    rows = []
    for path in _log_paths(paths):
        log = read_trial_log(path)
        if str(log.metadata.get("format", "")).startswith("teleop_drake questionnaire"):
            continue  # a session's questionnaire answers sit beside its trial logs
        rows.append(log_metrics(log, failures))
    return rows


def log_metrics(log: TrialLog, failures: FailureCodes = PAPER_FAILURES) -> dict[str, Any]:
    """trial_metrics of one trial log already read, with "file" and "truncated"; the duration is
    the t of its last row."""
    times = log.column("t") if "t" in log.table.column_names else []
    duration = float(times[-1]) if len(times) else 0.0
    return {"file": str(log.path), "truncated": log.truncated,
            **trial_metrics(log.events, log.metadata, duration, failures)}


def write_csv(rows: list[dict[str, Any]], path: str | os.PathLike[str], columns=()) -> None:
    """One CSV line per row: the `columns` present first, in that order, then any other keys in
    first-seen order; None and absent as empty."""
    present = {key for row in rows for key in row}
    names = [c for c in columns if c in present]
    for row in rows:
        names += [key for key in row if key not in names]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=names, restval="")
        writer.writeheader()
        writer.writerows(rows)


def write_metrics_csv(rows: list[dict[str, Any]], path: str | os.PathLike[str]) -> None:
    """One CSV line per trial, columns in a stable order (COLUMNS first); None and absent as empty."""
    write_csv(rows, path, COLUMNS)


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def format_metrics_table(rows: list[dict[str, Any]]) -> str:
    """A short fixed-width table, one line per trial; a truncated log is marked with '*'."""
    header = ("trial", "condition", "config", "completed", "time", "pick fail", "place fail", "assists",
              "assist s")
    lines = [header]
    for i, row in enumerate(rows):
        name = row.get("trial", Path(row["file"]).name if "file" in row else i)
        name = _fmt(name) + ("*" if row.get("truncated") else "")
        lines.append((name, _fmt(row.get("condition")), _fmt(row.get("config")), _fmt(row["completion"]),
                      _fmt(row["completion_time"]), _fmt(row["pick_failures"]), _fmt(row["place_failures"]),
                      _fmt(row["assist_engagements"]), _fmt(row["assist_time"])))
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    # Names left-aligned, numbers right-aligned.
    text = ["  ".join(cell.ljust(w) if i < 3 else cell.rjust(w)
                      for i, (cell, w) in enumerate(zip(line, widths)))
            for line in lines]
    if any(row.get("truncated") for row in rows):
        text.append("* truncated log (writer stopped before closing it)")
    return "\n".join(text)
