"""The study's models against independent references: simulated Poisson counts with known rate ratios
and participant effects, the exact conditional interval by hand, Kaplan-Meier by hand, a mixed model
recovering a known condition effect, and the exact multinomial test by enumeration by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_drake.study.analysis import models

PAIRS = [("exp", "imp"), ("exp", "con"), ("imp", "con")]
RATE = {"con": 4.0, "imp": 2.4, "exp": 1.2}  # true ratios: EXP/IMP 0.5, EXP/CON 0.3, IMP/CON 0.6
TRUE_RATIO = {(a, b): RATE[a] / RATE[b] for a, b in PAIRS}


def simulated_study(seed: int, participants: int = 30, rate=RATE, position: bool = True) -> list[dict]:
    """Each participant does every condition once, in a random order and on a random configuration;
    counts Poisson with a log-normal participant effect (SD 0.5), a learning effect (x0.8 per
    position) and a configuration effect."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(participants):
        effect = rng.normal(0.0, 0.5)
        for k, (condition, config) in enumerate(zip(rng.permutation(list(rate)), rng.permutation(3))):
            mu = rate[condition] * math.exp(effect) * 0.8**k * (1.0, 1.3, 0.8)[config]
            rows.append({"participant": f"sim-{p:02d}", "condition": str(condition),
                         "config": str(config + 1), "duration": 420.0, "pick_failures": int(rng.poisson(mu)),
                         **({"position": k + 1} if position else {})})
    return rows


def test_gee_recovers_known_rate_ratios():
    fit = models.fit_counts(simulated_study(3), "pick_failures", PAIRS)
    assert fit.model == "GEE" and fit.terms == ("position", "config") and fit.participants == 30
    for pair, truth in TRUE_RATIO.items():
        r = fit.ratios[pair]
        assert r.method == "model"
        assert r.ci[0] < truth < r.ci[1], (pair, r)
        assert r.ci[0] < r.ratio < r.ci[1]
        ratio, (low, high) = r.check  # the Bayesian GLMM agrees
        assert low < truth < high and abs(math.log(ratio / r.ratio)) < 0.2
    assert fit.ratios[("exp", "con")].ci[1] < 1 and fit.ratios[("exp", "con")].p_adjusted < 0.01
    # Marginal means: ordered as the rates, each ratio of means equal to the model's ratio.
    means = {c: m.mean for c, m in fit.means.items()}
    assert means["exp"] < means["imp"] < means["con"]
    assert means["exp"] / means["imp"] == pytest.approx(fit.ratios[("exp", "imp")].ratio)
    # Holm over the three Wald p-values.
    raw = [fit.ratios[p].p for p in PAIRS]
    assert [fit.ratios[p].p_adjusted for p in PAIRS] == pytest.approx(models.adjust(raw))


def test_counts_without_position_or_participants():
    rows = simulated_study(4, position=False)
    fit = models.fit_counts(rows, "pick_failures", PAIRS, check=False)
    assert fit.terms == ("config",) and any("no order term" in n for n in fit.notes)
    one = [r | {"participant": "sim"} for r in rows]
    fit = models.fit_counts(one, "pick_failures", PAIRS)
    assert fit.model == "GLM" and all(r.check is None for r in fit.ratios.values())
    assert any("one participant" in n for n in fit.notes)
    with pytest.raises(ValueError, match="pick_failures = 1.5 is not a count"):
        models.fit_counts([rows[0] | {"pick_failures": 1.5}, *rows[1:]], "pick_failures")
    with pytest.raises(ValueError, match="without trials"):
        models.fit_counts(rows, "pick_failures", [("exp", "xyz")])


def test_a_partial_study_whose_exchangeable_fit_diverges_falls_back_to_independence():
    """Half the trials of a 20-participant study, as a study part-way through has them (most
    participants with one or two trials): the exchangeable working correlation does not converge
    (its estimate runs past 1 here), and the fit says so and uses the independence working
    correlation, whose sandwich intervals still cover the true ratios. A complete study keeps the
    exchangeable one."""
    rows = simulated_study(5, participants=20)
    keep = np.random.default_rng(5).random(len(rows)) < 0.5
    fit = models.fit_counts([r for r, k in zip(rows, keep) if k], "pick_failures", PAIRS, check=False)
    assert fit.model == "GEE" and fit.working_correlation == "independence"
    assert any("exchangeable working correlation did not converge" in n for n in fit.notes)
    for pair, truth in TRUE_RATIO.items():
        low, high = fit.ratios[pair].ci
        assert low < truth < high and high / low < 20, (pair, fit.ratios[pair])
    assert models.fit_counts(rows, "pick_failures", PAIRS, check=False).working_correlation == "exchangeable"


