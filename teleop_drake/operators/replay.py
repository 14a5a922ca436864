"""Recording operator input to a JSON Lines file, and playing it back as an operator source.

The file's first line is a header {"format": "teleop_drake.operator_log", "version": 1, ...}; each
further line is one sample {"t": seconds, "twist": [6], "buttons": [4]}, with "input_lost": 1 where
the source had lost its device (its twist is then zero). Lines are flushed as they are written, so
a crash loses at most the last sample period.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pydrake.systems.framework import LeafSystem

from teleop_drake.messages import NUM_BUTTONS
from teleop_drake.operators.base import OperatorSource

FORMAT = "teleop_drake.operator_log"


class OperatorLogError(ValueError):
    pass


def load_operator_log(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns (times, twists, buttons) arrays from an operator log file."""
    path = Path(path)
    if not path.is_file():
        raise OperatorLogError(f"Operator log '{path}' does not exist.")
    lines = path.read_text().splitlines()
    try:
        header = json.loads(lines[0]) if lines else {}
    except json.JSONDecodeError:
        header = {}
    if header.get("format") != FORMAT:
        raise OperatorLogError(
            f"'{path}' is not an operator log (its first line must be a {FORMAT} header); "
            "record one with `teleop-drake run --record FILE`."
        )
    times, twists, buttons = [], [], []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            sample = json.loads(line)
            times.append(float(sample["t"]))
            twists.append(np.asarray(sample["twist"], dtype=float).reshape(6))
            buttons.append(np.asarray(sample["buttons"], dtype=float).reshape(NUM_BUTTONS))
        except (json.JSONDecodeError, KeyError, ValueError, TypeError) as e:
            if number == len(lines):  # a torn last line from a crash: keep what came before
                break
            raise OperatorLogError(f"{path}:{number}: bad sample ({e}).") from None
    if not times:
        raise OperatorLogError(f"Operator log '{path}' has no samples.")
    return np.array(times), np.array(twists), np.array(buttons)


class ReplaySource(OperatorSource):
    """Plays back an operator log (zero-order hold; zeros after the last sample). Each logged line
    is a fresh sample: once the file ends (or between lines further apart than the silence
    timeout) the input is lost, as a device's would be.

    Output ports: ``twist`` (6), ``buttons`` (4), ``input_lost`` (1) — the operator contract.
    State: the base's (the latest sample and its time); the log itself is read once, in the
        constructor.
    """

    def __init__(self, path, period: float = 0.01):
        super().__init__(period, dead_band=0.0)  # the log holds already-cleaned samples
        self._times, self._twists, self._buttons_log = load_operator_log(path)

    @property
    def duration(self) -> float:
        return float(self._times[-1])

    def read(self, context, state):
        t = context.get_time()
        i = int(np.searchsorted(self._times, t + 1e-9, side="right")) - 1
        if i < 0:
            return np.zeros(6), np.zeros(NUM_BUTTONS), np.inf  # before the first line
        age = t - self._times[i]
        if t > self._times[-1] + 1e-9:
            return np.zeros(6), np.zeros(NUM_BUTTONS), age
        return self._twists[i], self._buttons_log[i], age


class OperatorRecorder(LeafSystem):
    """Writes the operator contract to an operator log every `period` (a publish event).

    Input ports: ``twist`` (6), ``buttons`` (4); ``input_lost`` (1), optional: when connected,
        the samples taken while it is 1 say so.
    State: none; the file is its side effect, written in the publish event only.
    """

    def __init__(self, path, period: float = 0.01, metadata: dict | None = None):
        super().__init__()
        self.DeclareVectorInputPort("twist", 6)
        self.DeclareVectorInputPort("buttons", NUM_BUTTONS)
        self.DeclareVectorInputPort("input_lost", 1)
        self._file = open(path, "w", buffering=1)  # line buffered: each sample hits the OS
        header = {"format": FORMAT, "version": 1, "period": period, **(metadata or {})}
        self._file.write(json.dumps(header) + "\n")
        self.DeclarePeriodicPublishEvent(period, 0.0, self._write)

    def _write(self, context):
        sample = {
            "t": round(context.get_time(), 6),
            "twist": [round(v, 6) for v in self.get_input_port(0).Eval(context)],
            "buttons": [int(v) for v in self.get_input_port(1).Eval(context)],
        }
        lost = self.GetInputPort("input_lost")
        if lost.HasValue(context) and lost.Eval(context)[0] > 0.5:
            sample["input_lost"] = 1
        self._file.write(json.dumps(sample) + "\n")

    def close(self):
        self._file.close()
