"""The statistical models of a study, on field libraries (statsmodels, scipy, lifelines): plain
functions taking per-trial metric rows (or questionnaire scores) and returning dataclasses.

- Failure counts per trial (`fit_counts`): Poisson GEE (log link, exchangeable working correlation
  within participant, or independence where that does not converge, as in a partial study of many
  one-trial participants; Mancl-DeRouen bias-reduced sandwich covariance), fixed effects condition +
  order (`position`, 1..3 in the session, when the rows have it) + configuration. Under a log link
  a random intercept shifts every rate of a participant by one factor, so the GEE's rate ratios
  estimate the same ratios as the paper's Poisson GLMM. Estimated marginal means average the linear
  predictor over the order and configuration levels (emmeans' equal weights). Pairwise rate ratios:
  Wald 95% intervals, p-values Holm-adjusted over the family (statsmodels multipletests). Beside it,
  the random-intercept Poisson GLMM (statsmodels PoissonBayesMixedGLM, variational Bayes) as a
  check. Why GEE is primary: in 200 simulated studies of the paper's 20 participants
  (`bench/count_models.py`) the GEE intervals covered the true ratio in 95-96% of studies, the VB
  posterior intervals in 79-87% (mean-field variances are too small); fit_map, tried on one such
  study, collapsed the participant SD to zero and did not converge.
- A pair where an arm has no events has no finite model estimate: the exact conditional interval
  (`exact_rate_ratio`), given the total count, with the trial durations as exposures.
- Completion over time (`completion_curves`, `logrank`): lifelines' Kaplan-Meier (a trial that did
  not complete censored at its duration) and log-rank tests; completion rates: scipy's Wilson interval.
- Questionnaires (`condition_lmm`): linear mixed model score ~ condition + (1 | participant)
  (statsmodels MixedLM, REML); preferences (`pairwise_preferences`, `multinomial_test`): scipy's exact
  binomial and multinomial tests, Holm over each question's pairs.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats
from statsmodels.stats.multitest import multipletests
from statsmodels.tools.sm_exceptions import ConvergenceWarning, IterationLimitWarning

LEVEL = 0.95
ADJUST = "holm"  # statsmodels.stats.multitest method for every family of pairwise tests
Z = float(stats.norm.ppf(0.5 + LEVEL / 2))
ORDER_COLUMN = "position"
CONFIG_COLUMN = "config"
EXACT_MAX_N = 200  # multinomial_test enumerates the outcomes up to this many answers
MAX_LOG_COEFFICIENT = 20.0  # beyond, a fit has run off towards a zero rate (separation)

Row = Mapping[str, Any]
Pair = tuple[str, str]


def _exp(x: float) -> float:
    """exp without OverflowError: a degenerate fit (a few trials) gives an infinite bound, not a crash."""
    with np.errstate(over="ignore"):
        return float(np.exp(x))


def _contrast_se(L: np.ndarray, cov: np.ndarray) -> float:
    """sqrt(L' cov L); infinite when that variance is not positive and finite, as a sandwich
    covariance of very few clusters can be: the contrast's interval is then (-inf, inf), not a crash."""
    var = float(L @ cov @ L)
    return math.sqrt(var) if np.isfinite(var) and var > 0 else math.inf


def _present(value: Any) -> bool:
    return value is not None and value != "" and not (isinstance(value, float) and math.isnan(value))


def trial_times(rows: Sequence[Row]) -> tuple[np.ndarray, np.ndarray]:
    """(time, completed): a completed trial's completion time, else its duration (censored there)."""
    done = np.array([bool(r.get("completion")) for r in rows], dtype=bool)
    times = np.array([float(r["completion_time"]) if d and _present(r.get("completion_time"))
                      else float(r.get("duration") or 0.0) for r, d in zip(rows, done)], dtype=float)
    return times, done


def adjust(pvalues: Sequence[float]) -> list[float]:
    """`ADJUST` (Holm) adjusted p-values, in the input order; NaN stays NaN."""
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, math.nan)
    ok = ~np.isnan(p)
    if ok.any():
        out[ok] = multipletests(p[ok], method=ADJUST)[1]
    return out.tolist()


# ------------------------------------------------------------------------------------- failure counts


