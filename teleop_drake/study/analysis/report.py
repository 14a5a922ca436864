"""The analysis of a study (human or synthetic) from its per-trial metrics rows
(`teleop_drake.study.data.metrics`), mirroring what "Fast Explicit-Input Assistance for Teleoperation in
Clutter" reports: its Table "Failure Counts" (estimated marginal means of pick and place failures per
trial and their ratios between conditions, with 95% confidence intervals and adjusted p-values, shown
beside the paper's own numbers, `PAPER_FAILURE_COUNTS`) and its survival figure (the fraction of trials
completed over time, 1 - Kaplan-Meier).

The models are `teleop_drake.study.analysis.models` (statsmodels, scipy, lifelines); this module
selects the rows, formats the tables, draws the plots and writes the report:

- failure counts: `models.fit_counts` (Poisson GEE within participant with condition, order and
  configuration; exact conditional intervals where an arm has no events), Holm-adjusted p-values;
- completion rate: Wilson score 95% interval (scipy); completion over time: lifelines' Kaplan-Meier,
  a trial that did not complete censored at its duration, and log-rank tests between conditions;
- descriptive means per trial (failures, assists, assist time, towers) and completion times of the
  completed trials: bootstrap percentile 95% intervals (scipy.stats.bootstrap), resampling trials
  within the condition.

Trials with an ``error`` set are excluded (and counted), as are warm-ups (a ``trial`` name containing
"warmup": a different task and time limit) unless ``include_warmups``. A `RowSelection` keeps a
study's main comparison apart from what else its directory holds: for a synthetic study
(`study_selection` of its study.json) the main skill in con, imp and exp, not the controls'
exp-nofilter trials nor the noise-free operator's.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import sys
import warnings
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from teleop_drake.errors import UsageError, run_script
from teleop_drake.study.analysis import models
from teleop_drake.study.data.metrics import metrics_for_logs
from teleop_drake.study.runtime.simstudy import NEGATIVE_CONTROL, STUDY_JSON

Row = dict[str, Any]
Source = str | os.PathLike[str] | Iterable[Row]

LEVEL = models.LEVEL
ALPHA = 0.05
CONDITION_ORDER = ("con", "imp", "exp")  # tables and plots; ratios are listed exp/imp, exp/con, imp/con
CONDITION_COLOURS = {"con": "#7f7f7f", "imp": "#ff7f0e", "exp": "#1f77b4"}
_OTHER_COLOURS = ("#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
# read_metrics_csv keeps these as text (a config "1" stays "1", as trial_metrics writes it).
TEXT_COLUMNS = frozenset({"file", "participant", "condition", "config", "trial", "error", "skill",
                          "platform"})
PER_TRIAL_METRICS = {  # condition_summary key -> row column
    "pick_failures": "pick_failures",
    "place_failures": "place_failures",
    "assist_engagements": "assist_engagements",
    "assist_time": "assist_time",
}
TOWER_COLUMN = "count_tower"
FAILURE_METRICS = {"pick_failures": "pick failures", "place_failures": "place failures"}  # column -> noun
TERM_NAMES = {models.ORDER_COLUMN: "order", models.CONFIG_COLUMN: "configuration"}
# The paper's Table "Failure Counts": per metric, means[condition] = (M, SE) and ratios[(A, B)] =
# (M_A/M_B, CI low, CI high, p), its GLMM estimates with Tukey-adjusted intervals and p-values.
PAPER_FAILURE_COUNTS = {
    "pick_failures": {
        "means": {"exp": (1.13, 0.32), "imp": (2.48, 0.59), "con": (4.22, 1.15)},
        "ratios": {("exp", "imp"): (0.46, 0.23, 0.91, 0.028), ("exp", "con"): (0.27, 0.10, 0.75, 0.008),
                   ("imp", "con"): (0.59, 0.27, 1.27, 0.242)},
    },
    "place_failures": {
        "means": {"exp": (0.55, 0.18), "imp": (0.59, 0.18), "con": (1.22, 0.30)},
        "ratios": {("exp", "imp"): (0.93, 0.38, 2.29, 0.980), ("exp", "con"): (0.45, 0.20, 0.98, 0.043),
                   ("imp", "con"): (0.48, 0.23, 1.04, 0.065)},
    },
}


# ----------------------------------------------------------------------------------------------- input


def _parse_cell(name: str, text: str) -> Any:
    if text == "":
        return None
    if name in TEXT_COLUMNS:
        return text
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_metrics_csv(path: str | os.PathLike[str]) -> list[Row]:
    """Rows of a CSV written by `write_metrics_csv`, numbers, bools and empty cells (None) converted
    back. Columns in TEXT_COLUMNS (file, participant, condition, config, trial, error, skill, platform) stay
    text."""
    with open(path, newline="") as f:
        return [{name: _parse_cell(name, text or "") for name, text in row.items() if name is not None}
                for row in csv.DictReader(f)]


def load_rows(source: Source) -> list[Row]:
    """Metric rows from a list of rows, a ``.csv`` file (`read_metrics_csv`), a trial log, or a
    directory: its ``summary.csv`` when present, else `metrics_for_logs` of its ``*.arrows`` logs."""
    if not isinstance(source, str | os.PathLike):
        return [dict(row) for row in source]
    path = Path(source)
    if not path.exists():
        raise ValueError(f"{path} does not exist: give a study directory (holding summary.csv or "
                         f"*.arrows trial logs) or a summary.csv file")
    if path.is_dir():
        summary = path / "summary.csv"
        return read_metrics_csv(summary) if summary.is_file() else metrics_for_logs(path)
    return read_metrics_csv(path) if path.suffix.lower() == ".csv" else metrics_for_logs(path)


@dataclass(frozen=True)
class RowSelection:
    """The rows of a study's main comparison: skill one of `skills` and condition one of
    `conditions` (None: any). `origin` says where the choice came from, for the report."""

    skills: tuple[str, ...] | None = None
    conditions: tuple[str, ...] | None = None
    origin: str = ""

    def keeps(self, row: Row) -> bool:
        return ((self.skills is None or row.get("skill") in self.skills)
                and (self.conditions is None or condition_of(row) in self.conditions))

    def apply(self, rows: Iterable[Row]) -> tuple[list[Row], list[Row]]:
        """(kept, left out), each in row order."""
        kept, left = [], []
        for row in rows:
            (kept if self.keeps(row) else left).append(row)
        return kept, left

    def what(self) -> str:
        """The rows kept, in words: "skill `calibrated` in conditions CON, IMP, EXP"."""
        what = []
        if self.skills is not None:
            what.append("skill " + ", ".join(f"`{s}`" for s in self.skills))
        if self.conditions is not None:
            what.append("conditions " + ", ".join(label(c) for c in self.conditions))
        return " in ".join(what) if what else "all rows of the study"

    def describe(self, left: Sequence[Row] = ()) -> str:
        """One sentence: which rows are analysed and, by condition and skill, which were left out."""
        text = "Rows analysed: " + self.what()
        if self.origin and (self.skills is not None or self.conditions is not None):
            text += f" ({self.origin})"
        counts: dict[tuple[str, str], int] = {}
        for row in left:
            key = (condition_of(row), str(row.get("skill") or "-"))
            counts[key] = counts.get(key, 0) + 1
        if counts:
            text += "; left out: " + ", ".join(f"{n} {label(c)} (skill `{s}`)"
                                               for (c, s), n in counts.items())
        return text + "."


def study_selection(directory: str | os.PathLike[str]) -> RowSelection:
    """The main comparison of a synthetic study directory, from its study.json: the design's skill
    (or skills) and conditions, which leave out the controls. No study.json: every row. Raises
    ValueError when study.json cannot be read."""
    path = Path(directory) / STUDY_JSON
    if not path.is_file():
        return RowSelection()
    try:
        parameters = json.loads(path.read_text())["parameters"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"cannot read the study's design from {path} ({e}); fix or remove it, or "
                         f"pass --skill and --conditions") from None
    design = parameters.get("design") or {}
    if "skill" in design:
        skills = [design["skill"]]
    else:  # the cell design; or a study.json from before the controls, when skills were all main
        skills = design.get("skills") or parameters.get("skills")
    conditions = design.get("conditions") or [c for c in parameters.get("conditions") or ()
                                              if c != NEGATIVE_CONTROL]
    return RowSelection(tuple(skills) if skills else None, tuple(conditions) if conditions else None,
                        f"the main study in {path.name}")


def _present(value: Any) -> bool:
    return value is not None and value != "" and not (isinstance(value, float) and math.isnan(value))


def is_error(row: Row) -> bool:
    return _present(row.get("error")) and row.get("error") is not False


def is_warmup(row: Row) -> bool:
    return "warmup" in str(row.get("trial") or "").lower()


def condition_of(row: Row) -> str:
    value = row.get("condition")
    return str(value) if _present(value) else "unknown"


def ordered_conditions(conditions: Iterable[str]) -> list[str]:
    """con, imp, exp (any case) first, then the others alphabetically."""
    def key(c: str) -> tuple[int, str]:
        low = c.lower()
        return (CONDITION_ORDER.index(low) if low in CONDITION_ORDER else len(CONDITION_ORDER), c)
    return sorted(set(conditions), key=key)


def ratio_order(conditions: Iterable[str]) -> list[tuple[str, str]]:
    """The (A, B) pairs a table shows, as the paper's: exp/imp, exp/con, imp/con (A after B in
    CONDITION_ORDER), then pairs with other conditions."""
    ranked = ordered_conditions(conditions)
    known = [c for c in ranked if c.lower() in CONDITION_ORDER][::-1]
    ranked = known + [c for c in ranked if c.lower() not in CONDITION_ORDER]
    return list(combinations(ranked, 2))


def _select(source: Source, include_warmups: bool) -> tuple[dict[str, list[Row]], dict[str, dict[str, int]]]:
    """Analysed rows by condition (ordered), and per condition the number excluded as errors/warm-ups."""
    rows = load_rows(source)
    conditions = ordered_conditions(condition_of(r) for r in rows)
    groups: dict[str, list[Row]] = {c: [] for c in conditions}
    excluded = {c: {"errors": 0, "warmups": 0} for c in conditions}
    for row in rows:
        c = condition_of(row)
        if is_error(row):
            excluded[c]["errors"] += 1
        elif is_warmup(row) and not include_warmups:
            excluded[c]["warmups"] += 1
        else:
            groups[c].append(row)
    return groups, excluded


def _values(rows: Sequence[Row], column: str) -> np.ndarray:
    """A column as floats; missing or empty is 0 for count_<code> columns (trial_metrics only adds
    codes outside CODES, e.g. count_tower, to the rows where they occur), else NaN."""
    out = []
    for row in rows:
        value = row.get(column)
        out.append(float(value) if _present(value) else (0.0 if column.startswith("count_") else math.nan))
    return np.asarray(out, dtype=float)


# ------------------------------------------------------------------------------------------ statistics


def _rng(seed: int, *names: str) -> np.random.Generator:
    """A generator for one statistic: reproducible for a seed, independent of the order of the
    computations (names hashed with crc32, not Python's randomised hash)."""
    return np.random.default_rng([int(seed), *(zlib.crc32(n.encode()) for n in names)])


def _bootstrap_ci(values: np.ndarray, statistic: Any, n_boot: int,
                  rng: np.random.Generator) -> tuple[float, float]:
    """scipy.stats.bootstrap percentile 95% interval of `statistic`; one value: (value, value)."""
    if values.size == 1:
        return (float(values[0]), float(values[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)  # every resample equal
        ci = stats.bootstrap((values,), statistic, n_resamples=n_boot, method="percentile",
                             confidence_level=LEVEL, rng=rng).confidence_interval
    return (float(ci.low), float(ci.high))


def _mean_stats(values: np.ndarray, n_boot: int, rng: np.random.Generator) -> dict[str, Any]:
    """n, mean, standard error, bootstrap percentile 95% CI and total of the non-NaN values."""
    x = values[~np.isnan(values)]
    n = x.size
    if n == 0:
        return {"n": 0, "mean": math.nan, "se": math.nan, "ci": (math.nan, math.nan), "total": 0.0}
    return {"n": n, "mean": float(x.mean()), "se": float(x.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
            "ci": _bootstrap_ci(x, np.mean, n_boot, rng), "total": float(x.sum())}


def condition_summary(source: Source, n_boot: int = 2000, seed: int = 0,
                      include_warmups: bool = False) -> dict[str, dict[str, Any]]:
    """Per condition (ordered con, imp, exp, others): trials analysed, errors and warm-ups excluded,
    truncated logs, completions; completion_rate with its Wilson score 95% interval
    (completion_rate_ci); completion_time among the completed trials (seconds: n, median, mean, each
    with a bootstrap percentile 95% CI resampling the completed trials); km_median_time, the time by
    which the Kaplan-Meier estimate reaches half completed (None if it never does), and its 95% interval
    km_median_ci; and per trial (n, mean, se, ci: bootstrap percentile 95% resampling the condition's
    trials, total) pick_failures, place_failures, assist_engagements, assist_time, and towers
    (count_tower) when that column exists. Stats are None for a condition without analysed trials."""
    if n_boot < 1:
        raise ValueError("n_boot must be at least 1")
    groups, excluded = _select(source, include_warmups)
    has_towers = any(TOWER_COLUMN in r for rows in groups.values() for r in rows)
    columns = PER_TRIAL_METRICS | ({"towers": TOWER_COLUMN} if has_towers else {})
    summary: dict[str, dict[str, Any]] = {}
    for condition, rows in groups.items():
        n = len(rows)
        stats_: dict[str, Any] = {"trials": n, **excluded[condition],
                                  "truncated": sum(bool(r.get("truncated")) for r in rows)}
        if n == 0:
            stats_ |= {"completed": 0, "completion_rate": None, "completion_rate_ci": None,
                       "completion_time": None, "km_median_time": None, "km_median_ci": None,
                       **dict.fromkeys(columns)}
            summary[condition] = stats_
            continue
        times, done = models.trial_times(rows)
        k = int(done.sum())
        rate, rate_ci = models.completion_rate(k, n)
        stats_ |= {"completed": k, "completion_rate": rate, "completion_rate_ci": rate_ci}
        completed_times = times[done]
        stats_["completion_time"] = None if k == 0 else {
            "n": k, "median": float(np.median(completed_times)),
            "median_ci": _bootstrap_ci(completed_times, np.median, n_boot,
                                       _rng(seed, "completion_time", "median", condition)),
            "mean": float(completed_times.mean()),
            "mean_ci": _bootstrap_ci(completed_times, np.mean, n_boot,
                                     _rng(seed, "completion_time", "mean", condition))}
        curve = models.completion_curve(condition, rows)
        stats_["km_median_time"], stats_["km_median_ci"] = curve.median, curve.median_ci
        for key, column in columns.items():
            stats_[key] = _mean_stats(_values(rows, column), n_boot, _rng(seed, "per_trial", key, condition))
        summary[condition] = stats_
    return summary


def failure_models(source: Source, include_warmups: bool = False,
                   check: bool = True) -> dict[str, models.CountModel]:
    """`models.fit_counts` of pick_failures and place_failures over the analysed trials, the pairs in
    the paper's order (`ratio_order`); {} when fewer than two conditions have trials."""
    groups, _ = _select(source, include_warmups)
    groups = {c: rows for c, rows in groups.items() if rows}
    if len(groups) < 2:
        return {}
    rows = [r for c in groups for r in groups[c]]
    return {metric: models.fit_counts(rows, metric, ratio_order(groups), check=check)
            for metric in FAILURE_METRICS}


def completion_tests(source: Source, include_warmups: bool = False) -> models.LogRank | None:
    """`models.logrank` over the conditions with analysed trials (pairs in `ratio_order`); None with
    fewer than two."""
    groups, _ = _select(source, include_warmups)
    groups = {c: rows for c, rows in groups.items() if rows}
    return models.logrank(groups, ratio_order(groups)) if len(groups) >= 2 else None


# ------------------------------------------------------------------------------------------ formatting


def fmt(x: Any, digits: int = 3) -> str:
    """A number to `digits` significant digits (integers from 10**digits up in full); '-' for none."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    x = float(x)
    if math.isinf(x):
        return "∞" if x > 0 else "-∞"
    if x == 0:
        return "0"
    if abs(x) >= 10**digits:
        return f"{x:.0f}"
    return f"{x:.{digits}g}"


def fmt_ratio(x: Any) -> str:
    """A ratio with two decimals from 0.1 to 10 (the paper's .46 (.23, .91); 1.00 is not rounded away
    from a bound just below or above 1), else two significant digits."""
    if x is not None and not math.isnan(x) and 0.1 <= abs(x) < 10:
        return f"{x:.2f}"
    return fmt(x, 2)


def fmt_p(p: float | None) -> str:
    if p is None or math.isnan(p):
        return "-"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _p_phrase(p: float | None) -> str:
    text = fmt_p(p)
    return f"p {text}" if text.startswith("<") else f"p = {text}"


def _ci(ci: tuple[float, float] | None, scale: float = 1.0, digits: int = 3) -> str:
    if ci is None:
        return "-"
    return f"[{fmt(None if ci[0] is None else ci[0] * scale, digits)}, " \
           f"{fmt(None if ci[1] is None else ci[1] * scale, digits)}]"


def _ratio_ci(ratio: float, ci: tuple[float, float]) -> str:
    return f"{fmt_ratio(ratio)} [{fmt_ratio(ci[0])}, {fmt_ratio(ci[1])}]"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def label(condition: str) -> str:
    return condition.upper()


def _mean_ci(stats_: dict[str, Any] | None) -> str:
    return "-" if stats_ is None else f"{fmt(stats_['mean'])} {_ci(stats_['ci'])}"


def _km_median(s: dict[str, Any]) -> str:
    if s["km_median_time"] is None:
        return "-" if s["completion_rate"] is None else "not reached"
    low, high = s["km_median_ci"]
    return f"{fmt(s['km_median_time'] / 60)} [{fmt(None if low is None else low / 60)}, " \
           f"{'not reached' if high is None else fmt(high / 60)}]"


def _condition_cells(summary: dict[str, dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    towers = any(s.get("towers") is not None for s in summary.values())
    header = ["condition", "trials", "completion rate [95% CI]", "half completed by, min [95% CI]",
              "median time of the completed, min [95% CI]", "pick failures/trial [95% CI]",
              "place failures/trial [95% CI]", "assists/trial", "assist time/trial, s",
              *(["towers/trial"] if towers else [])]
    lines = []
    for condition, s in summary.items():
        rate = "-" if s["completion_rate"] is None else (
            f"{_pct(s['completion_rate'])} [{_pct(s['completion_rate_ci'][0])}, "
            f"{_pct(s['completion_rate_ci'][1])}]")
        ct = s["completion_time"]
        time = "-" if ct is None else f"{fmt(ct['median'] / 60)} {_ci(ct['median_ci'], 1 / 60)}"
        assists, assist_time = s["assist_engagements"], s["assist_time"]
        lines.append([label(condition), str(s["trials"]), rate, _km_median(s), time,
                      _mean_ci(s["pick_failures"]), _mean_ci(s["place_failures"]),
                      "-" if assists is None else fmt(assists["mean"]),
                      "-" if assist_time is None else fmt(assist_time["mean"]),
                      *([_mean_ci(s.get("towers"))] if towers else [])])
    return header, lines


def format_condition_table(summary: dict[str, dict[str, Any]]) -> str:
    """The per-condition table as fixed-width text."""
    header, lines = _condition_cells(summary)
    widths = [max(len(r[i]) for r in [header, *lines]) for i in range(len(header))]
    return "\n".join("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                               for i, (cell, w) in enumerate(zip(r, widths))) for r in [header, *lines])


def _markdown_table(header: list[str], lines: list[list[str]]) -> str:
    rows = [header, ["---"] * len(header), *lines]
    return "\n".join("| " + " | ".join(r) + " |" for r in rows)


def _paper_number(x: float) -> str:
    """As the paper prints it: two decimals, no leading zero (.46, 1.13)."""
    text = f"{x:.2f}"
    return text[1:] if text.startswith("0.") else text


def _paper_p(p: float) -> str:
    return f"{p:.3f}"[1:]


def means_table(model: models.CountModel) -> str:
    """Markdown: per condition the study's marginal mean per trial (SE) [95% CI] and the paper's M (SE)."""
    paper = PAPER_FAILURE_COUNTS.get(model.metric, {}).get("means", {})
    lines = []
    for condition in ordered_conditions(model.means):
        m = model.means[condition]
        ref = paper.get(condition.lower())
        how = "model" if model.model != "none" and m.total > 0 else "raw"
        lines.append([label(condition), str(m.trials), fmt(m.total), f"{fmt(m.mean)} ({fmt(m.se, 2)})",
                      _ci(m.ci), how,
                      "-" if ref is None else f"{_paper_number(ref[0])} ({_paper_number(ref[1])})"])
    return _markdown_table(["condition", "trials", "events", "M (SE)", "95% CI", "estimate", "paper M (SE)"],
                           lines)


def ratio_table(model: models.CountModel) -> str:
    """Markdown: the paper-oriented pairs of `model`'s rate ratios, each with the study's ratio [95% CI],
    raw and Holm-adjusted p, how it was computed, the Bayesian GLMM's check and the paper's ratio (CI), p."""
    paper = PAPER_FAILURE_COUNTS.get(model.metric, {}).get("ratios", {})
    lines = []
    for (a, b), r in model.ratios.items():
        ref = paper.get((a.lower(), b.lower()))
        how = (f"{model.model}" if r.method == "model" else "exact conditional")
        check = "-" if r.check is None else _ratio_ci(*r.check)
        lines.append([f"{label(a)}/{label(b)}", f"{fmt(r.total_a)} vs {fmt(r.total_b)}",
                      _ratio_ci(r.ratio, r.ci), fmt_p(r.p_adjusted), fmt_p(r.p), how, check,
                      "-" if ref is None else
                      f"{_paper_number(ref[0])} ({_paper_number(ref[1])}, {_paper_number(ref[2])})",
                      "-" if ref is None else _paper_p(ref[3])])
    return _markdown_table(["A/B", "events A vs B", "M_A/M_B [95% CI]", "p (Holm)", "p (raw)", "from",
                            "GLMM check [95% CrI]", "paper M_A/M_B (CI)", "paper p"], lines)


def compare(r: models.RateRatio, noun: str = "pick failures") -> str:
    """One sentence stating, from a rate ratio, whether A has fewer or more `noun` than B: both the
    95% CI excluding 1 and the adjusted p < 0.05 are required; neither: no evidence of a difference;
    one only: inconclusive."""
    a, b = label(r.a), label(r.b)
    singular = noun[:-1] if noun.endswith("s") else noun
    head = f"{a}/{b} {singular.replace(' ', '-')} ratio {_ratio_ci(r.ratio, r.ci)}, {_p_phrase(r.p_adjusted)}"
    lo, hi = r.ci
    significant = r.p_adjusted < ALPHA
    if r.total_a == 0 and r.total_b == 0:
        return f"{a} and {b} have no {noun} at all: no evidence of a difference."
    if significant and hi < 1:
        return f"{head}: {a} has fewer {noun} than {b}."
    if significant and lo > 1:
        return f"{head}: {a} has more {noun} than {b}."
    if not significant and not (hi < 1 or lo > 1):
        return f"{head}: no evidence of a difference in {noun} between {a} and {b}."
    why = ("the 95% CI excludes 1 but the adjusted p >= 0.05" if not significant
           else "the adjusted p < 0.05 but the 95% CI includes 1")
    return f"{head}: inconclusive whether {a} and {b} differ in {noun} ({why})."


def findings(fits: dict[str, models.CountModel], conditions: Iterable[str] = ()) -> list[str]:
    """The EXP vs IMP and EXP vs CON sentences (`compare`) for each metric's model, by noun.
    `conditions`: those with analysed trials (to name the missing ones), else those in the models."""
    out = []
    analysed = list(conditions)
    for metric, noun in FAILURE_METRICS.items():
        model = fits.get(metric)
        known = {c.lower(): c for c in analysed or (model.means if model else ())}
        for other in ("imp", "con"):
            if "exp" not in known or other not in known or model is None:
                missing = [label(c) for c in ("exp", other) if c not in known]
                out.append(f"EXP vs {label(other)} ({noun}): not computed, the data have no "
                           f"{' or '.join(missing)} trials.")
                continue
            out.append(compare(model.ratios[(known["exp"], known[other])], noun))
    return out


# ---------------------------------------------------------------------------------------------- plots


def colour(condition: str, conditions: Sequence[str] = ()) -> str:
    """con grey, imp orange, exp blue; others from a fixed palette by their rank among `conditions`."""
    low = condition.lower()
    if low in CONDITION_COLOURS:
        return CONDITION_COLOURS[low]
    others = [c for c in conditions if c.lower() not in CONDITION_COLOURS]
    rank = others.index(condition) if condition in others else zlib.crc32(condition.encode())
    return _OTHER_COLOURS[rank % len(_OTHER_COLOURS)]


def _figure(width: float = 6.4, height: float = 4.0) -> Any:
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    return Figure(figsize=(width, height), dpi=150, layout="constrained")


def plot_completion(source: Source, path: str | os.PathLike[str], include_warmups: bool = False) -> Path:
    """PNG: per condition, the fraction of trials completed over simulated time (1 - Kaplan-Meier,
    `models.completion_curve`, a step line to the condition's last trial end) with its 95% band;
    x marks trials that ended without completion."""
    groups, _ = _select(source, include_warmups)
    groups = {c: rows for c, rows in groups.items() if rows}
    fig = _figure()
    ax = fig.add_subplot()
    for condition, rows in groups.items():
        curve = models.completion_curve(condition, rows)
        colour_ = colour(condition, list(groups))
        x = curve.t / 60
        ax.step(x, 100 * curve.completed, where="post", color=colour_, linewidth=2,
                label=f"{label(condition)} ({curve.completions}/{curve.trials} completed)")
        ax.fill_between(x, 100 * curve.lower, 100 * curve.upper, step="post", color=colour_, alpha=0.12,
                        linewidth=0)
        times, done = models.trial_times(rows)
        censored = times[~done]
        if censored.size:
            at = np.searchsorted(curve.t, censored, side="right") - 1
            ax.plot(censored / 60, 100 * curve.completed[at], "x", color=colour_, markersize=7,
                    markeredgewidth=1.5)
    ax.set_xlabel("simulated time (min)")
    ax.set_ylabel("trials completed (%)")
    ax.set_ylim(0, 100)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.set_title("Completion over time (1 − Kaplan–Meier; band: 95% CI; x: ended without completing)",
                 fontsize=9)
    if groups:
        ax.legend(loc="upper left", fontsize=8)
    fig.savefig(path)
    return Path(path)


def plot_failures(source: Source, path: str | os.PathLike[str], n_boot: int = 2000, seed: int = 0,
                  include_warmups: bool = False, summary: dict[str, dict[str, Any]] | None = None) -> Path:
    """PNG: bars of mean pick and place failures per trial by condition, bootstrap 95% CI error bars
    (`condition_summary`, or the `summary` given)."""
    if summary is None:
        summary = condition_summary(source, n_boot, seed, include_warmups)
    summary = {c: s for c, s in summary.items() if s["trials"]}
    metrics = (("pick_failures", "pick failures"), ("place_failures", "place failures"))
    fig = _figure(5.6, 4.0)
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(summary))
    for j, (condition, s) in enumerate(summary.items()):
        xs = np.arange(len(metrics)) + (j - (len(summary) - 1) / 2) * width
        means = np.array([s[m]["mean"] for m, _ in metrics])
        cis = np.array([s[m]["ci"] for m, _ in metrics])
        error = np.clip(np.vstack([means - cis[:, 0], cis[:, 1] - means]), 0, None)
        ax.bar(xs, means, width, yerr=error, capsize=4, color=colour(condition, list(summary)),
               label=f"{label(condition)} (n={s['trials']})")
    ax.set_xticks(np.arange(len(metrics)), [name for _, name in metrics])
    ax.set_ylabel("failures per trial")
    ax.set_ylim(bottom=0)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("Failures per trial (mean, bootstrap 95% CI)", fontsize=9)
    if summary:
        ax.legend(fontsize=8)
    fig.savefig(path)
    return Path(path)


# --------------------------------------------------------------------------------------------- report

COMPLETION_PNG = "completion.png"
FAILURES_PNG = "failures.png"


def _model_methods(fits: dict[str, models.CountModel]) -> list[str]:
    """What each failure model was, from its fit: its terms, clusters and notes."""
    out = []
    for metric, noun in FAILURE_METRICS.items():
        model = fits.get(metric)
        if model is None:
            continue
        if model.model == "none":
            what = "no model (exact conditional tests only)"
        else:
            terms = " + ".join(["condition", *(TERM_NAMES.get(t, t) for t in model.terms)])
            within = (f"{model.working_correlation} within {model.participants} participants"
                      if model.model == "GEE" else "trials independent")
            what = f"{model.model} ({terms}; {within})"
        notes = "".join(f"; {n}" for n in model.notes)
        out.append(f"{noun.capitalize()}: {what}, {model.trials} trials{notes}.")
    return out


def _methods(n_boot: int, seed: int, include_warmups: bool, fits: dict[str, models.CountModel]) -> list[str]:
    return [
        "Trials with an error are excluded" + ("" if include_warmups else
                                               ", as are warm-ups (a trial name containing 'warmup')") + ".",
        "Failure counts (statsmodels): Poisson GEE, log link, participants as clusters with an exchangeable "
        "working correlation (independence where that does not converge, as with many participants of "
        "one trial in a partial study) and the Mancl-DeRouen bias-reduced sandwich covariance; fixed "
        "effects condition + order (the trial's position 1..3 in the session) + configuration. Without a "
        "`position` column the order term is dropped; with one participant the trials are modelled as "
        "independent (Poisson GLM); where the sandwich covariance is not positive definite (too few "
        "participants), exact conditional tests instead. Under a log link a participant's random "
        "intercept scales all their rates alike, so the GEE's rate ratios estimate the paper's GLMM "
        "ratios. Marginal means average the linear predictor over the order and configuration levels "
        "(as emmeans) and are population-averaged (the paper's GLMM means are at a typical participant, "
        "slightly lower).",
        "Rate ratios: Wald 95% intervals; p two-sided, Holm-adjusted over the table's pairs (three "
        "for CON, IMP, EXP; statsmodels multipletests 'holm'). Where an arm has no events the model "
        "has no finite estimate: exact conditional interval (Clopper-Pearson for the share of the "
        "pair's events, exposure = total trial duration) and exact binomial p (scipy), in the same "
        "Holm family; the condition's mean is then its raw mean with the exact Poisson interval.",
        "GLMM check: the random-intercept Poisson GLMM (statsmodels PoissonBayesMixedGLM, variational "
        "Bayes, vague N(0, 10²) prior on the fixed effects), exp(posterior mean) and a 95% credible "
        "interval from the mean-field posterior SDs. In 200 simulated studies of 20 participants "
        "(`bench/count_models.py`) these intervals covered the true ratio in 79-87% of studies, the "
        "GEE's in 95-96%; hence GEE is primary.",
        "The paper fits Poisson GLMMs (lme4/glmmTMB: pick failures order × condition + configuration with "
        "zero inflation, place failures condition only) with Tukey-adjusted p-values (its intervals fit "
        "Tukey-adjusted ones too, wider than the unadjusted intervals here); the paper's numbers are "
        "shown beside the study's for reference, not as a test.",
        "A difference is stated when the adjusted p < 0.05 and the 95% CI excludes 1; neither: no "
        "evidence of a difference.",
        *_model_methods(fits),
        "Completion rate: Wilson score 95% interval (scipy). Completion over time: Kaplan-Meier "
        "(lifelines), a trial that did not complete censored at its duration; band and median interval: "
        "lifelines' exponential Greenwood (log(-log)) interval; log-rank tests across all conditions and "
        "per pair (lifelines), pairwise p Holm-adjusted.",
        f"Per-condition means per trial and completion times: bootstrap percentile 95% intervals "
        f"(scipy.stats.bootstrap, {n_boot} resamples of the condition's trials, seed {seed}); completion "
        "times are of the completed trials only (the Kaplan-Meier column accounts for the others).",
    ]


def _completion_lines(summary: dict[str, dict[str, Any]], tests: models.LogRank | None) -> list[str]:
    present = {c: s for c, s in summary.items() if s["trials"]}
    km = [f"{label(c)} {_km_median(s)} min" for c, s in present.items() if s["km_median_time"] is not None]
    lines = ["Time by which half the trials completed (Kaplan-Meier, [95% CI]): "
             + ("; ".join(km) if km else "not reached in any condition") + ".", ""]
    if tests is None:
        return lines
    if math.isnan(tests.p):
        return [*lines, "Log-rank tests: none, no trial completed.", ""]
    lines += [f"Log-rank test across conditions: χ²({tests.df}) = {tests.statistic:.2f}, "
              f"{_p_phrase(tests.p)}.", ""]
    cells = [[f"{label(a)} vs {label(b)}", f"{s:.2f}", fmt_p(q), fmt_p(p)]
             for (a, b), (s, p, q) in tests.pairs.items()]
    return [*lines, _markdown_table(["pair", "χ²(1)", "p (Holm)", "p (raw)"], cells), ""]


def analysis_lines(rows: Sequence[Row], out_dir: str | os.PathLike[str], n_boot: int = 2000, seed: int = 0,
                   include_warmups: bool = False, depth: int = 2) -> list[str]:
    """The body of a report of `rows` (Markdown lines, sections at heading `depth`): counts, findings,
    the per-condition table, completion over time, the failure-count tables beside the paper's,
    trials with an error, methods. Writes ``completion.png`` and ``failures.png`` into out_dir
    (created), which the lines link. Raises ValueError when no trial is left to analyse."""
    h = "#" * depth
    summary = condition_summary(rows, n_boot, seed, include_warmups)
    analysed = sum(s["trials"] for s in summary.values())
    errors = sum(s["errors"] for s in summary.values())
    warmups = sum(s["warmups"] for s in summary.values())
    if analysed == 0:
        raise ValueError(f"no trials to analyse: {len(rows)} rows, {errors} with an error, {warmups} "
                         f"warm-ups; run (or fix) the study's trials first")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plot_completion(rows, out / COMPLETION_PNG, include_warmups)
    plot_failures(rows, out / FAILURES_PNG, summary=summary)
    fits = failure_models(rows, include_warmups)

    present = {c: s for c, s in summary.items() if s["trials"]}
    excluded = [f"{n} {what}" for n, what in ((errors, "with an error"), (warmups, "warm-ups")) if n]
    counts = ", ".join(f"{label(c)}: {s['trials']}" for c, s in present.items())
    lines = [f"{analysed} trials in {len(present)} condition{'s' if len(present) > 1 else ''} ({counts})"
             + (f"; excluded: {', '.join(excluded)}" if excluded else "") + ".", ""]
    truncated = sum(s["truncated"] for s in present.values())
    if truncated:
        lines += [f"{truncated} trial logs are truncated (the writer stopped before closing them); they "
                  "count up to where they end.", ""]
    lines += [f"{h} Findings", "", *(f"- {sentence}" for sentence in findings(fits, present)), ""]
    header, cells = _condition_cells(summary)
    lines += [f"{h} Per condition", "", _markdown_table(header, cells), ""]
    lines += [f"{h} Completion over time", "", f"![Completion over time]({COMPLETION_PNG})", "",
              *_completion_lines(summary, completion_tests(rows, include_warmups))]
    lines += [f"{h} Failure counts", ""]
    for metric, noun in FAILURE_METRICS.items():
        lines.append(f"{h}# {noun.capitalize()} per trial")
        lines.append("")
        if metric not in fits:
            lines += ["Only one condition: no ratios.", ""]
            continue
        lines += ["Estimated marginal means:", "", means_table(fits[metric]), "",
                  "Rate ratios:", "", ratio_table(fits[metric]), ""]
    lines += [f"![Failures per trial]({FAILURES_PNG})", ""]
    error_rows = [r for r in rows if is_error(r)]
    if error_rows:
        lines += [f"{h} Trials with an error", ""]
        for r in error_rows:
            name = r.get("file") or r.get("trial") or "(unnamed trial)"
            message = " ".join(str(r["error"]).split())
            lines.append(f"- {label(condition_of(r))} {name}: {message[:200]}")
        lines.append("")
    lines += [f"{h} Methods", "", *(f"- {m}" for m in _methods(n_boot, seed, include_warmups, fits)), ""]
    return lines


def write_report(source: Source, out_dir: str | os.PathLike[str], title: str, command: str | None = None,
                 n_boot: int = 2000, seed: int = 0, include_warmups: bool = False,
                 selection: RowSelection | None = None) -> Path:
    """Write ``report.md``, ``completion.png`` and ``failures.png`` into out_dir (created); returns the
    report's path. `selection`: the rows analysed (default all), said in the report. Raises
    ValueError when no trial is left to analyse."""
    rows, left = (selection or RowSelection()).apply(load_rows(source))
    lines = [f"# {title}", ""]
    if command:
        lines += [f"Produced by `{command}`.", ""]
    if selection is not None:
        lines += [selection.describe(left), ""]
    lines += analysis_lines(rows, out_dir, n_boot, seed, include_warmups)
    path = Path(out_dir) / "report.md"
    path.write_text("\n".join(lines))
    return path


# ------------------------------------------------------------------------------------------------- CLI


DESCRIPTION = ("Analyse a study: per-condition table, failure ratios, completion over time; writes "
               "report.md and two PNGs.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `teleop-drake analyze` (its subcommand and this module's `main`)."""
    parser.add_argument("dir", help="study directory (summary.csv, else *.arrows trial logs) or a CSV")
    parser.add_argument("--out", help="output directory (default: DIR/analysis)")
    parser.add_argument("--title", help="report title (default: from DIR)")
    parser.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples (default 2000)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument("--include-warmups", action="store_true", help="analyse warm-up trials too")
    parser.add_argument("--skill", dest="skills", action="append", default=None, metavar="SPEC",
                        help="analyse only the rows of this skill spec, repeat for several (default: "
                        "a simstudy DIR's main skill from its study.json, else every row)")
    parser.add_argument("--conditions", type=_comma_list, default=None, metavar="A,B,...",
                        help="analyse only these conditions (default: a simstudy DIR's main conditions "
                        "from its study.json, so no control rows; else every row)")


def _comma_list(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError("expected a comma-separated list, e.g. con,imp,exp")
    return values


def command_line(args) -> str:
    """The `teleop-drake analyze` command that gives this report, for its first lines: DIR and every
    option whose value is not the default."""
    words = ["teleop-drake", "analyze", args.dir]
    for option, value in (("--out", args.out), ("--title", args.title)):
        if value is not None:
            words += [option, value]
    for option, value, default in (("--n-boot", args.n_boot, 2000), ("--seed", args.seed, 0)):
        if value != default:
            words += [option, str(value)]
    if args.include_warmups:
        words.append("--include-warmups")
    for skill in args.skills or ():
        words += ["--skill", skill]
    if args.conditions is not None:
        words += ["--conditions", ",".join(args.conditions)]
    return shlex.join(words)


def selection_from_arguments(args, base: Path, rows: Sequence[Row]) -> RowSelection:
    """--skill and --conditions, each defaulting to the study.json of `base` (a simstudy directory).
    Raises UsageError when study.json is unreadable or the selection keeps no row, naming the skills
    and conditions the rows have."""
    try:
        study = study_selection(base) if base.is_dir() else RowSelection()
    except ValueError as e:
        raise UsageError(str(e)) from None
    skills = tuple(args.skills) if args.skills else study.skills
    conditions = tuple(args.conditions) if args.conditions else study.conditions
    origins = [origin for given, origin in ((args.skills, "--skill"), (args.conditions, "--conditions"))
               if given]
    if len(origins) < 2 and study.origin and (study.skills or study.conditions):
        origins.append(study.origin)
    selection = RowSelection(skills, conditions, "; ".join(origins))
    if rows and not selection.apply(rows)[0]:
        have_skills = sorted({str(r.get("skill")) for r in rows if _present(r.get("skill"))})
        have_conditions = ordered_conditions(condition_of(r) for r in rows)
        raise UsageError(f"no row of {base} has {selection.what()}; the "
                         f"rows have skills {', '.join(have_skills) or '(none)'} and conditions "
                         f"{', '.join(have_conditions)}: pass --skill and --conditions from those")
    return selection


def run(args) -> int:
    """Read DIR's trials, write the report and plots into --out, print the per-condition table.
    Raises UsageError (one line, naming the fix) when DIR is missing or holds no trials."""
    from teleop_drake.study.data.trial_log import TrialLogError

    if args.n_boot < 1:
        raise UsageError("--n-boot must be at least 1")
    source = Path(args.dir)
    try:
        rows = load_rows(source)
    except TrialLogError as e:
        raise UsageError(f"{e}; remove or fix that log, or write a summary.csv") from None
    except ValueError as e:  # load_rows's missing DIR
        raise UsageError(str(e)) from None
    if not rows:
        raise UsageError(f"no trials in {source}: expected summary.csv or *.arrows trial logs there; "
                         f"run the study into it first or pass the directory that holds them")
    base = source if source.is_dir() else source.parent
    out = Path(args.out) if args.out else base / "analysis"
    title = args.title or f"Study analysis: {source.resolve().name}"
    selection = selection_from_arguments(args, base, rows)
    try:
        report = write_report(rows, out, title, command_line(args), args.n_boot, args.seed,
                              args.include_warmups, selection)
    except ValueError as e:  # every trial excluded
        raise UsageError(str(e)) from None
    rows = selection.apply(rows)[0]
    surveys = sorted(base.rglob("*_questionnaires.arrows")) if base.is_dir() else []
    if surveys:  # a session study: the participants' answers join the report
        from teleop_drake.study.analysis.survey import survey_report
        from teleop_drake.study.questionnaires.items import load_answers

        text = survey_report([load_answers(path) for path in surveys])
        with open(report, "a") as f:
            f.write(f"\n## Questionnaires\n\n{text}\n")
        print(text)
    print(format_condition_table(condition_summary(rows, args.n_boot, args.seed, args.include_warmups)))
    print(f"wrote {report}, {out / COMPLETION_PNG} and {out / FAILURES_PNG}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m teleop_drake.study.analysis.report`, as `teleop-drake analyze`; a bad argument or
    a DIR without trials exits with status 2 and the usage."""
    return run_script("teleop-drake analyze", DESCRIPTION, add_arguments, run, argv)


if __name__ == "__main__":
    sys.exit(main())
