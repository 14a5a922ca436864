"""How often the failure-count models' 95% intervals cover the true rate ratio, in simulated studies
of the paper's size: why `teleop_drake.study.analysis.models.fit_counts` takes the GEE as primary and
shows the Bayesian GLMM as a check. Too slow for the test suite (a minute or two).

    .venv/bin/python bench/count_models.py [--studies 200] [--participants 20] [--seed 0] [--json OUT]

Each study: every participant does each condition once, in a random order and on a random
configuration; pick failures Poisson with rates CON 4.0, IMP 2.5, EXP 1.1 per trial (about the
paper's), a log-normal participant effect (SD 0.6), a learning effect (x0.85 per position) and a
configuration effect. Prints, per interval and ratio, the fraction of studies whose interval covers
the truth: the primary GEE (bias-reduced sandwich), the GLMM check (PoissonBayesMixedGLM, VB), and for
comparison the GEE with the plain sandwich and a Poisson GLM with cluster-robust errors.
"""

import argparse
import json
import math
import platform
import sys
import time
import warnings

import numpy as np

RATE = {"con": 4.0, "imp": 2.5, "exp": 1.1}
PAIRS = [("exp", "imp"), ("exp", "con"), ("imp", "con")]


def study(rng: np.random.Generator, participants: int) -> list[dict]:
    rows = []
    for p in range(participants):
        effect = rng.normal(0.0, 0.6)
        for k, (condition, config) in enumerate(zip(rng.permutation(list(RATE)), rng.permutation(3))):
            mu = RATE[condition] * math.exp(effect) * 0.85**k * (1.0, 1.2, 0.9)[config]
            rows.append({"participant": f"sim-{p:02d}", "condition": str(condition), "position": k + 1,
                         "config": str(config + 1), "duration": 420.0, "pick_failures": int(rng.poisson(mu))})
    return rows


def sandwich_intervals(rows: list[dict]) -> dict[str, dict[tuple[str, str], tuple[float, float]]]:
    """The comparison fits: GEE with the plain sandwich, GLM with cluster-robust errors."""
    import pandas as pd
    import statsmodels.api as sm
    import statsmodels.formula.api as smf

    frame = pd.DataFrame(rows)
    formula = "pick_failures ~ C(condition, Treatment('con')) + C(position) + C(config)"
    fits = {
        "GEE, plain sandwich": smf.gee(formula, "participant", frame, family=sm.families.Poisson(),
                                       cov_struct=sm.cov_struct.Exchangeable()).fit(),
        "GLM, cluster-robust": smf.glm(formula, frame, family=sm.families.Poisson()).fit(
            cov_type="cluster", cov_kwds={"groups": pd.factorize(frame["participant"])[0]}),
    }
    out = {}
    for name, fit in fits.items():
        names = list(fit.params.index)
        cov = np.asarray(fit.cov_params())
        out[name] = {}
        for a, b in PAIRS:
            L = np.zeros(len(names))
            for condition, sign in ((a, 1), (b, -1)):
                if condition != "con":
                    L[names.index(f"C(condition, Treatment('con'))[T.{condition}]")] = sign
            est, se = float(L @ fit.params.to_numpy()), float(math.sqrt(L @ cov @ L))
            out[name][(a, b)] = (math.exp(est - 1.96 * se), math.exp(est + 1.96 * se))
    return out


def main(argv=None) -> int:
    from teleop_drake.study.analysis.models import fit_counts

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--studies", type=int, default=200)
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the coverage figures here")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    hits: dict[str, dict[str, list[bool]]] = {}
    start = time.perf_counter()
    for _ in range(args.studies):
        rows = study(rng, args.participants)
        fit = fit_counts(rows, "pick_failures", PAIRS)
        intervals = {"GEE, bias-reduced (primary)": {p: r.ci for p, r in fit.ratios.items()},
                     "GLMM, VB (check)": {p: r.check[1] for p, r in fit.ratios.items()}}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            intervals |= sandwich_intervals(rows)
        for name, by_pair in intervals.items():
            for (a, b), (low, high) in by_pair.items():
                hits.setdefault(name, {}).setdefault(f"{a}/{b}", []).append(low < RATE[a] / RATE[b] < high)
    coverage = {name: {pair: float(np.mean(h)) for pair, h in by_pair.items()}
                for name, by_pair in hits.items()}
    print(f"{args.studies} studies of {args.participants} participants, 95% intervals covering the truth:")
    for name, by_pair in coverage.items():
        print(f"  {name:30s} " + "  ".join(f"{pair} {value:.3f}" for pair, value in by_pair.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"studies": args.studies, "participants": args.participants, "seed": args.seed,
                       "coverage": coverage, "seconds": time.perf_counter() - start,
                       "machine": platform.processor() or platform.machine()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
