"""Coder files: a coder's labels of one trial, beside its log, as the replay page's JSON or as an
ELAN file.

The replay page's file, ``LOG_STEM.coder-NAME.json``::

    {"format": "teleop_drake coder labels 1", "log": "p7_1-trial_exp_c1.arrows", "coder": "NAME",
     "labels": [{"t": 12.35, "code": "pickt"}, ...]}

An ELAN file (``.eaf``, written and read with pympi-ling) has one time-aligned tier per code
family (pick, place, tower, assist; "other" for codes outside them). Each label is an
annotation starting at its time, in ELAN's milliseconds, whose value is its code; labels of one
tier at the same millisecond share one annotation, their codes separated by spaces ("drop erbut").
An annotation lasts ANNOTATION_MS, or up to the next one on its tier: ELAN's tiers hold no
overlapping annotations. Reading takes every independent tier, whatever its name (a dependent
tier, a coder's notes, is skipped), and a label's time is its annotation's start; its family comes
from its code, never from the tier it is on.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

from teleop_drake.study.data.labels.codes import FAMILIES, OTHER, Label, family_of, sort_labels

FORMAT = "teleop_drake coder labels 1"
ANNOTATION_MS = 100
_NAME = re.compile(r"[A-Za-z0-9_-]+")


class LabelsError(ValueError):
    """A coder file or coder name that cannot be used; the message names the problem and the fix."""


def check_coder_name(name: str) -> str:
    if name == "":
        raise LabelsError("no coder name: give yours (letters, digits, '-' and '_'), e.g. 'anna'.")
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise LabelsError(f"coder name {name!r} is not usable in a file name: use letters, digits, "
                          "'-' and '_' only (e.g. 'anna' or 'coder_2').")
    return name


def coder_path(log_path: str | os.PathLike[str], coder: str, suffix: str = ".json") -> Path:
    """Where coder `coder`'s file of `log_path` lies: beside it, ``LOG_STEM.coder-NAME.json``."""
    log_path = Path(log_path)
    return log_path.with_name(f"{log_path.stem}.coder-{check_coder_name(coder)}{suffix}")


def write_coder_json(path: str | os.PathLike[str], log_path: str | os.PathLike[str], coder: str,
                     labels: list[Label]) -> Path:
    """Writes the replay page's coder file (labels sorted, times and codes only)."""
    document = {"format": FORMAT, "log": Path(log_path).name, "coder": check_coder_name(coder),
                "labels": [{"t": float(label["t"]), "code": label["code"]} for label in sort_labels(labels)]}
    path = Path(path)
    path.write_text(json.dumps(document, indent=1) + "\n")
    return path


def write_eaf(path: str | os.PathLike[str], labels: list[Label], log_name: str = "") -> Path:
    """Writes `labels` as an ELAN file (see the module docstring); `log_name` goes into its
    properties, so the file says which trial it codes."""
    import pympi

    eaf = pympi.Elan.Eaf(author="teleop_drake")
    eaf.remove_tier("default")
    if log_name:
        eaf.add_property("teleop_drake_log", log_name)
    by_tier: dict[str, dict[int, list[str]]] = defaultdict(lambda: defaultdict(list))
    for label in sort_labels(labels):
        by_tier[family_of(label["code"])][round(label["t"] * 1000)].append(label["code"])
    for tier in [*FAMILIES, *([OTHER] if OTHER in by_tier else [])]:
        eaf.add_tier(tier)  # every family's tier, even empty, so a coder finds where to add
        starts = sorted(by_tier.get(tier, {}))
        for start, after in zip(starts, [*starts[1:], None]):
            end = start + ANNOTATION_MS if after is None else min(start + ANNOTATION_MS, after)
            eaf.add_annotation(tier, start, end, " ".join(by_tier[tier][start]))
    path = Path(path)
    eaf.to_file(str(path))
    return path


def _check_label(source: Any, where: str, t: Any, code: Any, known: set[str] | None) -> Label:
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t < 0:
        raise LabelsError(f"{source}: {where} has time {t!r}: give seconds since the trial start, "
                          "a number >= 0.")
    if not isinstance(code, str) or not code:
        raise LabelsError(f"{source}: {where} has no code: give one of the event codes.")
    if known is not None and code not in known:
        raise LabelsError(f"{source}: {where} has the unknown code {code!r} (a typo?): use one of "
                          f"{', '.join(sorted(known))}.")
    return {"t": float(t), "code": code}


def checked_labels(items: Any, source: Any, known: set[str] | None = None) -> list[Label]:
    """`items` (decoded JSON) as labels: a list of {"t": seconds >= 0, "code": a code in `known`};
    LabelsError naming `source` and the first bad item otherwise."""
    if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
        raise LabelsError(f"{source}: 'labels' must be a list of {{\"t\", \"code\"}} objects.")
    return [_check_label(source, f"label {i}", item.get("t"), item.get("code"), known)
            for i, item in enumerate(items)]


def _read_json(path: Path, known: set[str] | None) -> list[Label]:
    try:
        document = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise LabelsError(f"{path} is not JSON ({e}): save it again from the replay page.") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise LabelsError(f"{path} is not a coder file ('format' is not {FORMAT!r}): give a file "
                          "the replay page saved, or an ELAN .eaf.")
    return checked_labels(document.get("labels"), path, known)


def _read_eaf(path: Path, known: set[str] | None) -> list[Label]:
    import pympi

    try:
        eaf = pympi.Elan.Eaf(str(path), suppress_version_warning=True)
    except Exception as e:  # pympi raises what its XML parser raises
        raise LabelsError(f"{path} is not a readable ELAN file ({e}): save it again from ELAN.") from None
    labels = []
    for tier in eaf.get_tier_names():
        if eaf.get_parameters_for_tier(tier).get("PARENT_REF"):
            continue  # a dependent tier holds a coder's notes on annotations, not labels
        for annotation in eaf.get_annotation_data_for_tier(tier):
            start, value = annotation[0], annotation[2]
            where = f"the annotation at {start / 1000:.3f} s on tier {tier!r}"
            codes = value.replace(",", " ").split()
            if not codes:
                raise LabelsError(f"{path}: {where} is empty: type its code, or delete it.")
            labels += [_check_label(path, where, start / 1000, code, known) for code in codes]
    return labels


def read_coder_file(path: str | os.PathLike[str], known: set[str] | None = None) -> list[Label]:
    """A coder's labels, sorted, from the replay page's ``.json`` or an ELAN ``.eaf``; with `known`,
    a code outside it is an error (a typo would otherwise count as a disagreement)."""
    path = Path(path)
    if not path.is_file():
        raise LabelsError(f"coder file {path} does not exist.")
    if path.suffix.lower() == ".eaf":
        return sort_labels(_read_eaf(path, known))
    if path.suffix.lower() == ".json":
        return sort_labels(_read_json(path, known))
    raise LabelsError(f"{path}: a coder file is the replay page's .json or an ELAN .eaf.")