@dataclass(frozen=True)
class MarginalMean:
    """A condition's estimated mean count per trial: the model's marginal mean, or (no events or no
    model) the raw mean with its exact Poisson interval."""
    condition: str
    mean: float
    se: float
    ci: tuple[float, float]
    trials: int
    total: float


@dataclass(frozen=True)
class RateRatio:
    """Ratio of mean counts per trial, A/B, from `method` ("model" or "exact"). p: unadjusted;
    p_adjusted: over the family of pairs (`ADJUST`). check: the Bayesian GLMM's (ratio, interval)."""
    a: str
    b: str
    ratio: float
    ci: tuple[float, float]
    p: float
    p_adjusted: float
    method: str
    total_a: float
    total_b: float
    check: tuple[float, tuple[float, float]] | None = None


@dataclass(frozen=True)
class CountModel:
    """`fit_counts`' result. model: "GEE" (participants as clusters), "GLM" (one participant: trials
    independent) or "none" (too few conditions with events); terms: the fixed effects fitted;
    working_correlation: the GEE's ("exchangeable", or "independence" where that did not converge)."""
    metric: str
    model: str
    terms: tuple[str, ...]
    trials: int
    participants: int
    means: dict[str, MarginalMean]
    ratios: dict[Pair, RateRatio]
    notes: tuple[str, ...] = field(default=())
    working_correlation: str = ""


def exact_rate_ratio(count_a: int, exposure_a: float, count_b: int, exposure_b: float,
                     level: float = LEVEL) -> tuple[float, tuple[float, float], float]:
    """(ratio, ci, p) of the Poisson rates count_a / exposure_a over count_b / exposure_b, exact and
    conditional on the total N = count_a + count_b: count_a ~ Binomial(N, pi), pi = R e_a / (R e_a +
    e_b), so the Clopper-Pearson interval of pi maps to one of R; p: the two-sided exact binomial test
    of R = 1 (scipy.stats.binomtest, as R's poisson.test). N = 0: ratio NaN, ci (0, inf), p 1."""
    if not (exposure_a > 0 and exposure_b > 0):
        raise ValueError(f"exposures must be positive, got {exposure_a} and {exposure_b}")
    if min(count_a, count_b) < 0 or not (float(count_a).is_integer() and float(count_b).is_integer()):
        raise ValueError(f"counts must be non-negative integers, got {count_a} and {count_b}")
    count_a, count_b = int(count_a), int(count_b)
    n = count_a + count_b
    if n == 0:
        return math.nan, (0.0, math.inf), 1.0
    scale = exposure_b / exposure_a
    test = stats.binomtest(count_a, n, exposure_a / (exposure_a + exposure_b))
    low, high = test.proportion_ci(confidence_level=level, method="exact")

    def odds(p: float) -> float:
        return math.inf if p >= 1 else p / (1 - p) * scale
    ratio = math.inf if count_b == 0 else (count_a / exposure_a) / (count_b / exposure_b)
    return ratio, (odds(low), odds(high)), float(test.pvalue)


def _factor_columns(values: Sequence[str], levels: Sequence[str]) -> np.ndarray:
    """Treatment dummies of `values`, the first of `levels` the reference."""
    return np.array([[v == level for level in levels[1:]] for v in values], dtype=float).reshape(
        len(values), len(levels) - 1)


