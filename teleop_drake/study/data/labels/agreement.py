"""Agreement between label streams: the automatic labels against coders, and coders between them.

Per code: two streams' labels of that code are matched one to one, each pair at most `tolerance`
seconds apart, by an optimal assignment (scipy's linear_sum_assignment: the most pairs, then the
least total time between them). With one stream taken as the reference (a coder; the first of two
coders), precision = matched / the other stream's labels, recall = matched / the reference's, and
F1 their harmonic mean; counts are summed over the trials before dividing.

Cohen's kappa per code family, for event streams: each trial's time, from 0 to its last row, is cut
into bins of the tolerance's width; a rater's category for a bin is the set of the family's codes
it labelled in it ("none" for no label; a set, so two labels of one code in a bin are one). The
other stream's matched labels are first moved onto their partner's time, so that a pair within the
tolerance agrees whichever bin edges lie between them. Kappa (statsmodels' cohens_kappa) is taken
over the contingency table of the two raters' categories over every bin of every trial; it is
undefined (None) when both only ever give one category.

Disagreements are the labels left unmatched, paired for reading within each family: a reference
label and another of a different code within the tolerance are one relabelling, two of the same
code one movement (however far apart), by an assignment as above (a relabelling costs the
tolerance more than the time between); the rest are in one stream only.
"""

from __future__ import annotations

import math
import os
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path

import numpy as np

from teleop_drake.study.data.labels.codes import (
    FAMILIES,
    FAMILY_OF,
    OTHER,
    Label,
    automatic_labels,
    code_key,
    family_of,
    log_duration,
)
from teleop_drake.study.data.labels.files import LabelsError, coder_path, read_coder_file
from teleop_drake.study.data.trial_log import read_trial_log

AUTO = "auto"
DEFAULT_TOLERANCE = 1.0  # s


@dataclass
class Trial:
    """One trial's label streams by rater ("auto" and each coder)."""

    name: str
    duration: float
    streams: dict[str, list[Label]]


@dataclass
class Disagreement:
    trial: str
    kind: str  # "relabelled", "moved", "missed" (only in the reference), "extra" (only in the other)
    reference: Label | None
    other: Label | None


@dataclass
class CodeScore:
    reference: int = 0
    other: int = 0
    matched: int = 0

    @property
    def precision(self) -> float | None:
        return self.matched / self.other if self.other else None

    @property
    def recall(self) -> float | None:
        return self.matched / self.reference if self.reference else None

    @property
    def f1(self) -> float | None:
        total = self.reference + self.other
        return 2 * self.matched / total if total else None


@dataclass
class Comparison:
    """`other` scored against `reference` over some trials."""

    reference: str
    other: str
    tolerance: float
    trials: int
    codes: dict[str, CodeScore] = field(default_factory=dict)
    kappa: dict[str, tuple[float | None, int]] = field(default_factory=dict)  # family -> (kappa, bins)
    disagreements: list[Disagreement] = field(default_factory=list)


def _assign(cost: np.ndarray, allowed: np.ndarray) -> list[tuple[int, int]]:
    """Pairs (i, j) among the `allowed` ones, each i and j at most once: the most pairs, then the
    least total `cost`."""
    from scipy.optimize import linear_sum_assignment

    if not allowed.any():
        return []
    # Forbidden pairs cost more than all allowed ones together: fewer pairs never come cheaper.
    rows, cols = linear_sum_assignment(np.where(allowed, cost, 1.0 + cost[allowed].sum()))
    return [(int(i), int(j)) for i, j in zip(rows, cols) if allowed[i, j]]


def match(times_a, times_b, tolerance: float) -> list[tuple[int, int]]:
    """Pairs (i, j) matching times_a[i] to times_b[j] one to one, each within `tolerance`: the most
    pairs, then the least total time between them."""
    gap = np.abs(np.subtract.outer(np.asarray(times_a, float), np.asarray(times_b, float)))
    # The slack: labels typed exactly the tolerance apart (3.25 s, 4.25 s) may differ by a hair more.
    return _assign(gap, gap <= tolerance + 1e-9) if gap.size else []


def _by_code(labels: list[Label]) -> dict[str, list[int]]:
    indices = defaultdict(list)
    for k, label in enumerate(labels):
        indices[label["code"]].append(k)
    return indices


def _matches(reference: list[Label], other: list[Label], tolerance: float) -> list[tuple[int, int]]:
    """Index pairs (into reference, other) of the labels matched code by code."""
    ref, oth = _by_code(reference), _by_code(other)
    pairs = []
    for code in ref.keys() & oth.keys():
        i, j = ref[code], oth[code]
        pairs += [(i[a], j[b]) for a, b in match([reference[k]["t"] for k in i],
                                                 [other[k]["t"] for k in j], tolerance)]
    return pairs


