"""A participant's session: the three conditions in a counterbalanced order, each with a warm-up
(one tower, 3 min) and the trial (two towers, 7 min) on its own clutter configuration.

Counterbalancing: the condition order is row `participant mod 6` of a Williams design for three
conditions (every order of the three appears once in six participants, so each condition comes
first, second and third equally often and follows each other condition equally often). The
clutter configuration goes with the position in the session (the n-th trial uses configuration
n), so over six participants every condition meets every configuration twice. Warm-ups use
random clutter seeded from the participant and the condition, so no two warm-ups share a layout
and none is one of the three trial configurations.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from teleop_drake.study.runtime.events import STACKING, WARMUP, TaskSpec
from teleop_drake.study.runtime.trial import TrialSpec

CONDITION_ORDERS = (("con", "imp", "exp"), ("imp", "exp", "con"), ("exp", "con", "imp"),
                    ("exp", "imp", "con"), ("con", "exp", "imp"), ("imp", "con", "exp"))
SYSTEM_NAMES = ("System A", "System B", "System C")  # what the participant is told, in order


@dataclass(frozen=True)
class SessionPlan:
    participant: int
    trials: tuple[TrialSpec, ...]
    system_names: dict  # condition -> the neutral name the participant sees

    def describe(self) -> str:
        lines = [f"participant {self.participant}:"]
        for spec in self.trials:
            lines.append(f"  {spec.trial:<10} {self.system_names[spec.condition]} ({spec.condition})"
                         f"  config {spec.config}{'' if spec.seed is None else f' seed {spec.seed}'}"
                         f"  {spec.time_limit:.0f} s")
        return "\n".join(lines)


def session_plan(participant: int, warmup_time: float = 180.0, trial_time: float = 420.0,
                 warmup_task: TaskSpec = WARMUP, task: TaskSpec = STACKING) -> SessionPlan:
    if participant < 0:
        raise ValueError("the participant id must be a non-negative integer")
    order = CONDITION_ORDERS[participant % len(CONDITION_ORDERS)]
    trials = []
    for position, condition in enumerate(order):
        base = TrialSpec(condition, participant=str(participant))
        trials.append(replace(base, trial=f"{position + 1}-warmup", config="random",
                              seed=1000 * participant + 10 * position + 7, task=warmup_task,
                              time_limit=warmup_time))
        trials.append(replace(base, trial=f"{position + 1}-trial", config=str(position + 1),
                              task=task, time_limit=trial_time))
    return SessionPlan(participant, tuple(trials), dict(zip(order, SYSTEM_NAMES)))