def _design(frame: pd.DataFrame, conditions: Sequence[str], terms: Sequence[str]
            ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(X, reference-grid row per condition): intercept, condition dummies, then each term's; a
    grid row averages each term's dummies over its levels (emmeans' equal weights)."""
    blocks, grid_tail = [np.ones((len(frame), 1))], []
    blocks.append(_factor_columns(frame["condition"].tolist(), conditions))
    for term in terms:
        levels = sorted(frame[term].unique())
        blocks.append(_factor_columns(frame[term].tolist(), levels))
        grid_tail.append(np.full(len(levels) - 1, 1 / len(levels)))
    grid = {}
    for i, condition in enumerate(conditions):
        dummies = np.zeros(len(conditions) - 1)
        if i:
            dummies[i - 1] = 1
        grid[condition] = np.concatenate([[1.0], dummies, *grid_tail])
    return np.hstack(blocks), grid


def _count_frame(rows: Sequence[Row], metric: str, covariates: Sequence[str] = ()) -> pd.DataFrame:
    factors = (ORDER_COLUMN, CONFIG_COLUMN, *covariates)
    data = {"y": [], "condition": [], "participant": [], "duration": [], **{f: [] for f in factors}}
    for i, row in enumerate(rows):
        value = row.get(metric)
        if not _present(value) or float(value) < 0 or not float(value).is_integer():
            raise ValueError(f"row {i} ({row.get('file') or row.get('trial')}): {metric} = {value!r} is "
                             f"not a count; fix the summary.csv or recompute it with `teleop-drake metrics`")
        data["y"].append(int(value))
        data["condition"].append(str(row.get("condition")))
        data["participant"].append(str(row.get("participant")) if _present(row.get("participant")) else "")
        data["duration"].append(float(row.get("duration") or 0.0))
        for column in factors:
            data[column].append(str(row[column]) if _present(row.get(column)) else None)
    return pd.DataFrame(data)


def _raw_mean(frame: pd.DataFrame, condition: str, level: float = LEVEL) -> MarginalMean:
    """Raw mean per trial, SE from the trials, exact (Garwood) Poisson interval of the total / n."""
    y = frame.loc[frame["condition"] == condition, "y"].to_numpy(dtype=float)
    n, total = len(y), float(y.sum())
    alpha = 1 - level
    low = 0.0 if total == 0 else stats.chi2.ppf(alpha / 2, 2 * total) / 2
    high = stats.chi2.ppf(1 - alpha / 2, 2 * total + 2) / 2
    se = float(y.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return MarginalMean(condition, total / n, se, (float(low) / n, float(high) / n), n, total)


def _exposure(frame: pd.DataFrame, condition: str) -> float:
    rows = frame[frame["condition"] == condition]
    exposure = float(rows["duration"].sum())
    return exposure if exposure > 0 else float(len(rows))  # no durations: trials as exposure


def _terms(frame: pd.DataFrame, notes: list[str], covariates: Sequence[str] = ()) -> list[str]:
    terms = []
    for term, name in ((ORDER_COLUMN, "order"), (CONFIG_COLUMN, "configuration"),
                       *((c, c) for c in covariates)):
        if frame[term].isna().any():
            notes.append(f"no {name} term: the rows have no `{term}` column (or it has gaps)")
        elif frame[term].nunique() < 2:
            notes.append(f"no {name} term: one level only")
        else:
            terms.append(term)
    return terms


def _fit(frame: pd.DataFrame, conditions: list[str], terms: list[str], clustered: bool,
         notes: list[str]) -> tuple[Any, dict[str, np.ndarray]] | None:
    """The GEE (clustered) or GLM fit and the reference grid, dropping terms until the design has
    full rank; None when the fit fails or gives non-finite estimates."""
    import statsmodels.api as sm

    for k in range(len(terms), -1, -1):
        X, grid = _design(frame, conditions, terms[:k])
        if np.linalg.matrix_rank(X) == X.shape[1]:
            break
        notes.append(f"dropped the {terms[k - 1]} term: the design is rank deficient with it")
    terms[:] = terms[:k]
    y = frame["y"].to_numpy(float)
    structures = (sm.cov_struct.Exchangeable(), sm.cov_struct.Independence()) if clustered else (None,)
    for structure in structures:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                if structure is None:
                    result = sm.GLM(y, X, family=sm.families.Poisson()).fit()
                else:
                    result = sm.GEE(y, X, groups=frame["participant"].to_numpy(),
                                    family=sm.families.Poisson(),
                                    cov_struct=structure).fit(cov_type="bias_reduced")
            except (np.linalg.LinAlgError, ValueError) as e:
                if isinstance(structure, sm.cov_struct.Exchangeable):
                    notes.append(f"the exchangeable working correlation did not fit ({e}): "
                                 f"independence working correlation instead")
                    continue
                notes.append(f"the model did not fit ({e}); exact conditional tests instead")
                return None
        if not isinstance(structure, sm.cov_struct.Exchangeable):
            break
        correlation = float(np.squeeze(structure.dep_params))
        if (not any(issubclass(w.category, (ConvergenceWarning, IterationLimitWarning)) for w in caught)
                and np.isfinite(result.params).all() and abs(correlation) < 1):
            break
        # Seen with a partial study (many participants with one trial): the estimated correlation
        # ran past 1 and the fit diverged, with intervals of 1e-20 to 1e19.
        notes.append(f"the exchangeable working correlation did not converge (estimated "
                     f"{correlation:.2f}): independence working correlation instead, the sandwich "
                     f"covariance still within participant")
    notes += list(dict.fromkeys(f"model warning: {' '.join(str(w.message).split())}" for w in caught))
    cov = np.asarray(result.cov_params())
    if not (np.isfinite(result.params).all() and np.isfinite(cov).all()
            and np.abs(result.params).max() < MAX_LOG_COEFFICIENT):
        notes.append("the model's estimates diverge (a rate near 0); exact conditional tests instead")
        return None
    return result, grid


def _positive_definite(cov) -> bool:
    cov = np.asarray(cov)
    return bool(np.all(np.linalg.eigvalsh((cov + cov.T) / 2) > 0))


def _glmm_check(frame: pd.DataFrame, X: np.ndarray, pairs: Sequence[Pair],
                grid: dict[str, np.ndarray]) -> dict[Pair, tuple[float, tuple[float, float]]]:
    """Rate ratios of the random-intercept Poisson GLMM (PoissonBayesMixedGLM, variational Bayes,
    vague N(0, 10^2) prior on the fixed effects): exp(posterior mean) and exp(mean +- z sd) of each
    contrast, the mean-field posterior covariance being diagonal."""
    from statsmodels.genmod.bayes_mixed_glm import PoissonBayesMixedGLM

    participants = sorted(frame["participant"].unique())
    vc = _factor_columns(frame["participant"].tolist(), ["", *participants])
    model = PoissonBayesMixedGLM(frame["y"].to_numpy(float), X, vc, np.zeros(vc.shape[1], dtype=int),
                                 fe_p=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its convergence warnings: the check is shown as a check
        fit = model.fit_vb()
    k = X.shape[1]
    mean, var = np.asarray(fit.fe_mean), np.asarray(fit.fe_sd) ** 2
    out = {}
    for a, b in pairs:
        L = grid[a] - grid[b]
        est, se = float(L @ mean), _contrast_se(L[:k], np.diag(var))
        out[(a, b)] = (math.exp(est), (math.exp(est - Z * se), math.exp(est + Z * se)))
    return out


def fit_counts(rows: Sequence[Row], metric: str, pairs: Sequence[Pair] | None = None,
               check: bool = True, covariates: Sequence[str] = ()) -> CountModel:
    """Model `metric` (a count column, e.g. pick_failures) of analysed trial rows (errors and warm-ups
    already left out): per-condition marginal means and the rate ratios A/B of `pairs` (default: every
    pair of the conditions in row order), as this module's docstring says. A condition without
    events gets its raw mean (0) and exact conditional ratios; the model is fitted to the others.
    check: also fit the Bayesian GLMM (about a second). covariates: more row columns to adjust for,
    each a factor term after order and configuration (e.g. ``platform``, where the trials ran)."""
    if not rows:
        raise ValueError("no trials to model: pass the analysed rows of a study")
    frame = _count_frame(rows, metric, covariates)
    conditions = list(dict.fromkeys(frame["condition"]))
    pairs = list(pairs) if pairs is not None else list(combinations(conditions, 2))
    unknown = {c for pair in pairs for c in pair} - set(conditions)
    if unknown:
        raise ValueError(f"pairs name conditions without trials: {sorted(unknown)}; pass pairs of "
                         f"{conditions}")
    totals = frame.groupby("condition")["y"].sum()
    with_events = [c for c in conditions if totals[c] > 0]
    participants = frame["participant"].nunique()
    notes: list[str] = []
    terms = _terms(frame, notes, covariates)
    clustered = participants >= 2
    if not clustered:
        notes.append("one participant: trials modelled as independent (Poisson GLM), no cluster")
    fitted = None
    if len(with_events) >= 2:
        sub = frame[frame["condition"].isin(with_events)]
        for term in terms:  # a level without events has no finite estimate; its trials add nothing
            level_totals = sub.groupby(term)["y"].sum()
            empty = sorted(level_totals.index[level_totals == 0])
            if empty:
                notes.append(f"{term} {', '.join(empty)}: no events, left out of the fit (the means "
                             f"average over the other levels)")
                sub = sub[~sub[term].isin(empty)]
        terms = [t for t in terms if sub[t].nunique() >= 2]
        sub = sub.reset_index(drop=True)
        fitted = _fit(sub, with_events, terms, clustered, notes)
        if fitted is not None and not _positive_definite(fitted[0].cov_params()):
            notes.append(f"the model's covariance is not positive definite ({participants} participants, "
                         f"too few, or too few of them with several trials): exact conditional tests "
                         f"instead")
            fitted = None
    else:
        notes.append("fewer than two conditions have events: no model, exact conditional tests")
    means = {c: _raw_mean(frame, c) for c in conditions}
    model_pairs = []
    if fitted is not None:
        result, grid = fitted
        beta, cov = np.asarray(result.params), np.asarray(result.cov_params())
        for c in with_events:
            eta, se = float(grid[c] @ beta), _contrast_se(grid[c], cov)
            m = means[c]
            means[c] = MarginalMean(c, _exp(eta), _exp(eta) * se,
                                    (_exp(eta - Z * se), _exp(eta + Z * se)), m.trials, m.total)
        model_pairs = [p for p in pairs if p[0] in grid and p[1] in grid]
        checks = (_glmm_check(sub, result.model.exog, model_pairs, grid)
                  if check and clustered and model_pairs else {})
    raw = []
    for a, b in pairs:
        if (a, b) in model_pairs:
            L = grid[a] - grid[b]
            est, se = float(L @ beta), _contrast_se(L, cov)
            raw.append((a, b, _exp(est), (_exp(est - Z * se), _exp(est + Z * se)),
                        float(2 * stats.norm.sf(abs(est) / se)), "model", checks.get((a, b))))
        else:
            ratio, ci, p = exact_rate_ratio(totals[a], _exposure(frame, a), totals[b], _exposure(frame, b))
            raw.append((a, b, ratio, ci, p, "exact", None))
    adjusted = adjust([r[4] for r in raw])
    ratios = {(a, b): RateRatio(a, b, ratio, ci, p, p_adj, method, float(totals[a]), float(totals[b]), chk)
              for (a, b, ratio, ci, p, method, chk), p_adj in zip(raw, adjusted)}
    name = "none" if fitted is None else ("GEE" if clustered else "GLM")
    correlation = (type(fitted[0].model.cov_struct).__name__.lower()
                   if fitted is not None and clustered else "")
    return CountModel(metric, name, tuple(terms) if fitted is not None else (), len(frame), participants,
                      means, ratios, tuple(notes), correlation)


# ----------------------------------------------------------------------------------------- completion


def completion_rate(completed: int, trials: int, level: float = LEVEL) -> tuple[float, tuple[float, float]]:
    """(rate, Wilson score interval) of completed / trials (scipy.stats.binomtest)."""
    if trials < 1:
        raise ValueError("completion_rate needs at least one trial")
    ci = stats.binomtest(completed, trials).proportion_ci(confidence_level=level, method="wilson")
    return completed / trials, (float(ci.low), float(ci.high))


@dataclass(frozen=True)
class CompletionCurve:
    """1 - Kaplan-Meier of one condition on lifelines' timeline (0, then every distinct trial end):
    completed[i] is the fraction completed from t[i] until t[i+1], with its pointwise band (lifelines'
    exponential Greenwood interval); median: the time by which half completed (None if never),
    median_ci its interval (an end None when not reached)."""
    condition: str
    trials: int
    completions: int
    t: np.ndarray
    completed: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    median: float | None
    median_ci: tuple[float | None, float | None]


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def kaplan_meier(times: Sequence[float], completed: Sequence[bool], label: str = "KM_estimate") -> Any:
    """lifelines' KaplanMeierFitter fitted to (time, completed) pairs; a ValueError names bad input."""
    from lifelines import KaplanMeierFitter

    t, done = np.asarray(times, dtype=float), np.asarray(completed, dtype=bool)
    if t.ndim != 1 or t.shape != done.shape or t.size == 0:
        raise ValueError("times and completed must be 1-D, non-empty and of the same length")
    if np.isnan(t).any() or (t < 0).any():
        raise ValueError("times must be non-negative numbers")
    return KaplanMeierFitter(alpha=1 - LEVEL).fit(t, done, label=label)