def _disagreements(trial: str, reference: list[Label], other: list[Label],
                   tolerance: float) -> list[Disagreement]:
    """The unmatched labels of `reference` and `other`, paired as the module docstring says: within
    a family, two codes within the tolerance (relabelled) or one code at any distance (moved), the
    most pairs, then the least total time apart, a relabelling counting the tolerance more."""
    found = []
    for family in {family_of(e["code"]) for e in reference + other}:
        i = [k for k, e in enumerate(reference) if family_of(e["code"]) == family]
        j = [k for k, e in enumerate(other) if family_of(e["code"]) == family]
        if i and j:
            gap = np.abs(np.subtract.outer([reference[k]["t"] for k in i], [other[k]["t"] for k in j]))
            relabel = np.not_equal.outer([reference[k]["code"] for k in i], [other[k]["code"] for k in j])
            pairs = _assign(gap + tolerance * relabel, ~relabel | (gap <= tolerance + 1e-9))
        else:
            pairs = []
        found += [Disagreement(trial, "relabelled" if relabel[a, b] else "moved", reference[i[a]],
                               other[j[b]]) for a, b in pairs]
        found += [Disagreement(trial, "missed", reference[i[a]], None)
                  for a in sorted(set(range(len(i))) - {a for a, _ in pairs})]
        found += [Disagreement(trial, "extra", None, other[j[b]])
                  for b in sorted(set(range(len(j))) - {b for _, b in pairs})]
    return sorted(found, key=lambda d: min(e["t"] for e in (d.reference, d.other) if e is not None))


