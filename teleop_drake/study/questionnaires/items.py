"""The study's questionnaires (paper, Appendix C, "Survey Questions and Codes") and a crash-safe
store for the answers.

Item wording and codes are copied from the paper's table. Scales follow the paper: "Rating
questions were represented using 7-point scales", so the NASA-TLX items Q1-Q6 are asked on 1..7
(not the 0-100 / 21-tick original), as are the agreement items Q7-Q10. Q4 ("How successful...")
is anchored 1 = "Failure" .. 7 = "Perfect", i.e. high = good, unlike the other TLX items; the
analysis (`study.analysis.survey.tlx_workload`) reverses it as ``8 - value`` (scale min + max - value).

Stages:

- ``after_condition``: after each condition, the TLX page (Q1-Q6); after an assisted condition
  (imp, exp) the agreement page (Q7-Q10); then the open questions (Q11-Q12, optional: the paper
  does not say they were required).
- ``end_of_session``: the forced choices EQ0-EQ4 among "System A/B/C" and the open EQ5.

Condition names (con/imp/exp) stay on the server side: a `Page` carries its condition for the
store, but only `Page.public()` (system name, title, items) goes to the browser.

Answers are stored by `AnswerStore` as rows of an Arrow IPC stream file (an
`arrow_log.ArrowAppendLog`, as trial logs are), one record batch per save/submit, flushed to the
OS at once so that a crash loses nothing. Reopening the same file appends to it (a restarted
server resumes). `load_answers` reads it back: the latest value per (stage, condition, code) and
the pages submitted.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from teleop_drake.study.data.arrow_log import ArrowAppendLog, encode_metadata
from teleop_drake.study.data.trial_log import read_trial_log
from teleop_drake.study.runtime.session import SYSTEM_NAMES

AFTER_CONDITION = "after_condition"
END_OF_SESSION = "end_of_session"
STAGES = (AFTER_CONDITION, END_OF_SESSION)
ASSISTED_CONDITIONS = ("imp", "exp")

# Scale kinds.
TLX = "tlx"            # 1..7 (the paper's 7-point rating scales)
LIKERT7 = "likert7"    # 1..7, strongly disagree .. strongly agree
OPEN = "open"          # free text
CHOICE = "choice"      # one of the three systems
SCALE_MIN, SCALE_MAX = 1, 7
MAX_TEXT = 5000        # characters in an open answer


@dataclass(frozen=True)
class Item:
    code: str
    text: str
    kind: str
    group: str
    required: bool = True
    anchors: tuple[str, str] = ("", "")  # labels of the scale's low and high ends


_LOW_HIGH = ("Very low", "Very high")
_AGREE = ("Strongly disagree", "Strongly agree")

# Paper, Appendix C, Table "Survey Questions and Codes" (wording verbatim).
ITEMS: tuple[Item, ...] = (
    Item("Q1", "How mentally demanding was the task?", TLX, "NASA TLX", anchors=_LOW_HIGH),
    Item("Q2", "How physically demanding was the task?", TLX, "NASA TLX", anchors=_LOW_HIGH),
    Item("Q3", "How hurried or rushed was the pace of the task?", TLX, "NASA TLX", anchors=_LOW_HIGH),
    Item("Q4", "How successful were you in accomplishing what you were asked to do?", TLX, "NASA TLX",
         anchors=("Failure", "Perfect")),
    Item("Q5", "How hard did you have to work to accomplish your level of performance?", TLX,
         "NASA TLX", anchors=_LOW_HIGH),
    Item("Q6", "How insecure, discouraged, irritated, stressed, and annoyed were you?", TLX,
         "NASA TLX", anchors=_LOW_HIGH),
    Item("Q7", "\u201cThe suggestions made it easy to accomplish the task.\u201d", LIKERT7, "Agreement",
         anchors=_AGREE),
    Item("Q8", "\u201cThe suggestions made it easy to accomplish the task in the way that I wanted.\u201d",
         LIKERT7, "Agreement", anchors=_AGREE),
    Item("Q9", "\u201cI understood why the suggestions behaved the way they did.\u201d", LIKERT7,
         "Agreement", anchors=_AGREE),
    Item("Q10", "\u201cI was in control of the suggestions.\u201d", LIKERT7, "Agreement", anchors=_AGREE),
    Item("Q11", "Briefly describe the strategy you used for completing the task.", OPEN, "Open-ended",
         required=False),
    Item("Q12", "What were your biggest frustrations with this system?", OPEN, "Open-ended",
         required=False),
    Item("EQ0", "Which system was most effective for the task?", CHOICE, "Concluding Questions"),
    Item("EQ1", "Which system felt easiest to use?", CHOICE, "Concluding Questions"),
    Item("EQ2", "Which system's suggestions made it easiest to do the task the way you wanted to?",
         CHOICE, "Concluding Questions"),
    Item("EQ3", "With which system did you best understand why the suggestions behaved the way they did?",
         CHOICE, "Concluding Questions"),
    Item("EQ4", "With which system did you feel most in control of the suggestions?", CHOICE,
         "Concluding Questions"),
    Item("EQ5", "What were the major reasons for your choices?", OPEN, "Concluding Questions",
         required=False),
)
ITEMS_BY_CODE = {item.code: item for item in ITEMS}
TLX_CODES = ("Q1", "Q2", "Q3", "Q4", "Q5", "Q6")
AGREEMENT_CODES = ("Q7", "Q8", "Q9", "Q10")
OPEN_CODES = ("Q11", "Q12")
PREFERENCE_CODES = ("EQ0", "EQ1", "EQ2", "EQ3", "EQ4")
END_CODES = (*PREFERENCE_CODES, "EQ5")


@dataclass(frozen=True)
class Page:
    """One page of questions. `condition` is for the store only ("" at the end of the session)."""

    stage: str
    name: str                  # "tlx", "agreement", "open", "preferences"
    title: str
    items: tuple[Item, ...]
    system: str = ""           # "System A/B/C" after a condition, "" at the end
    condition: str = ""
    options: tuple[str, ...] = SYSTEM_NAMES  # the choices of CHOICE items

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.stage, self.condition, self.name)

    def public(self) -> dict:
        """What the browser may see: no condition name."""
        return {"title": self.title, "system": self.system,
                "items": [item.code for item in self.items], "options": list(self.options)}


def _items(codes) -> tuple[Item, ...]:
    return tuple(ITEMS_BY_CODE[c] for c in codes)


def questionnaire_for(stage: str, system_name: str = "", condition: str = "",
                      options: tuple[str, ...] = SYSTEM_NAMES) -> list[Page]:
    """The pages of `stage`. After a condition: TLX, then (assisted conditions, imp/exp) the
    agreement items, then the open questions; at the end of the session one page of EQ0-EQ5."""
    if stage == AFTER_CONDITION:
        if not system_name or not condition:
            raise ValueError("after_condition pages need the system name and the condition")
        pages = [Page(stage, "tlx", f"{system_name}: workload", _items(TLX_CODES), system_name, condition)]
        if condition in ASSISTED_CONDITIONS:
            pages.append(Page(stage, "agreement", f"{system_name}: the suggestions",
                              _items(AGREEMENT_CODES), system_name, condition))
        pages.append(Page(stage, "open", f"{system_name}: your comments", _items(OPEN_CODES),
                          system_name, condition))
        return pages
    if stage == END_OF_SESSION:
        return [Page(stage, "preferences", "Comparing the three systems", _items(END_CODES),
                     options=tuple(options))]
    raise ValueError(f"unknown stage {stage!r}; expected one of {STAGES}")


def session_pages(system_names: dict[str, str], order: tuple[str, ...] | None = None) -> list[Page]:
    """Every page of a session: after each condition (in `order`, default the order of
    `system_names`, e.g. `SessionPlan.system_names`), then the end of the session."""
    order = tuple(order or system_names)
    pages = []
    for condition in order:
        pages += questionnaire_for(AFTER_CONDITION, system_names[condition], condition)
    options = tuple(sorted(system_names[c] for c in order))
    return pages + questionnaire_for(END_OF_SESSION, options=options)


def _is_blank(value: Any) -> bool:
    return value is None or (isinstance(value, str) and not value.strip())


def validate(page_items, answers: dict[str, Any], options: tuple[str, ...] = SYSTEM_NAMES) -> list[str]:
    """Errors of `answers` (code -> value) for `page_items` (Items or a Page); [] if none. A
    missing required answer gives "Q3: please answer this question"."""
    if isinstance(page_items, Page):
        options, page_items = page_items.options, page_items.items
    errors = []
    codes = {item.code for item in page_items}
    for code in sorted(set(answers) - codes):
        errors.append(f"{code}: not a question of this page")
    for item in page_items:
        value = answers.get(item.code)
        if _is_blank(value):
            if item.required:
                errors.append(f"{item.code}: please answer this question")
            continue
        if item.kind in (TLX, LIKERT7):
            try:
                number = int(str(value).strip())
            except ValueError:
                errors.append(f"{item.code}: {value!r} is not a whole number")
                continue
            if str(number) != str(value).strip() or not SCALE_MIN <= number <= SCALE_MAX:
                errors.append(f"{item.code}: {value!r} is not on the scale {SCALE_MIN}..{SCALE_MAX}")
        elif item.kind == CHOICE:
            if value not in options:
                errors.append(f"{item.code}: {value!r} is not one of {', '.join(options)}")
        elif item.kind == OPEN:
            if not isinstance(value, str):
                errors.append(f"{item.code}: the answer must be text")
            elif len(value) > MAX_TEXT:
                errors.append(f"{item.code}: the answer is longer than {MAX_TEXT} characters")
    return errors


def missing_codes(errors: list[str]) -> list[str]:
    return [e.split(":", 1)[0] for e in errors if e.endswith("please answer this question")]


# -- storage ----------------------------------------------------------------------------------

SCHEMA_FIELDS = [
    ("participant", pa.string()), ("condition", pa.string()), ("system", pa.string()),
    ("stage", pa.string()), ("page", pa.string()), ("code", pa.string()), ("value", pa.string()),
    ("timestamp", pa.float64()), ("final", pa.bool_()),
]


ANSWERS_FORMAT = "teleop_drake questionnaire answers 1"


class AnswerStore:
    """Append answer rows to an Arrow IPC stream file, one record batch per `save` call, each
    handed to the OS at once (a killed process loses nothing written). An existing store file is
    appended to (its columns must match; a message torn by a crash is cut), so a restarted server
    keeps the earlier answers.

    The file is always a single valid Arrow stream (an `arrow_log.ArrowAppendLog`: the
    end-of-stream marker is written by `close` and removed again on reopening), readable with
    `pyarrow.ipc.open_stream` or `trial_log.read_trial_log`."""

    def __init__(self, path: str | os.PathLike[str], metadata: dict[str, Any] | None = None):
        self.path = Path(path)
        # The format tag tells these files from trial logs (metrics skips them).
        self.metadata = {"format": ANSWERS_FORMAT, **dict(metadata or {})}
        self._lock = threading.Lock()
        self._latest: dict[tuple[str, str, str], tuple[str, bool]] = {}
        self._submitted: set[tuple[str, str, str]] = set()
        schema = pa.schema([pa.field(n, t) for n, t in SCHEMA_FIELDS],
                           metadata=encode_metadata(self.metadata))
        self._log = ArrowAppendLog(self.path, schema)  # closed in close()
        if self._log.existing is not None:
            # The file keeps the metadata it was created with; a restart's own entries win in memory.
            self.metadata = {**self._log.existing.metadata, **self.metadata}
            for batch in self._log.existing.batches:
                for row in batch.to_pylist():
                    self._remember(row)

    def _remember(self, row: dict) -> None:
        key = (row["stage"], row["condition"], row["code"])
        self._latest[key] = (row["value"], row["final"])
        if row["final"]:
            self._submitted.add((row["stage"], row["condition"], row["page"]))

    def save(self, participant: Any, page: Page, answers: dict[str, Any], final: bool) -> None:
        """Store `answers` for `page`: partial (final=False) or submitted (final=True, then
        every item of the page gets a row, "" for an unanswered optional one)."""
        codes = [item.code for item in page.items]
        if final:
            answers = {code: answers.get(code) for code in codes}
        now = time.time()
        rows = [{"participant": str(participant), "condition": page.condition, "system": page.system,
                 "stage": page.stage, "page": page.name, "code": code,
                 "value": "" if value is None else str(value), "timestamp": now, "final": bool(final)}
                for code, value in answers.items() if code in codes]
        if not rows:
            return
        batch = pa.RecordBatch.from_pylist(rows, schema=self._log.schema)
        with self._lock:
            self._log.append(batch)  # refused once closed
            for row in rows:
                self._remember(row)

    def values(self, page: Page) -> dict[str, str]:
        """The latest stored value of each item of `page` (items never answered left out)."""
        with self._lock:
            out = {}
            for item in page.items:
                got = self._latest.get((page.stage, page.condition, item.code))
                if got is not None and got[0] != "":
                    out[item.code] = got[0]
            return out

    def submitted(self, page: Page) -> bool:
        with self._lock:
            return page.key in self._submitted

    def close(self) -> None:
        with self._lock:
            self._log.close()

    def __enter__(self) -> AnswerStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class Answers:
    """A store read back. `values[(stage, condition, code)]` is the latest value ("" = none;
    condition "" at the end of the session); `final` says whether it was submitted;
    `submitted` holds (stage, condition, page name) of the submitted pages; `systems` maps each
    condition to the system name it was shown as."""

    participant: str
    metadata: dict
    values: dict[tuple[str, str, str], str] = field(default_factory=dict)
    final: dict[tuple[str, str, str], bool] = field(default_factory=dict)
    submitted: set[tuple[str, str, str]] = field(default_factory=set)
    systems: dict[str, str] = field(default_factory=dict)
    truncated: bool = False

    def value(self, stage: str, condition: str, code: str) -> str:
        return self.values.get((stage, condition, code), "")


def load_answers(path: str | os.PathLike[str]) -> Answers:
    log = read_trial_log(path)
    rows = log.table.to_pylist()  # in write order: later rows win
    participant = rows[0]["participant"] if rows else str(log.metadata.get("participant", ""))
    answers = Answers(participant, log.metadata, truncated=log.truncated)
    for name, system in (log.metadata.get("system_names") or {}).items():
        answers.systems[name] = system
    for row in rows:
        key = (row["stage"], row["condition"], row["code"])
        answers.values[key] = row["value"]
        answers.final[key] = row["final"]
        if row["final"]:
            answers.submitted.add((row["stage"], row["condition"], row["page"]))
        if row["condition"]:
            answers.systems[row["condition"]] = row["system"]
    return answers