def completion_curve(condition: str, rows: Sequence[Row]) -> CompletionCurve:
    """The `CompletionCurve` of one condition's analysed trials."""
    from lifelines.utils import median_survival_times

    times, done = trial_times(rows)
    km = kaplan_meier(times, done)
    survival = km.survival_function_.iloc[:, 0].to_numpy()
    band = km.confidence_interval_.to_numpy()
    median_ci = median_survival_times(km.confidence_interval_).to_numpy().ravel()
    return CompletionCurve(condition, len(rows), int(done.sum()), km.timeline.astype(float), 1 - survival,
                           1 - band[:, 1], 1 - band[:, 0], _finite(km.median_survival_time_),
                           (_finite(median_ci[0]), _finite(median_ci[1])))


@dataclass(frozen=True)
class LogRank:
    """Log-rank tests of completion over time: across all conditions (chi-square, df) and per pair
    (chi-square, p, Holm-adjusted p); p NaN where no trial completed."""
    statistic: float
    df: int
    p: float
    pairs: dict[Pair, tuple[float, float, float]]


def logrank(groups: Mapping[str, Sequence[Row]], pairs: Sequence[Pair]) -> LogRank:
    """lifelines' multivariate_logrank_test over `groups` (condition -> analysed rows) and
    pairwise_logrank_test for `pairs`, p-values `ADJUST`-adjusted over the pairs."""
    from lifelines.statistics import multivariate_logrank_test, pairwise_logrank_test

    times, done, labels = [], [], []
    for condition, rows in groups.items():
        t, d = trial_times(rows)
        times += t.tolist()
        done += d.tolist()
        labels += [condition] * len(rows)
    if not any(done):
        return LogRank(math.nan, len(groups) - 1, math.nan, {p: (math.nan,) * 3 for p in pairs})
    omnibus = multivariate_logrank_test(times, labels, done)
    table = pairwise_logrank_test(times, labels, done).summary
    raw = []
    for a, b in pairs:
        key = (a, b) if (a, b) in table.index else (b, a)
        raw.append((float(table.loc[key, "test_statistic"]), float(table.loc[key, "p"])))
    adjusted = adjust([p for _, p in raw])
    return LogRank(float(omnibus.test_statistic), int(omnibus.degrees_of_freedom), float(omnibus.p_value),
                   {pair: (s, p, q) for pair, (s, p), q in zip(pairs, raw, adjusted)})


