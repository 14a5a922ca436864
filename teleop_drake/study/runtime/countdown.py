"""Countdown: the time left in a trial, shown to the participant once a simulated second."""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from teleop_drake.study.runtime.events import TaskSpec
from teleop_drake.study.runtime.recorder import TrialStatus


def task_text(task: TaskSpec) -> str:
    towers = " and ".join(f"a {c}" for c in task.colors)
    return f"build {towers} tower of {task.height} blocks" + (" each" if len(task.colors) > 1 else "")


def countdown_text(seconds_left: float, task: TaskSpec, done: bool = False) -> str:
    if done:
        return "Done: the task is complete."
    s = max(0, int(round(seconds_left)))
    return f"{s // 60}:{s % 60:02d} left: {task_text(task)}"


@dataclass(frozen=True)
class CountdownLabel:
    """One tick of the countdown: the label shown after it, and what changed in Meshcat."""

    shown: str | None = None  # None before the first tick
    replaced: str | None = None  # the label taken down (None: there was none, or it is unchanged)
    new: bool = False  # `shown` went up this tick


class Countdown(LeafSystem):
    """Shows the simulated time left, and the task, once a second.

    In Meshcat the text is the label of a button in the controls panel (Meshcat has no text
    overlay; a label is the one place text shows), replaced each second; `on_status(text)`, when
    given, gets the same text (for the two-view page's status line).

    Input port:
        trial_status (AbstractValue[TrialStatus]): from the TrialRecorder; on success the text
            says the task is done. Unconnected: never done.
    State (abstract): the last tick's CountdownLabel, replaced by a periodic unrestricted update.
    Cache: "tick", the next CountdownLabel from the state, the time and the input.
    Drawing (the Meshcat button, `on_status`) is a side effect of a periodic publish. Drake handles
    the publish at t before the update at t, both on the same context, so the publish draws the
    tick the update at t then stores.
    """

    def __init__(self, time_limit: float, task: TaskSpec, meshcat=None, on_status=None):
        super().__init__()
        self._limit, self._task = time_limit, task
        self._meshcat, self._on_status = meshcat, on_status
        self.DeclareAbstractInputPort("trial_status", AbstractValue.Make(TrialStatus()))
        self._label = self.DeclareAbstractState(AbstractValue.Make(CountdownLabel()))
        self._tick = self.DeclareCacheEntry(
            "tick", ValueProducer(allocate=AbstractValue.Make(CountdownLabel()).Clone,
                                  calc=self._calc_tick))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0, 0.0, self._commit)
        self.DeclarePeriodicPublishEvent(1.0, 0.0, self._draw)

    def _calc_tick(self, context, value) -> None:
        status = self.GetInputPort("trial_status")
        done = status.HasValue(context) and status.Eval(context).success
        text = countdown_text(self._limit - context.get_time(), self._task, done)
        shown = context.get_abstract_state(self._label).get_value().shown
        value.set_value(CountdownLabel(text, shown if text != shown else None, text != shown))

    def _commit(self, context, state) -> None:
        state.get_mutable_abstract_state(self._label).set_value(self._tick.Eval(context))

    def _draw(self, context) -> EventStatus:
        tick = self._tick.Eval(context)
        if self._meshcat is not None and tick.new:
            if tick.replaced is not None:
                self._meshcat.DeleteButton(tick.replaced)
            self._meshcat.AddButton(tick.shown)
        if self._on_status is not None:
            self._on_status(tick.shown)
        return EventStatus.Succeeded()
