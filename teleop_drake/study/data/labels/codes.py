"""Labels: a trial's events as (time, code) pairs, grouped into the code families that are ELAN's
tiers and the unit of Cohen's kappa.

A label is ``{"t": seconds since the trial start, "code": ...}``. The automatic labels are a trial
log's events, except that a drop flagged ``"erbut": true`` (the detector's way of saying the paper's
erbut, an unintended opening) is two labels at its time, ``drop`` and ``erbut``, so that a coder
codes erbut like any other code.
"""

from __future__ import annotations

from typing import Any

from teleop_drake.study.data.trial_log import TrialLog

# The paper's codes (its Appendix B) and this system's own, by what they are about.
FAMILIES: dict[str, tuple[str, ...]] = {
    "pick": ("pickt", "picko", "erair", "erpop", "ercon"),
    "place": ("release", "drop", "erbut", "place", "erpmi", "erfal", "unresolved"),
    "tower": ("tower", "erkno", "blue1", "blue2", "blue3", "pink1", "pink2", "pink3", "success",
              "timeout"),
    "assist": ("assist_on", "assist_off", "suggestion", "snap"),
}
OTHER = "other"  # the family of a code outside FAMILIES (a newer detector's), so none is dropped
FAMILY_OF = {code: family for family, codes in FAMILIES.items() for code in codes}
CODE_ORDER = {code: i for i, code in enumerate(FAMILY_OF)}

Label = dict[str, Any]


def family_of(code: str) -> str:
    return FAMILY_OF.get(code, OTHER)


def label_codes(event: dict[str, Any]) -> list[str]:
    """The codes an event stands for: its code, and erbut too for a drop flagged erbut."""
    if event["code"] == "drop" and event.get("erbut"):
        return ["drop", "erbut"]
    return [event["code"]]


def code_key(code: str) -> tuple[int, str]:
    """Sorts codes in FAMILIES order, codes outside it last, by name."""
    return CODE_ORDER.get(code, len(CODE_ORDER)), code


def sort_labels(labels: list[Label]) -> list[Label]:
    """By time, then code (`code_key`)."""
    return sorted(labels, key=lambda e: (e["t"], *code_key(e["code"])))


def automatic_labels(log: TrialLog) -> list[Label]:
    """The log's events as labels (see the module docstring), sorted."""
    return sort_labels([{"t": float(event["t"]), "code": code}
                        for event in log.events for code in label_codes(event)])


def log_duration(log: TrialLog) -> float:
    """The t of the log's last row (0 for a log without rows)."""
    times = log.column("t") if "t" in log.table.column_names else []
    return float(times[-1]) if len(times) else 0.0