# ------------------------------------------------------------------------------------- questionnaires


@dataclass(frozen=True)
class ConditionLMM:
    """`condition_lmm`'s result: per condition the estimated mean, its SE and Wald 95% interval;
    per pair (A, B) the difference A - B, its interval, p and Holm-adjusted p."""
    outcome: str
    participants: int
    observations: int
    means: dict[str, tuple[float, float, tuple[float, float]]]
    differences: dict[Pair, tuple[float, tuple[float, float], float, float]]
    notes: tuple[str, ...] = field(default=())


def condition_lmm(observations: Iterable[tuple[str, str, float]], outcome: str = "score",
                  conditions: Sequence[str] | None = None,
                  pairs: Sequence[Pair] | None = None) -> ConditionLMM | None:
    """Linear mixed model outcome ~ condition + (1 | participant) (statsmodels MixedLM, REML) of
    (participant, condition, value) observations; Wald z intervals and p (no Kenward-Roger degrees of
    freedom in statsmodels), `ADJUST`-adjusted over `pairs` (default: every pair of `conditions`,
    default those observed, in order). None when fewer than 2 participants or conditions have data,
    or the fit's estimates are not finite (too few answers); notes: its convergence warnings."""
    import statsmodels.formula.api as smf

    frame = pd.DataFrame(list(observations), columns=["participant", "condition", "value"])
    observed = list(dict.fromkeys(frame["condition"]))
    conditions = [c for c in (conditions or observed) if c in observed]
    frame = frame[frame["condition"].isin(conditions)]
    if frame["participant"].nunique() < 2 or len(conditions) < 2:
        return None
    pairs = list(pairs) if pairs is not None else list(combinations(conditions, 2))
    pairs = [p for p in pairs if p[0] in conditions and p[1] in conditions]
    frame = frame.assign(condition=pd.Categorical(frame["condition"], categories=conditions))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = smf.mixedlm("value ~ condition", frame, groups=frame["participant"]).fit(reml=True)
    notes = tuple(dict.fromkeys(" ".join(str(w.message).split()) for w in caught
                                if issubclass(w.category, ConvergenceWarning)))
    k = len(conditions)
    beta, cov = np.asarray(fit.fe_params), np.asarray(fit.cov_params())[:k, :k]
    if not (np.isfinite(beta).all() and np.isfinite(cov).all()):
        return None  # too few answers to separate participant and residual variance
    grid = {c: np.eye(k)[i] + (np.eye(k)[0] if i else 0) for i, c in enumerate(conditions)}
    means = {}
    for c, L in grid.items():
        est, se = float(L @ beta), _contrast_se(L, cov)
        means[c] = (est, se, (est - Z * se, est + Z * se))
    raw = []
    for a, b in pairs:
        L = grid[a] - grid[b]
        est, se = float(L @ beta), _contrast_se(L, cov)
        raw.append((est, (est - Z * se, est + Z * se), float(2 * stats.norm.sf(abs(est) / se))
                    if se > 0 else math.nan))
    adjusted = adjust([r[2] for r in raw])
    return ConditionLMM(outcome, int(frame["participant"].nunique()), len(frame), means,
                        {pair: (*r, q) for pair, r, q in zip(pairs, raw, adjusted)}, notes)


