"""Survey scores as in the paper (Appendix C): NASA-TLX workload, the assistance composite and
understanding with linear mixed models by condition, and the forced-choice preference counts with a
multinomial test against even preferences and pairwise exact binomial tests with Holm-Bonferroni
correction (the tests: `teleop_drake.study.analysis.models`).

- Workload (per participant and condition) = mean of Q1-Q6 on the 7-point scale, with Q4
  ("How successful were you...", anchored 1 = Failure .. 7 = Perfect) reversed as
  ``(SCALE_MIN + SCALE_MAX) - value = 8 - value``, the TLX convention that high = more workload.
- Assistance composite = mean of Q7, Q8, Q10; understanding = Q9 alone (the paper's EFA found
  Q9 of low communality).
- Workload and composite by condition: score ~ condition + (1 | participant), statsmodels MixedLM
  (REML), estimated means and pairwise differences with Wald 95% intervals and Holm-adjusted p
  (`models.condition_lmm`; the paper's Kenward-Roger degrees of freedom are not in statsmodels).
- Preferences: for each of EQ0-EQ4, counts per condition (each participant's choice of a system
  mapped back to the condition it stood for); an exact multinomial test of even preferences
  (`models.multinomial_test`); for each pair (A, B) a two-sided exact binomial test of C_A out of
  C_A + C_B against 1/2, with Holm-Bonferroni adjustment over the three pairs of that question, and
  a Clopper-Pearson 95% interval of C_A / (C_A + C_B) (`models.pairwise_preferences`).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable

from teleop_drake.study.analysis import models
from teleop_drake.study.questionnaires.items import (
    AFTER_CONDITION,
    END_OF_SESSION,
    PREFERENCE_CODES,
    SCALE_MAX,
    SCALE_MIN,
    TLX_CODES,
    Answers,
)

CONDITIONS = ("exp", "imp", "con")
# The pairs in the order of the paper's preference tables.
PAIRS = (("exp", "con"), ("exp", "imp"), ("con", "imp"))
LMM_PAIRS = (("exp", "imp"), ("exp", "con"), ("imp", "con"))  # as the paper's workload table
COMPOSITE_CODES = ("Q7", "Q8", "Q10")
UNDERSTANDING_CODE = "Q9"
REVERSED_TLX = ("Q4",)


def _number(text: str) -> float | None:
    try:
        return float(text) if text != "" else None
    except ValueError:
        return None


def tlx_workload(values: dict[str, float]) -> float:
    """Mean of Q1-Q6 with Q4 reversed (8 - value). Raises KeyError if an item is missing."""
    scores = [(SCALE_MIN + SCALE_MAX - values[c]) if c in REVERSED_TLX else values[c] for c in TLX_CODES]
    return sum(scores) / len(scores)


def assistance_composite(values: dict[str, float]) -> float:
    return sum(values[c] for c in COMPOSITE_CODES) / len(COMPOSITE_CODES)


def _condition_values(answers: Answers, condition: str) -> dict[str, float]:
    out = {}
    for (stage, cond, code), text in answers.values.items():
        if stage == AFTER_CONDITION and cond == condition:
            number = _number(text)
            if number is not None:
                out[code] = number
    return out


SCORES = ("workload", "composite", "understanding")


def score_observations(answer_sets: Iterable[Answers]) -> dict[str, list[tuple[str, str, float]]]:
    """{score: [(participant, condition, value)]} for workload, composite and understanding (a
    participant counts for a score only if all its items were answered)."""
    out: dict[str, list[tuple[str, str, float]]] = {score: [] for score in SCORES}
    for answers in answer_sets:
        for condition in CONDITIONS:
            values = _condition_values(answers, condition)
            scores = {"workload": tlx_workload(values) if all(c in values for c in TLX_CODES) else None,
                      "composite": (assistance_composite(values)
                                    if all(c in values for c in COMPOSITE_CODES) else None),
                      "understanding": values.get(UNDERSTANDING_CODE)}
            for score, value in scores.items():
                if value is not None:
                    out[score].append((str(answers.participant), condition, value))
    return out


def per_condition_scores(answer_sets: Iterable[Answers]) -> dict[str, dict[str, list[float]]]:
    """{condition: {"workload": [...], "composite": [...], "understanding": [...]}} over participants
    (`score_observations` by condition)."""
    scores = {c: {score: [] for score in SCORES} for c in CONDITIONS}
    for score, observations in score_observations(answer_sets).items():
        for _, condition, value in observations:
            scores[condition][score].append(value)
    return scores


def preference_counts(answer_sets: Iterable[Answers], code: str) -> dict[str, int]:
    """How many participants chose each condition's system for `code` (EQ0..EQ4)."""
    counts = dict.fromkeys(CONDITIONS, 0)
    for answers in answer_sets:
        chosen = answers.value(END_OF_SESSION, "", code)
        if not chosen:
            continue
        by_system = {system: condition for condition, system in answers.systems.items()}
        if chosen not in by_system:
            raise ValueError(f"participant {answers.participant}: {code} = {chosen!r} matches no "
                             f"condition (systems {answers.systems})")
        counts[by_system[chosen]] += 1
    return counts


