"""The report of a synthetic study directory (`teleop-drake simreport DIR`): one docs-ready
``report.md`` that keeps the study's main comparison apart from its controls and its sensitivity
sweep, so that neither can be pooled into it.

- Completeness, first: how many of the trials planned in study.json are done, per part (main,
  negative control, positive control); a study not finished is marked "Partial: K of N trials".
- Main comparison: `report.analysis_lines` of the main skill in the main conditions only
  (`report.study_selection`), with the paper's numbers beside.
- Controls. Negative: EXP, EXP-NOFILTER (each exp trial again with the collision filter off) and
  CON of the main skill in one failure model (`models.fit_counts`: GEE within participant, whose
  clusters hold each exp trial and its repeat, or exact conditional intervals where an arm has no
  events), a sign test over the matched pairs, and the issue's check: EXP's pick-failure advantage
  over CON shrinks with the filter off when EXP-NOFILTER/CON lies above EXP/CON (its ratio moves
  toward 1), within the noise unless EXP-NOFILTER/EXP is itself above 1. Positive: the noise-free
  operator per condition, the upper bound, beside the main study.
- Calibration: the calibration report (scripts/calibrate_operator.py) linked and embedded, and
  whether operators/person.py's ``calibrated`` skill is the fit it chose.
- Sensitivity: a sweep directory (scripts/sensitivity_sweep.py), per skill variant the failures per
  trial of each condition and whether the conditions' order by pick failures per trial is the main
  study's; then the rate ratios pooled over the variants beside the main study's.
- Method and Reproduce: the design from study.json and the commands.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from teleop_drake.errors import UsageError, run_script
from teleop_drake.operators.person import SKILLS, parse_skill
from teleop_drake.study.analysis import models, report
from teleop_drake.study.analysis.report import (
    Row,
    RowSelection,
    condition_of,
    fmt,
    fmt_p,
    is_error,
    label,
    load_rows,
    ordered_conditions,
)
from teleop_drake.study.runtime.simstudy import (
    DEFAULT_CONDITIONS,
    DEFAULT_CONFIGS,
    NEGATIVE_CONTROL,
    POSITIVE_CONTROL_SKILL,
    STUDY_JSON,
    SUMMARY_CSV,
)

REPORT_MD = "report.md"
DEFAULT_CALIBRATION = Path("docs/simstudy/calibration.md")
SWEEP_SCRIPT = "scripts/sensitivity_sweep.py"
CALIBRATION_SCRIPT = "scripts/calibrate_operator.py"
NEGATIVE_PAIRS = (("exp", "con"), (NEGATIVE_CONTROL, "con"), (NEGATIVE_CONTROL, "exp"))
PAIR_KEY = ("participant", "config", "position", "seed")  # an exp trial and its exp-nofilter repeat


@dataclass(frozen=True)
class SimStudy:
    """A synthetic study directory as read: study.json's parameters and planned trials, and the
    summary.csv rows (none yet when no trial has finished)."""

    directory: Path
    parameters: dict[str, Any]
    planned: list[dict[str, Any]]
    rows: list[Row]
    main: RowSelection  # the main comparison's rows (`report.study_selection`)

    @property
    def positive_skill(self) -> str:
        controls = self.parameters.get("controls") or {}
        return (controls.get("positive") or {}).get("skill", POSITIVE_CONTROL_SKILL)

    def done(self) -> set[str]:
        """Names of the planned trials with a row and no error."""
        planned = {t["name"] for t in self.planned}
        return {r["trial"] for r in self.rows if r.get("trial") in planned and not is_error(r)}


def load_study(directory: str | os.PathLike[str]) -> SimStudy:
    """Reads a directory written by `simstudy.run_study`. Raises ValueError naming the fix when it
    has no readable study.json."""
    directory = Path(directory)
    path = directory / STUDY_JSON
    if not path.is_file():
        raise ValueError(f"{directory} has no {STUDY_JSON}: give a directory written by `teleop-drake "
                         f"simstudy --out DIR` (for other studies use `teleop-drake analyze`)")
    try:
        study = json.loads(path.read_text())
        parameters, planned = study["parameters"], study["trials"]
        names = [t["name"] for t in planned]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"cannot read {path} ({e}); run the study's simstudy command again to rewrite "
                         f"it") from None
    if len(set(names)) != len(names):
        raise ValueError(f"{path} plans some trials twice; run the study's simstudy command again")
    rows = load_rows(directory / SUMMARY_CSV) if (directory / SUMMARY_CSV).is_file() else []
    return SimStudy(directory, parameters, planned, rows, report.study_selection(directory))


# ----------------------------------------------------------------------------------------- completeness


def parts(study: SimStudy) -> dict[str, list[dict[str, Any]]]:
    """The planned trials by part: main study, negative control, positive control (and other, for
    trials of none), each in plan order."""
    main = study.main
    out: dict[str, list[dict[str, Any]]] = {"main study": [], "negative control": [],
                                            "positive control": [], "other": []}
    for t in study.planned:
        if main.keeps(t):
            out["main study"].append(t)
        elif t["condition"] == NEGATIVE_CONTROL:
            out["negative control"].append(t)
        elif t["skill"] == study.positive_skill:
            out["positive control"].append(t)
        else:
            out["other"].append(t)
    return {k: v for k, v in out.items() if v}


def completeness(study: SimStudy, subject: str = "") -> str:
    """The report's first sentence: "Complete: all N planned trials are done (...)" or
    "**Partial: K of N trials done** (...)", with the count per part and the failed trials;
    `subject` goes before it ("Sweep: ")."""
    done = study.done()
    failed = {r["trial"] for r in study.rows if is_error(r)} & {t["name"] for t in study.planned}
    n, k = len(study.planned), len(done)
    split = parts(study)
    per_part = [f"{name} {sum(t['name'] in done for t in ts)} of {len(ts)}"
                for name, ts in split.items()] if len(split) > 1 else []
    if k == n:
        return f"{subject}Complete: all {n} planned trials are done" + (
            f" ({'; '.join(per_part)})." if per_part else ".")
    counts = "; ".join([*per_part, f"{len(failed)} failed, {n - k - len(failed)} not run yet"])
    return (f"{subject}**Partial: {k} of {n} trials done** ({counts}). Every figure below is of the "
            f"trials done so far; run the study's command again (Reproduce) to finish it.")


def ended_early(study: SimStudy) -> str | None:
    """A sentence naming the done trials that ended before their time limit without completing
    (the simulator's solver gave up: trial.SOLVER_FAILURE), or None: they count as shorter trials."""
    limits = {t["name"]: float(t.get("time_limit", 0.0)) for t in study.planned}
    short = sorted(r["trial"] for r in study.rows if r.get("trial") in study.done()
                   and not r.get("completion") and r.get("duration") is not None
                   and float(r["duration"]) < limits[r["trial"]] - 1.0)
    if not short:
        return None
    return (f"{len(short)} trial(s) ended before their time limit without completing, where Drake's SAP "
            f"solver failed to converge (a reproducible step); each counts as a shorter trial, its "
            f"duration the exposure of its failure counts and its completion censored there: "
            f"{', '.join(f'`{name}`' for name in short)}.")


# ---------------------------------------------------------------------------------------------- controls


def _analysed(rows: Sequence[Row]) -> list[Row]:
    return [r for r in rows if not is_error(r) and not report.is_warmup(r)]


@dataclass(frozen=True)
class NegativeControl:
    """The negative control's failure models (pick and place, pairs `NEGATIVE_PAIRS`) and, per
    metric, the matched (exp, exp-nofilter) pairs' signs: (more with the filter off, fewer, equal)."""

    fits: dict[str, models.CountModel]
    signs: dict[str, tuple[int, int, int]]
    unmatched: int


def negative_control(rows: Sequence[Row], main: RowSelection) -> NegativeControl | str:
    """EXP, EXP-NOFILTER and CON trials of the main skill in one model per failure metric, or a
    sentence saying why not (a condition without trials)."""
    keep = RowSelection(main.skills, ("con", "exp", NEGATIVE_CONTROL))
    rows = _analysed(keep.apply(rows)[0])
    have = {condition_of(r) for r in rows}
    missing = [label(c) for c in ("con", "exp", NEGATIVE_CONTROL) if c not in have]
    if missing:
        return f"Not computed: no {' or '.join(missing)} trials done."
    fits = {metric: models.fit_counts(rows, metric, NEGATIVE_PAIRS, check=False)
            for metric in report.FAILURE_METRICS}

    def key(r: Row) -> tuple[str, ...]:
        return tuple(str(r.get(k)) for k in PAIR_KEY)
    exp = {key(r): r for r in rows if condition_of(r) == "exp"}
    pairs = [(exp[key(r)], r) for r in rows if condition_of(r) == NEGATIVE_CONTROL and key(r) in exp]
    unmatched = sum(condition_of(r) == NEGATIVE_CONTROL for r in rows) - len(pairs)
    signs = {}
    for metric in report.FAILURE_METRICS:
        d = np.array([float(off[metric]) - float(on[metric]) for on, off in pairs])
        signs[metric] = (int((d > 0).sum()), int((d < 0).sum()), int((d == 0).sum()))
    return NegativeControl(fits, signs, unmatched)


def shrink_sentence(exp_con: models.RateRatio, off_con: models.RateRatio,
                    off_exp: models.RateRatio | None = None) -> str:
    """The issue's check in one sentence: EXP's pick-failure advantage over CON "shrinks" with the
    filter off when EXP-NOFILTER/CON is above EXP/CON (the ratio moves toward 1), else "does not
    shrink"; no advantage (EXP/CON not below 1) leaves nothing to shrink. Given the direct ratio
    EXP-NOFILTER/EXP, a shrink it gives no evidence for is said to be within the noise."""
    on, off = report._ratio_ci(exp_con.ratio, exp_con.ci), report._ratio_ci(off_con.ratio, off_con.ci)
    both = f"EXP-NOFILTER/CON {off} against EXP/CON {on}"
    if math.isnan(exp_con.ratio) or exp_con.ratio >= 1:
        return (f"EXP has no pick-failure advantage over CON to lose ({both}): the negative control "
                f"cannot show it shrinking.")
    if off_con.ratio > exp_con.ratio:
        past = " and past it (more pick failures than CON)" if off_con.ratio > 1 else ""
        noise = ""
        if off_exp is not None and not (off_exp.p_adjusted < report.ALPHA and off_exp.ci[0] > 1):
            direct = report._ratio_ci(off_exp.ratio, off_exp.ci)
            noise = (f"; but within the noise: EXP-NOFILTER/EXP {direct} gives no evidence that the "
                     f"filter lowers pick failures")
        return (f"With the collision filter off, EXP's pick-failure advantage over CON shrinks: {both}, "
                f"the ratio moves toward 1{past}{noise}.")
    return (f"With the collision filter off, EXP's pick-failure advantage over CON does not shrink: "
            f"{both}, the ratio does not move toward 1; by the issue's check the advantage does not "
            f"come from the collision filter, a sign that the operator model is rigged.")


def _sign_sentence(noun: str, signs: tuple[int, int, int]) -> str:
    more, fewer, equal = signs
    n = more + fewer
    p = "-" if n == 0 else fmt_p(stats.binomtest(more, n, 0.5).pvalue)
    return (f"Matched pairs (the exp trial and its repeat with the filter off: same participant, seed, "
            f"configuration and position), {noun}: more with the filter off in {more}, fewer in {fewer}, "
            f"equal in {equal}; exact sign test p = {p}.")


def negative_lines(control: NegativeControl | str, depth: int) -> list[str]:
    h = "#" * depth
    lines = [f"{h} Negative control: the collision filter off", "",
             "Each exp trial is run again as EXP-NOFILTER: the operator sees and does what it does in "
             "exp, but the ghost is offered at the best candidate near the anchor, colliding or not. "
             "If EXP's advantage over CON does not shrink with the filter off, the advantage does not "
             "come from the filter.", ""]
    if isinstance(control, str):
        return [*lines, control, ""]
    pick = control.fits["pick_failures"].ratios
    shrink = shrink_sentence(pick[("exp", "con")], pick[(NEGATIVE_CONTROL, "con")],
                             pick[(NEGATIVE_CONTROL, "exp")])
    lines += [f"- {shrink}",
              f"- Filter off against on: {report.compare(pick[(NEGATIVE_CONTROL, 'exp')], 'pick failures')}",
              *(f"- {_sign_sentence(noun, control.signs[m])}" for m, noun in report.FAILURE_METRICS.items())]
    if control.unmatched:
        lines.append(f"- {control.unmatched} EXP-NOFILTER trials have no exp trial done to pair with.")
    lines.append("")
    for metric, noun in report.FAILURE_METRICS.items():
        fit = control.fits[metric]
        lines += [f"{h}# {noun.capitalize()}", "", report.means_table(fit), "", report.ratio_table(fit), ""]
    return [*lines, *(f"- {m}" for m in report._model_methods(control.fits)),
            "- One model of the three conditions' trials (so EXP/CON differs slightly from the main "
            "table's); p Holm-adjusted over its three pairs.", ""]


def positive_lines(study: SimStudy, n_boot: int, seed: int, depth: int) -> list[str]:
    """The noise-free operator per condition, the upper bound, beside the main study."""
    h = "#" * depth
    skill = study.positive_skill
    lines = [f"{h} Positive control: the noise-free operator", "",
             f"Skill `{skill}`: no perception or velocity noise and no slips, a servo with a short delay; "
             f"one trial per condition and configuration. The task's ceiling under each condition.", ""]
    rows = RowSelection((skill,)).apply(study.rows)[0]
    if not _analysed(rows):
        return [*lines, "Not computed: no positive-control trial done.", ""]
    summary = report.condition_summary(rows, n_boot, seed)
    header, cells = report._condition_cells(summary)
    lines += [report._markdown_table(header, cells), ""]
    main_rows = study.main.apply(study.rows)[0]
    main = report.condition_summary(main_rows, n_boot, seed) if _analysed(main_rows) else {}
    for condition, s in summary.items():
        m = main.get(condition)
        if not s["trials"] or not m or not m["trials"]:
            continue
        ceiling = s["pick_failures"]["mean"] <= m["pick_failures"]["mean"] \
            and s["completion_rate"] >= m["completion_rate"]
        lines.append(f"- {label(condition)}: noise-free {report._pct(s['completion_rate'])} completed, "
                     f"{fmt(s['pick_failures']['mean'])} pick failures per trial; main study "
                     f"{report._pct(m['completion_rate'])}, {fmt(m['pick_failures']['mean'])}"
                     + ("." if ceiling else ": the main study does better than its upper bound here."))
    return [*lines, ""]


# ----------------------------------------------------------------------------------------------- platform
PLATFORM_COLUMN = "platform"  # simstudy.platform_of: what ran a trial


def platform_lines(study: SimStudy, depth: int) -> list[str]:
    """Where the main study's trials ran and, when on more than one platform, whether that decides
    anything: per platform and condition the trials, completions and failures per trial, and the
    main rate ratios adjusted for the platform (a factor term) beside the unadjusted ones. A study
    shared between machines puts its conditions on them unevenly (shards take plan places, not
    conditions), and each platform's round-off gives each trial another course."""
    h = "#" * depth
    rows = _analysed(study.main.apply(study.rows)[0])
    if not rows:
        return []
    lines = [f"{h} Where the trials ran", ""]
    # "unknown": a summary written before the column existed
    rows = [dict(r, **{PLATFORM_COLUMN: str(r.get(PLATFORM_COLUMN) or "unknown")}) for r in rows]
    platforms = sorted({r[PLATFORM_COLUMN] for r in rows})
    if len(platforms) == 1:
        return [*lines, f"Every main trial ran on one platform: {platforms[0]}.", ""]
    conditions = ordered_conditions(condition_of(r) for r in rows)
    cells = []
    for name in platforms:
        for condition in conditions:
            group = [r for r in rows if r[PLATFORM_COLUMN] == name and condition_of(r) == condition]
            if not group:
                continue
            done = int(models.trial_times(group)[1].sum())
            cells.append([name, label(condition), str(len(group)),
                          f"{done} ({report._pct(done / len(group))})",
                          *(fmt(np.mean([float(r[m]) for r in group])) for m in report.FAILURE_METRICS)])
    lines += [f"The main trials ran on {len(platforms)} platforms. A trial's course depends on the "
              "platform (a difference in the last bit of a contact force grows into another trial "
              "within seconds), and a study shared between machines need not put the conditions on "
              "them evenly (shards take places in the plan), so the platform could stand in for the "
              "condition if one platform made trials go better.",
              "", report._markdown_table(["platform", "condition", "trials", "completed", *(
                  f"{noun}/trial" for noun in report.FAILURE_METRICS.values())], cells), ""]
    pairs = report.ratio_order(conditions)
    adjusted_lines = []
    for metric, noun in report.FAILURE_METRICS.items():
        plain = models.fit_counts(rows, metric, pairs, check=False)
        adjusted = models.fit_counts(rows, metric, pairs, check=False, covariates=(PLATFORM_COLUMN,))
        for pair in pairs:
            a, b = plain.ratios[pair], adjusted.ratios[pair]
            adjusted_lines.append([noun, f"{label(pair[0])}/{label(pair[1])}",
                                   report._ratio_ci(a.ratio, a.ci), report._ratio_ci(b.ratio, b.ci),
                                   fmt_p(b.p_adjusted)])
        if PLATFORM_COLUMN not in adjusted.terms:
            adjusted_lines.append([noun, "-", "-", "-", "the platform term could not be fitted: "
                                   + "; ".join(adjusted.notes)])
    lines += ["Rate ratios of the main comparison (GEE as above), and with the platform as a further "
              "factor term:", "",
              report._markdown_table(["failures", "A/B", "M_A/M_B [95% CI]",
                                      "adjusted for the platform [95% CI]", "p (Holm), adjusted"],
                                     adjusted_lines), ""]
    return lines


# ------------------------------------------------------------------------------------------- calibration


def _demoted(markdown: str, levels: int) -> list[str]:
    return [("#" * levels + line) if re.match(r"#+ ", line) else line for line in markdown.splitlines()]


def calibration_lines(path: Path, out_dir: Path, depth: int) -> list[str]:
    """The calibration report linked and embedded (its headings below this section's), and whether
    person.SKILLS["calibrated"] is the skill it chose (from the .json beside it)."""
    h = "#" * depth
    lines = [f"{h} Calibration", ""]
    if not path.is_file():
        return [*lines, f"No calibration report at `{path}`: the operator's skill has not been fitted "
                f"on con yet (see Reproduce).", ""]
    link = os.path.relpath(path.resolve(), out_dir.resolve())
    lines += [f"Fitted on con alone, then imp and exp predicted with no refit: [{path.name}]({link}), "
              f"embedded here.", ""]
    chosen_path = path.with_suffix(".json")
    if chosen_path.is_file():
        try:
            chosen = json.loads(chosen_path.read_text())["chosen"]
            same = parse_skill(chosen) == SKILLS["calibrated"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            lines += [f"Its {chosen_path.name} cannot be read ({e}).", ""]
        else:
            lines += [f"The `calibrated` skill of operators/person.py {'is' if same else 'is NOT'} the "
                      f"chosen `{chosen}`" + ("." if same else ": update it before running the study."), ""]
    return [*lines, *_demoted(path.read_text(), depth), ""]


# ------------------------------------------------------------------------------------------- sensitivity


def ordering(means: dict[str, float]) -> tuple[tuple[str, ...], ...] | None:
    """Conditions from fewest to most pick failures per trial, tied ones grouped; None when a mean
    is missing."""
    if not means or any(math.isnan(v) for v in means.values()):
        return None
    groups: dict[float, list[str]] = {}
    for condition in ordered_conditions(means):
        groups.setdefault(round(means[condition], 9), []).append(condition)
    return tuple(tuple(groups[v]) for v in sorted(groups))


def ordering_text(order: tuple[tuple[str, ...], ...] | None) -> str:
    return "-" if order is None else " < ".join(" = ".join(label(c) for c in g) for g in order)


def _per_trial(rows: Sequence[Row], conditions: Sequence[str], metric: str) -> dict[str, float]:
    out = {}
    for c in conditions:
        values = [float(r[metric]) for r in rows if condition_of(r) == c]
        out[c] = float(np.mean(values)) if values else math.nan
    return out


def sensitivity_lines(sweep: SimStudy | None, study: SimStudy, depth: int) -> list[str]:
    """Per skill variant of the sweep: failures per trial by condition and whether the order of the
    conditions by pick failures per trial is the main study's."""
    h = "#" * depth
    lines = [f"{h} Sensitivity", ""]
    if sweep is None:
        return [*lines, f"No sweep given (`--sweep DIR`; run one with `{SWEEP_SCRIPT}`, see Reproduce).", ""]
    selection = sweep.main
    conditions = list(selection.conditions or DEFAULT_CONDITIONS)
    main_rows = _analysed(study.main.apply(study.rows)[0])
    main_order = ordering(_per_trial(main_rows, conditions, "pick_failures"))
    variants = {v["skill"]: v for v in (sweep.parameters.get("sweep") or {}).get("variants", ())}
    lines += [completeness(sweep, "Sweep: "), "",
              f"Main study's order by pick failures per trial: {ordering_text(main_order)}.", ""]
    assisted = [c for c in conditions if c != "con"]
    below = f"{' and '.join(label(c) for c in assisted)} below CON"
    header = ["variant", "skill", "trials", *(f"{label(c)} pick / place per trial" for c in conditions),
              below, "order by pick failures", "as the main study"]
    cells, same, fewer = [], 0, 0
    for skill in selection.skills or sorted({str(r.get("skill")) for r in sweep.rows}):
        rows = _analysed(RowSelection((skill,), tuple(conditions)).apply(sweep.rows)[0])
        pick = _per_trial(rows, conditions, "pick_failures")
        place = _per_trial(rows, conditions, "place_failures")
        order = ordering(pick)
        verdict = "-" if order is None or main_order is None else ("yes" if order == main_order else "no")
        same += verdict == "yes"
        helped = ("-" if order is None or "con" not in pick
                  else "yes" if all(pick[c] < pick["con"] for c in assisted) else "no")
        fewer += helped == "yes"
        v = variants.get(skill)
        name = f"{v['parameter']} ×{v['factor']:g} ({v['value']:.3g})" if v else skill
        cells.append([name, f"`{skill}`", str(len(rows)),
                      *(f"{fmt(pick[c])} / {fmt(place[c])}" for c in conditions), helped,
                      ordering_text(order), verdict])
    lines += [report._markdown_table(header, cells), "",
              f"The order of the conditions by pick failures per trial is the main study's in {same} of "
              f"{len(cells)} variants (ties count as a different order); {below} by pick failures per "
              f"trial in {fewer} of them.", ""]
    lines += pooled_sweep_lines(sweep, main_rows, conditions)
    time_limits = sweep.parameters.get("time_limits") or [sweep.parameters.get("time_limit")]
    lines += [f"Sweep design: {sweep.parameters.get('design', {}).get('trials_per_cell', '?')} trial per "
              f"condition × configuration ({', '.join(sweep.parameters.get('configs') or ())}) × variant, "
              f"{', '.join(f'{t:g}' for t in time_limits if t is not None)} s trials; raw means per trial "
              f"(few trials: an order, not a test).", ""]
    return lines


def pooled_sweep_lines(sweep: SimStudy, main_rows: Sequence[Row], conditions: Sequence[str]) -> list[str]:
    """The sweep's rate ratios pooled over its variants, beside the main study's: the main
    comparison's failure model fitted to all the sweep's trials of `conditions`. Each variant's
    simulated person is a cluster, so the ratios are marginal over the variants and the intervals
    allow for a variant's trials going alike."""
    rows = _analysed(RowSelection(None, tuple(conditions)).apply(sweep.rows)[0])
    pooled_fits = report.failure_models(rows, check=False)
    if not pooled_fits:
        return []
    main_fits = report.failure_models(main_rows, check=False) if main_rows else {}
    cells, notes = [], []
    for metric, noun in report.FAILURE_METRICS.items():
        pooled, main = pooled_fits[metric], main_fits.get(metric)
        for pair, a in pooled.ratios.items():
            b = main.ratios.get(pair) if main is not None else None
            cells.append([noun, f"{label(pair[0])}/{label(pair[1])}", report._ratio_ci(a.ratio, a.ci),
                          fmt_p(a.p_adjusted), a.method,
                          "-" if b is None else report._ratio_ci(b.ratio, b.ci)])
        notes += [f"{noun}: {note}" for note in pooled.notes]
    people = len({str(r.get("participant")) for r in rows})
    return ["Pooled over the variants (the main comparison's failure model on all "
            f"{len(rows)} of the sweep's trials, {people} simulated people as clusters: so few that "
            "the sandwich intervals are approximate):", "",
            report._markdown_table(["failures", "A/B", "sweep, pooled [95% CI]", "p (Holm)", "method",
                                    "main study [95% CI]"], cells), "",
            *([("Model notes: " + "; ".join(notes) + "."), ""] if notes else [])]


# ------------------------------------------------------------------------------------- method, reproduce


def _design(parameters: dict[str, Any]) -> dict[str, Any]:
    """study.json's design; for a study.json from before the design was recorded, as its other
    keys tell it."""
    if parameters.get("design"):
        return parameters["design"]
    cells = "trials_per_cell" in parameters
    keys = ("trials_per_cell", "n_participants", "skills", "conditions", "configs")
    return {"kind": "cells" if cells else "participants", **{k: parameters.get(k) for k in keys}}


def simstudy_command(study: SimStudy) -> str:
    """The `teleop-drake simstudy` command that plans this study (from study.json)."""
    p = study.parameters
    design = _design(p)
    words = ["teleop-drake", "simstudy"]
    if design.get("kind") == "cells":
        words += ["--trials", str(design["trials_per_cell"])]
        for skill in design.get("skills") or ():
            words += ["--skill", skill]
    else:
        words += ["--participants", str(design.get("n_participants", 20))]
        if design.get("skill"):
            words += ["--skill", design["skill"]]
    if list(design.get("conditions") or DEFAULT_CONDITIONS) != list(DEFAULT_CONDITIONS):
        words += ["--conditions", ",".join(design["conditions"])]
    if list(design.get("configs") or DEFAULT_CONFIGS) != list(DEFAULT_CONFIGS):
        words += ["--configs", ",".join(design["configs"])]
    if p.get("controls"):
        words.append("--controls")
    if p.get("time_limit") is not None and float(p["time_limit"]) != 420.0:
        words += ["--time-limit", f"{float(p['time_limit']):g}"]
    if p.get("base_seed"):
        words += ["--seed", str(p["base_seed"])]
    if p.get("scenario", "default") != "default":
        words += ["--scenario", p["scenario"]]
    return shlex.join([*words, "--workers", "2", "--out", str(study.directory)])


def method_lines(study: SimStudy, depth: int) -> list[str]:
    h = "#" * depth
    p = study.parameters
    design = _design(p)
    main = study.main
    if design.get("kind") == "cells":
        how = (f"{design.get('trials_per_cell')} trials of every condition × configuration × skill cell, "
               f"the same simulated person (skill, seed) in every condition of a cell, each at position 1")
    else:
        how = (f"{design.get('n_participants', len(p.get('participants') or ()))} simulated participants "
               f"(one seed each), each doing every condition once: condition order from a Williams design, "
               f"configuration order from a cyclic Latin square chosen independently; a trial's position "
               f"is its place in the session and the operator's practice the trials before it")
    controls = p.get("controls") or {}
    negative, positive = controls.get("negative") or {}, controls.get("positive") or {}
    lines = [f"{h} Method", "",
             f"- Design: {how}; conditions {', '.join(label(c) for c in main.conditions or ())}, "
             f"configurations {', '.join(p.get('configs') or ())}, skill "
             f"{', '.join(f'`{s}`' for s in main.skills or ())}, {fmt(p.get('time_limit'))} s simulated "
             f"trials, scenario `{p.get('scenario', 'default')}`, base seed {p.get('base_seed', 0)}.",
             "- One synthetic operator in every condition (operators/person.py, operators/synthetic.py): "
             "it decides to close or open the gripper by one rule on its own noisy estimate of the "
             "alignment; assistance only moves the arm.",
             "- Its skill is fitted on con alone (Calibration); imp and exp are predictions, not fits."]
    if controls:
        lines.append(f"- Controls: negative, each exp trial again as {label(NEGATIVE_CONTROL)} "
                     f"({negative.get('n_trials', '?')} trials); positive, skill `{study.positive_skill}` "
                     f"in {', '.join(label(c) for c in positive.get('conditions', ()))} on each "
                     f"configuration ({positive.get('n_trials', '?')} trials). Neither enters the main "
                     f"comparison.")
    lines.append("- Statistics: the main comparison's Methods (above).")
    return [*lines, ""]


def reproduce_lines(study: SimStudy, calibration: Path, sweep: SimStudy | None, command: str | None,
                    depth: int) -> list[str]:
    h = "#" * depth
    sweep_words = ["python", SWEEP_SCRIPT, str(sweep.directory if sweep is not None else "out/sweep")]
    if sweep is not None and sweep.parameters.get("time_limit") not in (None, 240.0):
        sweep_words += ["--time-limit", f"{float(sweep.parameters['time_limit']):g}"]
    return [f"{h} Reproduce", "", "```bash",
            f"python {CALIBRATION_SCRIPT} run out/calibration --workers 2   # con only; run again to resume",
            f"python {CALIBRATION_SCRIPT} fit out/calibration --report {calibration}",
            "# put the chosen skill into operators/person.py's SKILLS['calibrated'], then:",
            f"{simstudy_command(study)}   # run again to resume",
            f"{shlex.join([*sweep_words, '--workers', '2'])}   # --dry-run prints its plan",
            command or f"teleop-drake simreport {shlex.quote(str(study.directory))}",
            "```", ""]


# --------------------------------------------------------------------------------------------- report


def write_simreport(directory: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
                    title: str | None = None, calibration: str | os.PathLike[str] = DEFAULT_CALIBRATION,
                    sweep: str | os.PathLike[str] | None = None, command: str | None = None,
                    n_boot: int = 2000, seed: int = 0) -> Path:
    """Write ``report.md`` (and the main comparison's two PNGs) into out_dir (default: the study
    directory) for the synthetic study in `directory`; returns its path. Raises ValueError when the
    directory (or the sweep's) is not a simstudy directory."""
    study = load_study(directory)
    out = Path(out_dir) if out_dir is not None else study.directory
    out.mkdir(parents=True, exist_ok=True)
    swept = None if sweep is None else load_study(sweep)
    lines = [f"# {title or f'Synthetic user study: {study.directory.resolve().name}'}", ""]
    if command:
        lines += [f"Produced by `{command}`.", ""]
    lines += [completeness(study), ""]
    early = ended_early(study)
    if early:
        lines += [early, ""]
    main, left = study.main.apply(study.rows)
    lines += ["## Main comparison", "", study.main.describe(left), ""]
    if _analysed(main):
        lines += report.analysis_lines(main, out, n_boot, seed, depth=3)
    else:
        lines += ["No main trial done yet.", ""]
    lines += ["## Controls", ""]
    if study.parameters.get("controls"):
        lines += [*negative_lines(negative_control(study.rows, study.main), 3),
                  *positive_lines(study, n_boot, seed, 3)]
    else:
        lines += ["None planned: the study ran without `--controls`.", ""]
    lines += platform_lines(study, 2)
    lines += calibration_lines(Path(calibration), out, 2)
    lines += sensitivity_lines(swept, study, 2)
    lines += method_lines(study, 2)
    lines += reproduce_lines(study, Path(calibration), swept, command, 2)
    path = out / REPORT_MD
    path.write_text("\n".join(lines))
    return path


# ------------------------------------------------------------------------------------------------- CLI


DESCRIPTION = ("The report of a synthetic study directory (teleop-drake simstudy): completeness, the main "
               "comparison beside the paper's numbers, the controls, the calibration, the sensitivity "
               "sweep, method and commands; writes report.md and two PNGs.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `teleop-drake simreport` (its subcommand and this module's `main`)."""
    parser.add_argument("dir", help="a simstudy directory (study.json, summary.csv)")
    parser.add_argument("--out", help="output directory (default: DIR)")
    parser.add_argument("--title", help="report title (default: from DIR)")
    parser.add_argument("--calibration", default=str(DEFAULT_CALIBRATION),
                        help=f"the calibration report to embed (default {DEFAULT_CALIBRATION})")
    parser.add_argument("--sweep", default=None, metavar="DIR",
                        help=f"the sensitivity sweep's directory ({SWEEP_SCRIPT}; default: none)")
    parser.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples (default 2000)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")


def command_line(args) -> str:
    """The `teleop-drake simreport` command of this report: DIR and every option not at its default."""
    words = ["teleop-drake", "simreport", args.dir]
    for option, value, default in (("--out", args.out, None), ("--title", args.title, None),
                                   ("--calibration", args.calibration, str(DEFAULT_CALIBRATION)),
                                   ("--sweep", args.sweep, None), ("--n-boot", args.n_boot, 2000),
                                   ("--seed", args.seed, 0)):
        if value != default:
            words += [option, str(value)]
    return shlex.join(words)


def run(args) -> int:
    """Write the report; print where. Raises UsageError (one line, naming the fix) for a directory
    that is not a simstudy's."""
    if args.n_boot < 1:
        raise UsageError("--n-boot must be at least 1")
    try:
        path = write_simreport(args.dir, args.out, args.title, args.calibration, args.sweep,
                               command_line(args), args.n_boot, args.seed)
    except ValueError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {path}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m teleop_drake.study.analysis.simreport`, as `teleop-drake simreport`."""
    return run_script("teleop-drake simreport", DESCRIPTION, add_arguments, run, argv)


if __name__ == "__main__":
    sys.exit(main())