def pairwise_preferences(counts: Mapping[str, int], pairs: Sequence[Pair]) -> list[dict[str, Any]]:
    """One row per pair: a, b, count_a, count_b, percent (of a among the two), ci (Clopper-Pearson 95%
    of count_a / (count_a + count_b)), p (two-sided exact binomial test of 1/2, scipy) and p_holm
    (`ADJUST` over the pairs). A pair no one chose: percent NaN, ci (0, 1), p 1."""
    rows = []
    for a, b in pairs:
        ca, cb = int(counts[a]), int(counts[b])
        if ca + cb:
            test = stats.binomtest(ca, ca + cb, 0.5)
            ci = test.proportion_ci(confidence_level=LEVEL, method="exact")
            rows.append({"a": a, "b": b, "count_a": ca, "count_b": cb, "percent": 100.0 * ca / (ca + cb),
                         "ci": (float(ci.low), float(ci.high)), "p": float(test.pvalue)})
        else:
            rows.append({"a": a, "b": b, "count_a": 0, "count_b": 0, "percent": math.nan,
                         "ci": (0.0, 1.0), "p": 1.0})
    for row, q in zip(rows, adjust([r["p"] for r in rows])):
        row["p_holm"] = q
    return rows


def multinomial_test(counts: Sequence[int]) -> tuple[float, str]:
    """(p, method) of the goodness-of-fit of counts to equal probabilities. Exact up to EXACT_MAX_N
    answers: every outcome with the same total enumerated (scipy.stats.multinomial), p the sum of the
    probabilities no larger than the observed one's (relative tolerance 1e-7, as R's binom.test);
    above it, Pearson's chi-square (scipy.stats.chisquare). n = 0: p 1."""
    x = np.asarray(counts, dtype=int)
    n, k = int(x.sum()), len(x)
    if k < 2 or (x < 0).any():
        raise ValueError(f"need two or more non-negative counts, got {list(counts)}")
    if n == 0:
        return 1.0, "exact"
    if n > EXACT_MAX_N:
        return float(stats.chisquare(x).pvalue), "chi-square"
    # Stars and bars: k - 1 bars among n + k - 1 places; the gaps are the counts.
    outcomes = np.array([np.diff([-1, *bars, n + k - 1]) - 1
                         for bars in combinations(range(n + k - 1), k - 1)])
    pmf = stats.multinomial.pmf(outcomes, n, np.full(k, 1 / k))
    observed = stats.multinomial.pmf(x, n, np.full(k, 1 / k))
    return float(min(1.0, pmf[pmf <= observed * (1 + 1e-7)].sum())), "exact"
