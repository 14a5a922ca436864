"""Countdown: the time left in a trial, shown to the participant once a simulated second."""

from __future__ import annotations

from pydrake.systems.framework import EventStatus, LeafSystem

from teleop_drake.study.runtime.events import TaskSpec


def task_text(task: TaskSpec) -> str:
    towers = " and ".join(f"a {c}" for c in task.colors)
    return f"build {towers} tower of {task.height} blocks" + (" each" if len(task.colors) > 1 else "")


def countdown_text(seconds_left: float, task: TaskSpec, done: bool = False) -> str:
    if done:
        return "Done: the task is complete."
    s = max(0, int(round(seconds_left)))
    return f"{s // 60}:{s % 60:02d} left: {task_text(task)}"


class Countdown(LeafSystem):
    """Shows the simulated time left, and the task, once a second.

    In Meshcat the text is the label of a button in the controls panel (Meshcat has no text
    overlay; a label is the one place text shows), replaced each second; `on_status(text)`, when
    given, gets the same text (for the two-view page's status line). `done()` says whether the
    task is complete. No ports: a periodic publish with side effects, like a visualizer.
    """

    def __init__(self, time_limit: float, task: TaskSpec, meshcat=None, on_status=None,
                 done=lambda: False):
        super().__init__()
        self._limit, self._task = time_limit, task
        self._meshcat, self._on_status, self._done = meshcat, on_status, done
        self._label: str | None = None
        self.DeclarePeriodicPublishEvent(1.0, 0.0, self._show)

    def _show(self, context) -> EventStatus:
        text = countdown_text(self._limit - context.get_time(), self._task, self._done())
        if self._meshcat is not None and text != self._label:
            if self._label is not None:
                self._meshcat.DeleteButton(self._label)
            self._meshcat.AddButton(text)
            self._label = text
        if self._on_status is not None:
            self._on_status(text)
        return EventStatus.Succeeded()