def test_exact_conditional_interval_by_hand():
    # 0 vs 10 events, equal exposure: pi = share of the first arm; Clopper-Pearson upper bound for
    # 0 of 10 is 1 - 0.025^(1/10); R = pi / (1 - pi); p = 2 * 0.5^10.
    ratio, (low, high), p = models.exact_rate_ratio(0, 420.0, 10, 420.0)
    upper_pi = 1 - 0.025 ** (1 / 10)
    assert ratio == 0 and low == 0 and high == pytest.approx(upper_pi / (1 - upper_pi), rel=1e-9)
    assert p == pytest.approx(2 / 1024)
    # Exposure scales the ratio: 3 vs 3 events over 1 vs 2 units is a rate ratio of 2, the interval
    # that of equal exposures (pi around 1/2) times 2.
    ratio, ci, p = models.exact_rate_ratio(3, 1.0, 3, 2.0)
    _, ci_equal, _ = models.exact_rate_ratio(3, 1.0, 3, 1.0)
    assert ratio == pytest.approx(2.0) and ci == pytest.approx((2 * ci_equal[0], 2 * ci_equal[1]))
    # Binomial(6, 1/3) at 3, in 729ths 64, 192, 240, 160, 60, 12, 1 for k = 0..6: the outcomes no
    # more likely than P(3) = 160 are k = 0, 3, 4, 5, 6.
    assert p == pytest.approx((64 + 160 + 60 + 12 + 1) / 729)
    ratio, ci, p = models.exact_rate_ratio(0, 1.0, 0, 1.0)
    assert math.isnan(ratio) and ci == (0.0, math.inf) and p == 1.0
    with pytest.raises(ValueError):
        models.exact_rate_ratio(1, 0.0, 1, 1.0)


def test_a_condition_without_events_gets_exact_intervals():
    rows = [r | {"pick_failures": 0} if r["condition"] == "exp" else r for r in simulated_study(5)]
    fit = models.fit_counts(rows, "pick_failures", PAIRS)
    exp_imp, exp_con, imp_con = (fit.ratios[p] for p in PAIRS)
    assert exp_imp.method == exp_con.method == "exact" and imp_con.method == "model"
    assert exp_imp.ratio == 0 and exp_imp.ci[0] == 0 and 0 < exp_imp.ci[1] < 1
    duration = 420.0 * 30
    assert exp_imp.ci == pytest.approx(models.exact_rate_ratio(0, duration, exp_imp.total_b, duration)[1])
    assert fit.means["exp"].mean == 0 and fit.means["exp"].ci[1] == pytest.approx(-math.log(0.025) / 30)
    assert imp_con.ci[0] < TRUE_RATIO[("imp", "con")] < imp_con.ci[1]


def test_two_participants_give_exact_tests_not_a_model_or_a_crash():
    """The first 6 trials of the synthetic study: with 2 clusters the sandwich covariance is not
    positive definite (its intervals would say nothing, or, as here on the independence working
    correlation, IMP/CON 2.3 to 25 at p = 0.001 from two people); the fit says so and gives the
    exact conditional tests instead of raising."""
    counts = [("sim-00", "con", "1", 1, 1), ("sim-00", "imp", "2", 2, 3), ("sim-00", "exp", "3", 3, 3),
              ("sim-01", "imp", "1", 1, 3), ("sim-01", "exp", "2", 2, 1), ("sim-01", "con", "3", 3, 0)]
    rows = [{"participant": p, "condition": c, "config": k, "position": n, "duration": 420.0,
             "pick_failures": y} for p, c, k, n, y in counts]
    fit = models.fit_counts(rows, "pick_failures", PAIRS, check=False)
    assert fit.model == "none" and any("not positive definite" in note for note in fit.notes)
    totals = {"con": 1, "imp": 6, "exp": 4}
    for (a, b), r in fit.ratios.items():
        assert r.method == "exact"
        assert (r.ratio, r.ci, r.p) == models.exact_rate_ratio(totals[a], 840.0, totals[b], 840.0)