def _bin_categories(labels: list[Label], family: str, n_bins: int, width: float) -> list[str]:
    bins: list[set[str]] = [set() for _ in range(n_bins)]
    for label in labels:
        if family_of(label["code"]) == family:
            bins[min(int(label["t"] // width), n_bins - 1)].add(label["code"])
    return ["+".join(sorted(codes)) or "none" for codes in bins]


def _kappa(pairs: list[tuple[str, str]]) -> float | None:
    from statsmodels.stats.inter_rater import cohens_kappa

    categories = sorted({c for pair in pairs for c in pair})
    if len(categories) < 2:
        return None
    index = {c: k for k, c in enumerate(categories)}
    table = np.zeros((len(categories), len(categories)))
    for a, b in pairs:
        table[index[a], index[b]] += 1
    return float(cohens_kappa(table, return_results=False))


def compare(trials: list[Trial], reference: str, other: str,
            tolerance: float = DEFAULT_TOLERANCE) -> Comparison:
    """Scores stream `other` against stream `reference` over `trials` (see the module docstring)."""
    if not tolerance > 0:
        raise LabelsError(f"the tolerance must be a positive number of seconds, not {tolerance}.")
    result = Comparison(reference, other, tolerance, len(trials))
    scores: dict[str, CodeScore] = defaultdict(CodeScore)
    bins: dict[str, list[tuple[str, str]]] = defaultdict(list)
    for trial in trials:
        ref, oth = trial.streams[reference], trial.streams[other]
        pairs = _matches(ref, oth, tolerance)
        for label in ref:
            scores[label["code"]].reference += 1
        for label in oth:
            scores[label["code"]].other += 1
        for i, _ in pairs:
            scores[ref[i]["code"]].matched += 1
        matched_i, matched_j = {i for i, _ in pairs}, {j for _, j in pairs}
        result.disagreements += _disagreements(
            trial.name, [e for k, e in enumerate(ref) if k not in matched_i],
            [e for k, e in enumerate(oth) if k not in matched_j], tolerance)
        aligned = list(oth)
        for i, j in pairs:
            aligned[j] = {"t": ref[i]["t"], "code": oth[j]["code"]}
        end = max([trial.duration, *(e["t"] for e in ref + oth)])
        n_bins = int(end // tolerance) + 1
        for family in {family_of(e["code"]) for e in ref + oth}:
            bins[family] += zip(_bin_categories(ref, family, n_bins, tolerance),
                                _bin_categories(aligned, family, n_bins, tolerance))
    result.codes = {code: scores[code] for code in sorted(scores, key=code_key)}
    order = [*FAMILIES, OTHER]
    result.kappa = {family: (_kappa(bins[family]), len(bins[family]))
                    for family in sorted(bins, key=order.index)}
    return result


def _is_file(coder: str) -> bool:
    return Path(coder).suffix.lower() in (".json", ".eaf") or Path(coder).is_file()


def _coder_name(coder: str) -> str:
    return Path(coder).name if _is_file(coder) else coder


def _coder_file(log_path: Path, coder: str, several_logs: bool) -> Path:
    given = Path(coder)
    if _is_file(coder):
        if several_logs:
            raise LabelsError(f"--coder {coder} is one file, but several logs are given: name the "
                              "coder instead (--coder NAME finds LOG_STEM.coder-NAME.json or .eaf "
                              "beside each log).")
        return given
    candidates = [coder_path(log_path, coder, suffix) for suffix in (".json", ".eaf")]
    present = [path for path in candidates if path.is_file()]
    if len(present) == 2:
        raise LabelsError(f"coder {coder} has both {present[0]} and {present[1]}: keep one.")
    if not present:
        raise LabelsError(f"no file of coder {coder} for {log_path}: expected {candidates[0]} (saved "
                          f"by the replay page) or {candidates[1]} (ELAN; start one with "
                          "teleop-drake labels export).")
    return present[0]


def load_trials(log_paths: list[str | os.PathLike[str]], coders: list[str]) -> list[Trial]:
    """Each log's automatic labels and, per `coders` entry, the coder's: a coder file (with one
    log), or a coder name whose file lies beside each log (`files.coder_path`). Stream names are
    "auto" and each coder's name, or its file's name."""
    if not coders:
        raise LabelsError("no coder given: add --coder NAME (or --coder FILE with one log).")
    names = [_coder_name(coder) for coder in coders]
    if len(set(names)) < len(names) or AUTO in names:
        raise LabelsError(f"coders {names} repeat a name (or use {AUTO!r}, the automatic labels' "
                          "name): give each coder once.")
    trials = []
    for log_path in map(Path, log_paths):
        log = read_trial_log(log_path)
        auto = automatic_labels(log)
        known = set(FAMILY_OF) | {label["code"] for label in auto}
        streams = {AUTO: auto}
        for name, coder in zip(names, coders):
            streams[name] = read_coder_file(_coder_file(log_path, coder, len(log_paths) > 1), known)
        trials.append(Trial(log_path.name, log_duration(log), streams))
    return trials


def agreement(log_paths: list[str | os.PathLike[str]], coders: list[str],
              tolerance: float = DEFAULT_TOLERANCE) -> list[Comparison]:
    """The automatic labels against each coder, then each pair of coders (the first named as the
    reference), over the logs `log_paths`."""
    trials = load_trials(log_paths, coders)
    names = [_coder_name(coder) for coder in coders]
    return ([compare(trials, name, AUTO, tolerance) for name in names]
            + [compare(trials, a, b, tolerance) for a, b in combinations(names, 2)])


def _fmt(value: float | None) -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.3f}"


def _table(rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    return ["  ".join(cell.ljust(w) if k == 0 else cell.rjust(w)
                      for k, (cell, w) in enumerate(zip(row, widths))) for row in rows]


def _at(label: Label) -> str:
    return f"{label['t']:.2f} s"


def _describe(d: Disagreement, c: Comparison) -> str:
    ref, oth = d.reference, d.other
    if d.kind == "relabelled":
        text = f"{ref['code']} at {_at(ref)} ({c.reference}) is {oth['code']} at {_at(oth)} ({c.other})"
    elif d.kind == "moved":
        text = (f"{ref['code']} at {_at(ref)} ({c.reference}) is at {_at(oth)} ({c.other}), "
                f"{abs(oth['t'] - ref['t']):.2f} s apart")
    elif d.kind == "missed":
        text = f"{ref['code']} at {_at(ref)} only in {c.reference}"
    else:
        text = f"{oth['code']} at {_at(oth)} only in {c.other}"
    return f"  {d.trial}  {text}  [{d.kind}]"


def format_comparison(c: Comparison) -> str:
    lines = [f"{c.other} against {c.reference} (the reference): {c.trials} trial(s), "
             f"tolerance {c.tolerance:g} s"]
    rows = [("code", c.reference, c.other, "matched", "precision", "recall", "F1")]
    rows += [(code, str(s.reference), str(s.other), str(s.matched), _fmt(s.precision), _fmt(s.recall),
              _fmt(s.f1)) for code, s in c.codes.items()]
    lines += _table(rows) if c.codes else ["(no labels in either)"]
    lines.append("")
    lines += _table([("family", "kappa", "bins"),
                     *((family, _fmt(k), str(n)) for family, (k, n) in c.kappa.items())])
    counts = Counter(d.kind for d in c.disagreements)
    lines.append(f"\n{len(c.disagreements)} disagreement(s)"
                 + (": " + ", ".join(f"{n} {kind}" for kind, n in sorted(counts.items())) if counts else ""))
    lines += [_describe(d, c) for d in c.disagreements]
    return "\n".join(lines)


def format_agreement(comparisons: list[Comparison]) -> str:
    return "\n\n".join(format_comparison(c) for c in comparisons)
