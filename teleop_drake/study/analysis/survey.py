"""Survey scores as in the paper (Appendix C): NASA-TLX workload, the assistance composite and
understanding, and the forced-choice preference counts with pairwise exact binomial tests and
Holm-Bonferroni correction.

- Workload (per participant and condition) = mean of Q1-Q6 on the 7-point scale, with Q4
  ("How successful were you...", anchored 1 = Failure .. 7 = Perfect) reversed as
  ``(SCALE_MIN + SCALE_MAX) - value = 8 - value``, the TLX convention that high = more workload.
- Assistance composite = mean of Q7, Q8, Q10; understanding = Q9 alone (the paper's EFA found
  Q9 of low communality).
- Preferences: for each of EQ0-EQ4, counts per condition (each participant's choice of a system
  mapped back to the condition it stood for); for each pair (A, B) a two-sided exact binomial test
  of C_A out of C_A + C_B against 1/2, with Holm-Bonferroni adjustment over the three pairs of
  that question, and a Clopper-Pearson 95% interval of C_A / (C_A + C_B).

Plain means across participants are reported; the paper's LMM estimates are not reproduced.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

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


def per_condition_scores(answer_sets: Iterable[Answers]) -> dict[str, dict[str, list[float]]]:
    """{condition: {"workload": [...], "composite": [...], "understanding": [...]}} over participants
    (a participant counts for a score only if all its items were answered)."""
    scores = {c: {"workload": [], "composite": [], "understanding": []} for c in CONDITIONS}
    for answers in answer_sets:
        for condition in CONDITIONS:
            values = _condition_values(answers, condition)
            if all(c in values for c in TLX_CODES):
                scores[condition]["workload"].append(tlx_workload(values))
            if all(c in values for c in COMPOSITE_CODES):
                scores[condition]["composite"].append(assistance_composite(values))
            if UNDERSTANDING_CODE in values:
                scores[condition]["understanding"].append(values[UNDERSTANDING_CODE])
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


def binom_pmf(k: int, n: int, p: float) -> float:
    return math.comb(n, k) * p**k * (1 - p) ** (n - k)


def binom_test(k: int, n: int, p: float = 0.5) -> float:
    """Two-sided exact binomial test (as R's binom.test): the total probability of outcomes no more
    likely than k, with R's relative tolerance 1 + 1e-7."""
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 1.0
    observed = binom_pmf(k, n, p)
    total = sum(q for q in (binom_pmf(i, n, p) for i in range(n + 1)) if q <= observed * (1 + 1e-7))
    return min(1.0, total)


def clopper_pearson(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Exact (Clopper-Pearson) confidence interval of k/n, by bisection on the binomial tails."""
    if n == 0:
        return (0.0, 1.0)

    def upper_tail(p):  # P(X >= k)
        return sum(binom_pmf(i, n, p) for i in range(k, n + 1))

    def lower_tail(p):  # P(X <= k)
        return sum(binom_pmf(i, n, p) for i in range(0, k + 1))

    def solve(f, target, increasing):
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = (lo + hi) / 2
            if (f(mid) < target) == increasing:
                lo = mid
            else:
                hi = mid
        return (lo + hi) / 2

    low = 0.0 if k == 0 else solve(upper_tail, alpha / 2, increasing=True)
    high = 1.0 if k == n else solve(lower_tail, alpha / 2, increasing=False)
    return (low, high)


def holm(pvalues: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the input order: the i-th smallest (0-based) is
    multiplied by m - i, capped at 1, and made non-decreasing in that order."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted


def pairwise_preferences(counts: dict[str, int], pairs=PAIRS) -> list[dict]:
    """One row per pair: a, b, count_a, count_b, percent, ci, p (raw), p_holm."""
    rows = []
    for a, b in pairs:
        ca, cb = counts[a], counts[b]
        n = ca + cb
        rows.append({"a": a, "b": b, "count_a": ca, "count_b": cb,
                     "percent": 100.0 * ca / n if n else float("nan"),
                     "ci": clopper_pearson(ca, n), "p": binom_test(ca, n)})
    for row, adjusted in zip(rows, holm([r["p"] for r in rows])):
        row["p_holm"] = adjusted
    return rows


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else float("nan")


def _sd(xs: list[float]) -> float:
    if len(xs) < 2:
        return float("nan")
    m = _mean(xs)
    return math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))


def survey_report(answers: Answers | Iterable[Answers]) -> str:
    """Markdown: per-condition workload / composite / understanding, then the preference tests."""
    answer_sets = [answers] if isinstance(answers, Answers) else list(answers)
    scores = per_condition_scores(answer_sets)
    lines = [f"Survey: {len(answer_sets)} participant(s).", "",
             "| condition | n | workload M (SD) | composite M (SD) | understanding M (SD) |",
             "|---|---|---|---|---|"]
    for condition in CONDITIONS:
        s = scores[condition]

        def cell(xs):
            return f"{_mean(xs):.2f} ({_sd(xs):.2f})" if xs else "-"

        lines.append(f"| {condition.upper()} | {len(s['workload'])} | {cell(s['workload'])} | "
                     f"{cell(s['composite'])} | {cell(s['understanding'])} |")
    lines += ["", "Workload: mean of TLX Q1-Q6 (1-7), Q4 reversed as 8 - value. Composite: mean of "
              "Q7, Q8, Q10; understanding: Q9.", "",
              "| question | A | B | C_A | C_B | C_A/(C_A+C_B) % | CI | p (Holm) | p (raw) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for code in PREFERENCE_CODES:
        for row in pairwise_preferences(preference_counts(answer_sets, code)):
            low, high = row["ci"]
            lines.append(f"| {code} | {row['a'].upper()} | {row['b'].upper()} | {row['count_a']} | "
                         f"{row['count_b']} | {row['percent']:.0f} | ({100 * low:.0f}, {100 * high:.0f}) | "
                         f"{row['p_holm']:.3f} | {row['p']:.3f} |")
    return "\n".join(lines) + "\n"