def pairwise_preferences(counts: dict[str, int], pairs=PAIRS) -> list[dict]:
    """`models.pairwise_preferences` in the paper's pair order: one row per pair with a, b, count_a,
    count_b, percent, ci, p (raw), p_holm."""
    return models.pairwise_preferences(counts, pairs)


def _cell(xs: list[float]) -> str:
    """M (SD) of a score's values; SD '-' for one value, '-' for none."""
    if not xs:
        return "-"
    return f"{statistics.mean(xs):.2f} ({statistics.stdev(xs):.2f})" if len(xs) > 1 else f"{xs[0]:.2f} (-)"


def _lmm_lines(observations: dict[str, list[tuple[str, str, float]]]) -> list[str]:
    """The mixed models of workload and composite (`models.condition_lmm`) as a table."""
    lines = ["| score | condition | estimate (SE) | 95% CI |", "|---|---|---|---|"]
    diffs = ["| score | A - B | difference [95% CI] | p (Holm) | p (raw) |", "|---|---|---|---|---|"]
    notes = []
    for score in ("workload", "composite"):
        fit = models.condition_lmm(observations[score], score, CONDITIONS, LMM_PAIRS)
        if fit is None:
            notes.append(f"{score}: no model (too few participants, conditions or answers)")
            continue
        for condition, (mean, se, (low, high)) in fit.means.items():
            lines.append(f"| {score} | {condition.upper()} | {mean:.2f} ({se:.2f}) | "
                         f"[{low:.2f}, {high:.2f}] |")
        for (a, b), (diff, (low, high), p, q) in fit.differences.items():
            diffs.append(f"| {score} | {a.upper()} - {b.upper()} | {diff:.2f} [{low:.2f}, {high:.2f}] | "
                         f"{q:.3f} | {p:.3f} |")
        notes += [f"{score}: {note}" for note in fit.notes]
    if len(lines) == 2:
        return ["Mixed models: none fitted.", *(f"- {n}" for n in notes), ""]
    return ["Linear mixed models, score ~ condition + (1 | participant) (statsmodels MixedLM, REML; Wald "
            "intervals, p Holm-adjusted over the pairs):", "", *lines, "", *diffs, "",
            *(f"- {n}" for n in notes), *([""] if notes else [])]


def survey_report(answers: Answers | Iterable[Answers]) -> str:
    """Markdown: per-condition workload / composite / understanding (plain M (SD), then the mixed
    models), then the preference tests."""
    answer_sets = [answers] if isinstance(answers, Answers) else list(answers)
    observations = score_observations(answer_sets)
    scores = per_condition_scores(answer_sets)
    lines = [f"Survey: {len(answer_sets)} participant(s).", "",
             "| condition | n | workload M (SD) | composite M (SD) | understanding M (SD) |",
             "|---|---|---|---|---|"]
    for condition in CONDITIONS:
        s = scores[condition]
        lines.append(f"| {condition.upper()} | {len(s['workload'])} | {_cell(s['workload'])} | "
                     f"{_cell(s['composite'])} | {_cell(s['understanding'])} |")
    lines += ["", "Workload: mean of TLX Q1-Q6 (1-7), Q4 reversed as 8 - value. Composite: mean of "
              "Q7, Q8, Q10; understanding: Q9.", "", *_lmm_lines(observations),
              "Preferences: an exact multinomial test of even preferences per question (every outcome "
              "enumerated, scipy), then pairwise exact binomial tests, Holm-adjusted over the question's "
              "three pairs, with Clopper-Pearson 95% intervals.", "",
              "| question | n | p (even preferences) |", "|---|---|---|"]
    counts = {code: preference_counts(answer_sets, code) for code in PREFERENCE_CODES}
    for code, c in counts.items():
        p, method = models.multinomial_test([c[k] for k in CONDITIONS])
        lines.append(f"| {code} | {sum(c.values())} | {p:.3f}{'' if method == 'exact' else f' ({method})'} |")
    lines += ["", "| question | A | B | C_A | C_B | C_A/(C_A+C_B) % | CI | p (Holm) | p (raw) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for code, c in counts.items():
        for row in pairwise_preferences(c):
            low, high = row["ci"]
            percent = "-" if math.isnan(row["percent"]) else f"{row['percent']:.0f}"
            lines.append(f"| {code} | {row['a'].upper()} | {row['b'].upper()} | {row['count_a']} | "
                         f"{row['count_b']} | {percent} | ({100 * low:.0f}, {100 * high:.0f}) | "
                         f"{row['p_holm']:.3f} | {row['p']:.3f} |")
    return "\n".join(lines) + "\n"