def test_kaplan_meier_by_hand():
    # Completions at 2, 3, 5, 8; censored at 3 (same time as a completion: still at risk) and 7.
    rows = [{"completion": done, "completion_time": t if done else None, "duration": t}
            for t, done in ((2, True), (3, True), (3, False), (5, True), (7, False), (8, True))]
    curve = models.completion_curve("exp", rows)
    assert curve.t.tolist() == [0, 2, 3, 5, 7, 8]
    # 1; x 5/6 (6 at risk); x 4/5 (5 at risk at 3); x 2/3 (3 at risk at 5); x 0/1 (1 at risk at 8)
    assert 1 - curve.completed == pytest.approx([1, 5 / 6, 2 / 3, 4 / 9, 4 / 9, 0])
    assert curve.median == 5 and curve.completions == 4 and curve.trials == 6
    assert (curve.lower <= curve.completed + 1e-12).all() and (curve.completed <= curve.upper + 1e-12).all()
    never = models.completion_curve("con", [{"completion": False, "duration": 420.0}] * 2)
    assert never.median is None and never.completed.tolist() == [0, 0]


def test_logrank_and_completion_rate():
    fast = [{"completion": True, "completion_time": 100.0 + 10 * i, "duration": 100.0 + 10 * i}
            for i in range(10)]
    slow = [{"completion": i < 3, "completion_time": 350.0 + i if i < 3 else None, "duration": 420.0}
            for i in range(10)]
    test = models.logrank({"exp": fast, "con": slow}, [("exp", "con")])
    assert test.df == 1 and test.p < 0.001
    statistic, p, p_holm = test.pairs[("exp", "con")]
    assert statistic == pytest.approx(test.statistic) and p == pytest.approx(test.p) and p_holm == p
    assert math.isnan(models.logrank({"a": slow[3:], "b": slow[3:]}, [("a", "b")]).p)
    assert models.completion_rate(2, 4) == (0.5, pytest.approx((0.15004, 0.84996), abs=1e-5))  # Wilson
    assert models.completion_rate(0, 4)[1] == pytest.approx((0.0, 0.48989), abs=1e-5)


def test_mixed_model_recovers_a_condition_effect():
    rng = np.random.default_rng(11)
    truth = {"exp": 3.4, "imp": 3.8, "con": 4.4}  # EXP - CON = -1.0
    observations = []
    for p in range(24):
        effect = rng.normal(0.0, 0.8)
        observations += [(f"p{p}", c, m + effect + rng.normal(0.0, 0.5)) for c, m in truth.items()]
    fit = models.condition_lmm(observations, "workload", ("exp", "imp", "con"), PAIRS)
    assert fit.participants == 24 and fit.observations == 72
    diff, (low, high), p, p_holm = fit.differences[("exp", "con")]
    assert low < -1.0 < high and high < 0 and p_holm < 0.001
    means = {c: mean for c, (mean, _, _) in fit.means.items()}
    assert means["exp"] - means["con"] == pytest.approx(diff)
    assert means["exp"] < means["imp"] < means["con"]
    assert models.condition_lmm([("p1", "exp", 3.0), ("p1", "con", 4.0)]) is None  # one participant


def test_multinomial_and_preferences():
    # n = 3 over 3 conditions, uniform: (3,0,0)-like outcomes 1/27 each (3), (2,1,0)-like 3/27 (6),
    # (1,1,1) 6/27.
    assert models.multinomial_test([3, 0, 0]) == (pytest.approx(3 / 27), "exact")
    assert models.multinomial_test([2, 1, 0])[0] == pytest.approx(21 / 27)
    assert models.multinomial_test([1, 1, 1])[0] == pytest.approx(1.0)
    # The paper: even preferences rejected for EQ1, EQ3, EQ4, not for EQ2 (counts EXP, CON, IMP).
    paper = ([11, 1, 8], [10, 3, 7], [14, 1, 5], [14, 2, 4])
    assert [models.multinomial_test(c)[0] < 0.05 for c in paper] == [True, False, True, True]
    assert models.multinomial_test([150, 30, 30])[1] == "chi-square"
    # Holm: sorted p's times 3, 2, 1, made non-decreasing; output in input order.
    assert models.adjust([0.04, 0.01, 0.03]) == pytest.approx([0.06, 0.03, 0.06])
    assert models.adjust([0.5, 0.01, 0.6]) == pytest.approx([1.0, 0.03, 1.0])
    rows = models.pairwise_preferences({"exp": 12, "con": 1, "imp": 0}, [("exp", "con"), ("con", "imp")])
    assert rows[0]["p"] == pytest.approx(2 * 14 / 2**13)  # 2 (C(13,0) + C(13,1)) / 2^13
    assert tuple(round(100 * x) for x in rows[0]["ci"]) == (64, 100)  # the paper's EQ0 interval
