"""The analysis of a study (human or synthetic) from its per-trial metrics rows
(`teleop_drake.study.data.metrics`), mirroring what "Fast Explicit-Input Assistance for Teleoperation in
Clutter" reports: its Table "Failure Counts" (ratios of mean pick and place failures per trial between
conditions, with 95% confidence intervals and p-values) and its survival figure (the fraction of
trials completed over time, 1 - Kaplan-Meier).

The paper fits Poisson GLMMs with participant random effects (and Tukey-adjusted pairwise tests); this
module is deliberately model-free and dependency-free (numpy only):

- completion rate: Wilson score 95% interval;
- means per trial (failures, assists, assist time, towers) and completion times: bootstrap percentile
  95% intervals, resampling trials within the condition (completion times: the completed trials);
- ratios of mean per trial between two conditions: paired bootstrap when the trials pair up (see
  `pair_trials`), else independent resampling within each condition; p-value from the exact
  conditional binomial test of equal Poisson rates (`poisson_rate_test`), no multiplicity adjustment;
- completion over time: the product-limit (Kaplan-Meier) estimate, a trial that did not complete
  censored at its duration; 95% band from Greenwood's variance on the log scale (R survival's default).

Trials with an ``error`` set are excluded (and counted), as are warm-ups (a ``trial`` name containing
"warmup": a different task and time limit) unless ``include_warmups``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import shlex
import sys
import warnings
import zlib
from collections.abc import Iterable, Sequence
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from teleop_drake.errors import UsageError, run_script
from teleop_drake.study.data.metrics import metrics_for_logs

Row = dict[str, Any]
Source = str | os.PathLike[str] | Iterable[Row]

LEVEL = 0.95
Z95 = 1.959963984540054  # standard normal 97.5% quantile
ALPHA = 0.05
PAIR_FIELDS = ("config", "seed", "skill", "index")
CONDITION_ORDER = ("con", "imp", "exp")  # tables and plots; ratios are listed exp/imp, exp/con, imp/con
CONDITION_COLOURS = {"con": "#7f7f7f", "imp": "#ff7f0e", "exp": "#1f77b4"}
_OTHER_COLOURS = ("#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
# read_metrics_csv keeps these as text (a config "1" stays "1", as trial_metrics writes it).
TEXT_COLUMNS = frozenset({"file", "participant", "condition", "config", "trial", "error", "skill"})
PER_TRIAL_METRICS = {  # condition_summary key -> row column
    "pick_failures": "pick_failures",
    "place_failures": "place_failures",
    "assist_engagements": "assist_engagements",
    "assist_time": "assist_time",
}
TOWER_COLUMN = "count_tower"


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
    back. Columns in TEXT_COLUMNS (file, participant, condition, config, trial, error, skill) stay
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


def _times(rows: Sequence[Row]) -> tuple[np.ndarray, np.ndarray]:
    """(time, completed): the completion time of a completed trial, else its duration (censored)."""
    done = np.array([bool(r.get("completion")) for r in rows], dtype=bool)
    times = np.array([float(r["completion_time"]) if d and _present(r.get("completion_time"))
                      else float(r.get("duration") or 0.0) for r, d in zip(rows, done)], dtype=float)
    return times, done


# ------------------------------------------------------------------------------------------ statistics


def _rng(seed: int, *names: str) -> np.random.Generator:
    """A generator for one statistic: reproducible for a seed, independent of the order of the
    computations (names hashed with crc32, not Python's randomised hash)."""
    return np.random.default_rng([int(seed), *(zlib.crc32(n.encode()) for n in names)])


def _nanmean(x: np.ndarray, axis: int | None = None) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # mean of an all-NaN slice is NaN
        return np.nanmean(x, axis=axis)


def percentile_ci(samples: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    """Percentile interval of bootstrap samples, NaN samples (undefined, e.g. 0/0) dropped. Linear
    interpolation, or none (inverted CDF) when some samples are infinite."""
    s = np.asarray(samples, dtype=float)
    s = s[~np.isnan(s)]
    if s.size == 0:
        return (math.nan, math.nan)
    q = [(1 - level) / 2, (1 + level) / 2]
    lo, hi = np.quantile(s, q, method="linear" if np.isfinite(s).all() else "inverted_cdf")
    return (float(lo), float(hi))


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (95% for the default z)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


def _mean_stats(values: np.ndarray, idx: np.ndarray) -> dict[str, Any]:
    """Mean, standard error, bootstrap percentile CI (resamples idx: n_boot x n) and total."""
    n = int(np.sum(~np.isnan(values)))
    mean = float(_nanmean(values)) if n else math.nan
    se = float(np.nanstd(values, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    ci = percentile_ci(_nanmean(values[idx], axis=1)) if n else (math.nan, math.nan)
    return {"n": n, "mean": mean, "se": se, "ci": ci, "total": float(np.nansum(values))}


def poisson_rate_test(count_a: int, exposure_a: float, count_b: int, exposure_b: float) -> float:
    """Exact two-sided p-value for equal Poisson rates, count_a / exposure_a vs count_b / exposure_b:
    conditional on the total N = count_a + count_b, count_a ~ Binomial(N, exposure_a / (exposure_a +
    exposure_b)) under the null; the p-value sums the probabilities of the outcomes no more likely than
    the one observed (as R's poisson.test / binom.test, relative tolerance 1e-7)."""
    if exposure_a <= 0 or exposure_b <= 0:
        raise ValueError("exposures must be positive")
    if count_a < 0 or count_b < 0 or count_a != int(count_a) or count_b != int(count_b):
        raise ValueError(f"counts must be non-negative integers, got {count_a} and {count_b}")
    count_a, count_b = int(count_a), int(count_b)
    n = count_a + count_b
    if n == 0:
        return 1.0
    p0 = exposure_a / (exposure_a + exposure_b)
    k = np.arange(n + 1)
    log_choose = math.lgamma(n + 1) - np.array([math.lgamma(i + 1) + math.lgamma(n - i + 1) for i in k])
    pmf = np.exp(log_choose + k * math.log(p0) + (n - k) * math.log1p(-p0))
    return float(min(1.0, pmf[pmf <= pmf[count_a] * (1 + 1e-7)].sum()))


def kaplan_meier(times: Sequence[float], completed: Sequence[bool]) -> tuple[np.ndarray, np.ndarray]:
    """Product-limit estimate of the fraction of trials NOT yet completed over time.

    times: the completion time of a completed trial, else the time it was censored (its duration).
    Returns (t, survival), the corners of the right-continuous step function: t[0] = 0, survival[0] =
    1, then one entry per distinct completion time t_j, survival *= 1 - d_j / n_j (d_j completions at
    t_j, n_j trials with time >= t_j: a trial censored at t_j is still at risk at t_j). S(t) =
    survival[i] for t[i] <= t < t[i+1] (`step_value`)."""
    t_all = np.asarray(times, dtype=float)
    done = np.asarray(completed, dtype=bool)
    if t_all.shape != done.shape or t_all.ndim != 1:
        raise ValueError("times and completed must be 1-D and of the same length")
    if np.isnan(t_all).any() or (t_all < 0).any():
        raise ValueError("times must be non-negative numbers")
    t, s, survival = [0.0], [1.0], 1.0
    for tj in np.unique(t_all[done]):
        at_risk = int(np.sum(t_all >= tj))
        completions = int(np.sum(done & (t_all == tj)))
        survival *= 1 - completions / at_risk
        t.append(float(tj))
        s.append(survival)
    return np.asarray(t), np.asarray(s)


def completion_curve(times: Sequence[float], completed: Sequence[bool]) -> tuple[np.ndarray, np.ndarray]:
    """(t, 1 - Kaplan-Meier survival): the estimated fraction of trials completed by time t."""
    t, survival = kaplan_meier(times, completed)
    return t, 1 - survival


def step_value(t: np.ndarray, y: np.ndarray, query: float | np.ndarray) -> Any:
    """Value at `query` of the right-continuous step function with corners (t, y); y[0] before t[0]."""
    i = np.searchsorted(np.asarray(t), query, side="right") - 1
    return np.asarray(y)[np.maximum(i, 0)]


def kaplan_meier_band(times: Sequence[float], completed: Sequence[bool],
                      z: float = Z95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, lower, upper) pointwise 95% band of the survival, on the corners of `kaplan_meier`:
    exp(log S +- z se), se^2 = sum d_j / (n_j (n_j - d_j)) (Greenwood); NaN where S = 0."""
    t, survival = kaplan_meier(times, completed)
    t_all, done = np.asarray(times, dtype=float), np.asarray(completed, dtype=bool)
    var, lower, upper = 0.0, [1.0], [1.0]
    for tj, s in zip(t[1:], survival[1:]):
        n = np.sum(t_all >= tj)
        d = np.sum(done & (t_all == tj))
        var = var + d / (n * (n - d)) if n > d else math.inf
        if s <= 0 or not math.isfinite(var):
            lower.append(math.nan)
            upper.append(math.nan)
        else:
            lower.append(s * math.exp(-z * math.sqrt(var)))
            upper.append(min(1.0, s * math.exp(z * math.sqrt(var))))
    return t, np.asarray(lower), np.asarray(upper)


def condition_summary(source: Source, n_boot: int = 2000, seed: int = 0,
                      include_warmups: bool = False) -> dict[str, dict[str, Any]]:
    """Per condition (ordered con, imp, exp, others): trials analysed, errors and warm-ups excluded,
    truncated logs, completions; completion_rate with its Wilson score 95% interval
    (completion_rate_ci); completion_time among the completed trials (seconds: n, median, mean, each
    with a bootstrap percentile 95% CI resampling the completed trials); km_median_time, the time by
    which the Kaplan-Meier estimate reaches half completed (None if it never does); and per trial
    (n, mean, se, ci: bootstrap percentile 95% resampling the condition's trials, total)
    pick_failures, place_failures, assist_engagements, assist_time, and towers (count_tower) when that
    column exists. Stats are None for a condition without analysed trials."""
    if n_boot < 1:
        raise ValueError("n_boot must be at least 1")
    groups, excluded = _select(source, include_warmups)
    has_towers = any(TOWER_COLUMN in r for rows in groups.values() for r in rows)
    summary: dict[str, dict[str, Any]] = {}
    for condition, rows in groups.items():
        n = len(rows)
        stats: dict[str, Any] = {"trials": n, **excluded[condition],
                                 "truncated": sum(bool(r.get("truncated")) for r in rows)}
        metrics = [*PER_TRIAL_METRICS, *(["towers"] if has_towers else [])]
        if n == 0:
            stats |= {"completed": 0, "completion_rate": None, "completion_rate_ci": None,
                      "completion_time": None, "km_median_time": None, **dict.fromkeys(metrics)}
            summary[condition] = stats
            continue
        times, done = _times(rows)
        k = int(done.sum())
        stats |= {"completed": k, "completion_rate": k / n, "completion_rate_ci": wilson_interval(k, n)}
        completed_times = times[done]
        if k:
            idx = _rng(seed, "completion_time", condition).integers(0, k, size=(n_boot, k))
            boot = completed_times[idx]
            stats["completion_time"] = {
                "n": k, "median": float(np.median(completed_times)),
                "median_ci": percentile_ci(np.median(boot, axis=1)),
                "mean": float(completed_times.mean()), "mean_ci": percentile_ci(boot.mean(axis=1))}
        else:
            stats["completion_time"] = None
        t, survival = kaplan_meier(times, done)
        reached = np.nonzero(survival <= 0.5)[0]
        stats["km_median_time"] = float(t[reached[0]]) if reached.size else None
        idx = _rng(seed, "per_trial", condition).integers(0, n, size=(n_boot, n))
        columns = PER_TRIAL_METRICS | ({"towers": TOWER_COLUMN} if has_towers else {})
        for key, column in columns.items():
            stats[key] = _mean_stats(_values(rows, column), idx)
        summary[condition] = stats
    return summary


def pair_trials(rows_a: Sequence[Row], rows_b: Sequence[Row]) -> tuple[tuple[str, ...] | None,
                                                                         list[tuple[int, int]]]:
    """(key fields, [(i, j)]) pairing rows_a[i] with rows_b[j], or (None, []) when they do not pair.

    Keys: those of PAIR_FIELDS (config, seed, skill, index) present in every row of both conditions,
    led by participant when it is present everywhere and varies (a human study: then, if the full key
    matches no pairs, participant alone, as each participant did each condition once on a different
    configuration). A key is used when it is unique within each condition and matches >= 2 pairs;
    unmatched trials are left out of a paired comparison."""
    both = [*rows_a, *rows_b]
    fields = tuple(f for f in PAIR_FIELDS if all(_present(r.get(f)) for r in both))
    candidates = [fields] if fields else []
    if all(_present(r.get("participant")) for r in both) and len({str(r["participant"]) for r in both}) > 1:
        candidates = [("participant", *fields), ("participant",)]
    for keys in candidates:
        keys_a = [tuple(str(r[f]) for f in keys) for r in rows_a]
        keys_b = [tuple(str(r[f]) for f in keys) for r in rows_b]
        if len(set(keys_a)) < len(keys_a) or len(set(keys_b)) < len(keys_b):
            continue
        index_b = {key: j for j, key in enumerate(keys_b)}
        pairs = [(i, index_b[key]) for i, key in enumerate(keys_a) if key in index_b]
        if len(pairs) >= 2:
            return keys, pairs
    return None, []


def _ratio(num: Any, den: Any) -> Any:
    with np.errstate(divide="ignore", invalid="ignore"):  # x/0 = inf, 0/0 = NaN (undefined)
        return np.divide(num, den)


def _count_total(values: np.ndarray) -> int | None:
    total = float(np.nansum(values))
    ok = np.isnan(values).sum() == 0 and (values >= 0).all() and all(float(v).is_integer() for v in values)
    return int(round(total)) if ok else None


def _ratio_result(a: str, b: str, metric: str, xa: np.ndarray, xb: np.ndarray, boot: np.ndarray,
                  keys: tuple[str, ...] | None, n_pairs: int) -> dict[str, Any]:
    def se(x: np.ndarray) -> float:
        return float(np.std(x, ddof=1) / math.sqrt(len(x))) if len(x) > 1 else math.nan
    total_a, total_b = _count_total(xa), _count_total(xb)
    p = (poisson_rate_test(total_a, len(xa), total_b, len(xb))
         if total_a is not None and total_b is not None else None)
    return {"a": a, "b": b, "metric": metric, "n_a": len(xa), "n_b": len(xb),
            "mean_a": float(xa.mean()), "mean_b": float(xb.mean()), "se_a": se(xa), "se_b": se(xb),
            "total_a": float(xa.sum()), "total_b": float(xb.sum()),
            "ratio": float(_ratio(xa.mean(), xb.mean())), "ci": percentile_ci(boot), "p": p,
            "paired": keys is not None, "pair_keys": keys, "n_pairs": n_pairs}


def pairwise_ratios(source: Source, metric: str, n_boot: int = 2000, seed: int = 0,
                    include_warmups: bool = False) -> dict[tuple[str, str], dict[str, Any]]:
    """For every ordered pair of conditions (A, B), the ratio of mean `metric` (a row column, e.g.
    pick_failures) per trial, A/B, keyed (A, B) (the paper's orientation, `ratio_order`, first):
    a, b, n_a, n_b, mean_a, mean_b, se_a, se_b, total_a, total_b, ratio, ci, p, paired, pair_keys,
    n_pairs.

    ci: bootstrap percentile 95% interval, n_boot resamples. Paired bootstrap (resampling pairs) when
    the trials pair (`pair_trials`), the estimate and test then using the paired trials only; else
    trials resampled independently within each condition. Resamples where both means are 0 (ratio
    undefined) are dropped; B's mean 0 gives an infinite ratio.
    p: exact conditional binomial test of equal Poisson rates on the total counts, exposure = number of
    trials (`poisson_rate_test`), two-sided, unadjusted for multiple comparisons; None when the metric
    is not a count. (B, A) uses the same resamples as (A, B), so its CI is the reciprocal."""
    if n_boot < 1:
        raise ValueError("n_boot must be at least 1")
    groups, _ = _select(source, include_warmups)
    groups = {c: rows for c, rows in groups.items() if rows}
    out: dict[tuple[str, str], dict[str, Any]] = {}
    pairs = ratio_order(groups)
    for a, b in pairs:
        rng = _rng(seed, "ratio", metric, a, b)
        keys, matched = pair_trials(groups[a], groups[b])
        va, vb = _values(groups[a], metric), _values(groups[b], metric)
        if keys is not None:
            xa, xb = va[[i for i, _ in matched]], vb[[j for _, j in matched]]
            idx = rng.integers(0, len(matched), size=(n_boot, len(matched)))
            boot_a, boot_b = xa[idx].mean(axis=1), xb[idx].mean(axis=1)
        else:
            xa, xb = va, vb
            boot_a = xa[rng.integers(0, len(xa), size=(n_boot, len(xa)))].mean(axis=1)
            boot_b = xb[rng.integers(0, len(xb), size=(n_boot, len(xb)))].mean(axis=1)
        out[(a, b)] = _ratio_result(a, b, metric, xa, xb, _ratio(boot_a, boot_b), keys, len(matched))
        out[(b, a)] = _ratio_result(b, a, metric, xb, xa, _ratio(boot_b, boot_a), keys, len(matched))
    return {key: out[key] for key in [*pairs, *((b, a) for a, b in pairs)]}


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
    if p is None:
        return "-"
    return "< 0.001" if p < 0.001 else f"{p:.2g}"


def _p_phrase(p: float | None) -> str:
    text = fmt_p(p)
    return f"p {text}" if text.startswith("<") else f"p = {text}"


def _ci(ci: tuple[float, float] | None, scale: float = 1.0, digits: int = 3) -> str:
    if ci is None:
        return "-"
    return f"[{fmt(ci[0] * scale, digits)}, {fmt(ci[1] * scale, digits)}]"


def _ratio_ci(r: dict[str, Any]) -> str:
    return f"{fmt_ratio(r['ratio'])} [{fmt_ratio(r['ci'][0])}, {fmt_ratio(r['ci'][1])}]"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def label(condition: str) -> str:
    return condition.upper()


def _mean_ci(stats: dict[str, Any] | None) -> str:
    return "-" if stats is None else f"{fmt(stats['mean'])} {_ci(stats['ci'])}"


def _condition_cells(summary: dict[str, dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    towers = any(s.get("towers") is not None for s in summary.values())
    header = ["condition", "trials", "completion rate [95% CI]", "median time, min [95% CI]",
              "pick failures/trial [95% CI]", "place failures/trial [95% CI]", "assists/trial",
              "assist time/trial, s", *(["towers/trial"] if towers else [])]
    lines = []
    for condition, s in summary.items():
        ct = s["completion_time"]
        rate = "-" if s["completion_rate"] is None else (
            f"{_pct(s['completion_rate'])} [{_pct(s['completion_rate_ci'][0])}, "
            f"{_pct(s['completion_rate_ci'][1])}]")
        time = "-" if ct is None else f"{fmt(ct['median'] / 60)} {_ci(ct['median_ci'], 1 / 60)}"
        assists, assist_time = s["assist_engagements"], s["assist_time"]
        lines.append([label(condition), str(s["trials"]), rate, time, _mean_ci(s["pick_failures"]),
                      _mean_ci(s["place_failures"]), "-" if assists is None else fmt(assists["mean"]),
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


def _pairing_text(r: dict[str, Any]) -> str:
    if r["paired"]:
        return f"paired on {', '.join(r['pair_keys'])} ({r['n_pairs']} pairs)"
    return f"unpaired ({r['n_a']} vs {r['n_b']} trials)"


def ratio_table(ratios: dict[tuple[str, str], dict[str, Any]]) -> str:
    """Markdown table of the paper-oriented pairs (`ratio_order`) of `pairwise_ratios`' result."""
    header = ["A", "B", "M_A (SE_A)", "M_B (SE_B)", "M_A/M_B [95% CI]", "p", "trials"]
    conditions = {c for pair in ratios for c in pair}
    lines = []
    for a, b in ratio_order(conditions):
        r = ratios[(a, b)]
        lines.append([label(a), label(b), f"{fmt(r['mean_a'])} ({fmt(r['se_a'], 2)})",
                      f"{fmt(r['mean_b'])} ({fmt(r['se_b'], 2)})", _ratio_ci(r),
                      fmt_p(r["p"]), _pairing_text(r)])
    return _markdown_table(header, lines)


def compare(r: dict[str, Any], noun: str = "pick failures") -> str:
    """One sentence stating, from a `pairwise_ratios` result, whether A has fewer or more `noun` than
    B: both the 95% CI excluding 1 and p < 0.05 are required; neither: no evidence of a difference;
    one only: inconclusive."""
    a, b = label(r["a"]), label(r["b"])
    singular = noun[:-1] if noun.endswith("s") else noun
    head = f"{a}/{b} {singular.replace(' ', '-')} ratio {_ratio_ci(r)}, {_p_phrase(r['p'])}"
    lo, hi = r["ci"]
    significant = r["p"] is not None and r["p"] < ALPHA
    if r["total_a"] == 0 and r["total_b"] == 0:
        return f"{a} and {b} have no {noun} at all: no evidence of a difference."
    if significant and hi < 1:
        return f"{head}: {a} has fewer {noun} than {b}."
    if significant and lo > 1:
        return f"{head}: {a} has more {noun} than {b}."
    if not significant and not (hi < 1 or lo > 1):
        return f"{head}: no evidence of a difference in {noun} between {a} and {b}."
    why = ("the 95% CI excludes 1 but the Poisson test gives p >= 0.05" if not significant
           else "the Poisson test gives p < 0.05 but the 95% CI includes 1")
    return f"{head}: inconclusive whether {a} and {b} differ in {noun} ({why})."


def findings(ratios_by_noun: dict[str, dict[tuple[str, str], dict[str, Any]]],
             conditions: Iterable[str] = ()) -> list[str]:
    """The EXP vs IMP and EXP vs CON sentences (`compare`) for each metric's ratios, by noun.
    `conditions`: those with analysed trials (to name the missing ones), else those in the ratios."""
    out = []
    analysed = list(conditions)
    for noun, ratios in ratios_by_noun.items():
        conditions = {c.lower(): c for c in analysed or [c for pair in ratios for c in pair]}
        for other in ("imp", "con"):
            if "exp" not in conditions or other not in conditions:
                missing = [label(c) for c in ("exp", other) if c not in conditions]
                out.append(f"EXP vs {label(other)} ({noun}): not computed, the data have no "
                           f"{' or '.join(missing)} trials.")
                continue
            out.append(compare(ratios[(conditions["exp"], conditions[other])], noun))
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
    """PNG: per condition, the fraction of trials completed over simulated time (1 - Kaplan-Meier, a
    step line to the condition's last trial end) with its 95% band; x marks trials that ended without
    completion."""
    groups, _ = _select(source, include_warmups)
    groups = {c: rows for c, rows in groups.items() if rows}
    fig = _figure()
    ax = fig.add_subplot()
    for condition, rows in groups.items():
        times, done = _times(rows)
        colour_ = colour(condition, list(groups))
        t, completed = completion_curve(times, done)
        end = max(float(times.max()), float(t[-1]))
        x = np.append(t, end) / 60
        ax.step(x, 100 * np.append(completed, completed[-1]), where="post", color=colour_, linewidth=2,
                label=f"{label(condition)} ({int(done.sum())}/{len(rows)} completed)")
        _, lower, upper = kaplan_meier_band(times, done)
        low, high = 1 - np.append(upper, upper[-1]), 1 - np.append(lower, lower[-1])
        ax.fill_between(x, 100 * low, 100 * high, step="post", color=colour_, alpha=0.12, linewidth=0)
        censored = times[~done]
        if censored.size:
            ax.plot(censored / 60, 100 * step_value(t, completed, censored), "x", color=colour_,
                    markersize=7, markeredgewidth=1.5)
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


def _methods(n_boot: int, seed: int, include_warmups: bool) -> list[str]:
    return [
        "Trials with an error are excluded" + ("" if include_warmups else
                                               ", as are warm-ups (a trial name containing 'warmup')") + ".",
        "Completion rate: Wilson score 95% interval.",
        f"Means per trial and completion times: bootstrap percentile 95% intervals ({n_boot} resamples "
        f"of the condition's trials, seed {seed}); completion times are of the completed trials only "
        "(the completion plot accounts for the others).",
        "Ratios M_A/M_B of mean per trial: bootstrap percentile 95% intervals, paired (resampling matched "
        "trials) when trials match across the two conditions on the fields shown, else resampling each "
        "condition's trials independently. Matching fields: config, seed, skill and index where every "
        "trial has them (led by participant where that varies, or participant alone: a human study); "
        "a paired comparison uses the matched trials only.",
        "p: exact two-sided conditional binomial test of equal Poisson rates on the total counts, "
        "exposure = number of trials (as R's poisson.test); not adjusted for multiple comparisons.",
        "A difference is stated when p < 0.05 and the 95% CI excludes 1; neither: no evidence of a "
        "difference.",
        "Completion over time: Kaplan-Meier product-limit estimate, a trial that did not complete censored "
        "at its duration; band: Greenwood variance on the log scale (R survival's default).",
        "The paper instead fits Poisson GLMMs with participant random effects (pick failures: also order, "
        "configuration and zero inflation) and reports Tukey-adjusted tests; the numbers here are the "
        "model-free counterparts.",
    ]


def write_report(source: Source, out_dir: str | os.PathLike[str], title: str, command: str | None = None,
                 n_boot: int = 2000, seed: int = 0, include_warmups: bool = False) -> Path:
    """Write ``report.md``, ``completion.png`` and ``failures.png`` into out_dir (created); returns the
    report's path. Raises ValueError when no trial is left to analyse."""
    rows = load_rows(source)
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
    ratios = {noun: pairwise_ratios(rows, metric, n_boot, seed, include_warmups)
              for metric, noun in (("pick_failures", "pick failures"), ("place_failures", "place failures"))}

    present = {c: s for c, s in summary.items() if s["trials"]}
    lines = [f"# {title}", ""]
    if command:
        lines += [f"Produced by `{command}`.", ""]
    excluded = [f"{n} {what}" for n, what in ((errors, "with an error"), (warmups, "warm-ups")) if n]
    counts = ", ".join(f"{label(c)}: {s['trials']}" for c, s in present.items())
    lines += [f"{analysed} trials in {len(present)} condition{'s' if len(present) > 1 else ''} ({counts})"
              + (f"; excluded: {', '.join(excluded)}" if excluded else "") + ".", ""]
    truncated = sum(s["truncated"] for s in present.values())
    if truncated:
        lines += [f"{truncated} trial logs are truncated (the writer stopped before closing them); they "
                  "count up to where they end.", ""]
    lines += ["## Findings", "", *(f"- {sentence}" for sentence in findings(ratios, present)), ""]
    header, cells = _condition_cells(summary)
    lines += ["## Per condition", "", _markdown_table(header, cells), ""]
    km = [f"{label(c)} {fmt(s['km_median_time'] / 60)} min" for c, s in present.items()
          if s["km_median_time"] is not None]
    lines += ["## Completion over time", "", f"![Completion over time]({COMPLETION_PNG})", "",
              "Time by which half the trials completed (Kaplan-Meier): "
              + ("; ".join(km) if km else "not reached in any condition") + ".", ""]
    lines += ["## Failure counts", ""]
    for noun, r in ratios.items():
        lines += [f"### {noun.capitalize()} per trial", "",
                  ratio_table(r) if r else "Only one condition: no ratios.", ""]
    lines += [f"![Failures per trial]({FAILURES_PNG})", ""]
    error_rows = [r for r in rows if is_error(r)]
    if error_rows:
        lines += ["## Trials with an error", ""]
        for r in error_rows:
            name = r.get("file") or r.get("trial") or "(unnamed trial)"
            message = " ".join(str(r["error"]).split())
            lines.append(f"- {label(condition_of(r))} {name}: {message[:200]}")
        lines.append("")
    lines += ["## Methods", "", *(f"- {m}" for m in _methods(n_boot, seed, include_warmups)), ""]
    path = out / "report.md"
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
    return shlex.join(words)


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
    try:
        report = write_report(rows, out, title, command_line(args), args.n_boot, args.seed,
                              args.include_warmups)
    except ValueError as e:  # every trial excluded
        raise UsageError(str(e)) from None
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
