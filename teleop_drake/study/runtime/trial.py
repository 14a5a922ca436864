"""One trial of the study: the task on a clutter configuration under one condition, logged to one
file, ending on success or when the simulated time limit runs out."""

from __future__ import annotations

import datetime
import importlib.metadata
import logging
import platform
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.framework import EventStatus

from teleop_drake.clutter import BlockSpec
from teleop_drake.diagram import SourceFactory, build_teleop, make_blocks
from teleop_drake.scenario import Scenario
from teleop_drake.study.data.trial_log import TrialLogWriter
from teleop_drake.study.runtime.countdown import Countdown
from teleop_drake.study.runtime.events import STACKING, BlockInfo, EventDetector, TaskSpec
from teleop_drake.study.runtime.recorder import TrialRecorder, TrialStatus

LOG_SUFFIX = ".arrows"  # Arrow IPC stream


@dataclass
class TrialSpec:
    """What a trial is: who, which condition, which clutter, which task and for how long."""

    condition: str
    config: str = "1"
    seed: int | None = None  # for config "random"
    participant: str = "none"
    trial: str = "trial"  # a name for the log file: "warmup", "trial", "c2-exp", ...
    task: TaskSpec = field(default_factory=lambda: STACKING)
    time_limit: float = 420.0  # simulated seconds (the paper's 7 minutes)
    log_period: float = 0.05  # s between log rows (20 Hz)

    def log_name(self) -> str:
        return f"p{self.participant}_{self.trial}_{self.condition}_c{self.config}{LOG_SUFFIX}"


@dataclass
class TrialResult:
    path: Path
    success: bool
    duration: float  # simulated seconds until success or the limit
    events: list[dict]
    ended_early: str | None = None  # why the simulation stopped before success or the limit


# Drake's SAP solver, on the rare step it cannot solve (2 of the first 24 seven-minute synthetic
# trials, at a reproducible time): the trial ends there, its log kept up to that step, so that it
# counts as a shorter trial (its duration is the exposure of its failure counts, and a completion
# curve censors it there) instead of being lost or run again to the same end.
SOLVER_FAILURE = "SAP solver failed to converge"


def cpu_model() -> str:
    """The processor's model name (Linux), else what `platform` knows of it: a trial's course
    depends on it too (numpy, for one, picks its vector code by processor: a test trial with the
    same code, seed and versions took another course on an AMD EPYC than on the Intel Xeon it was
    written on)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions() -> dict:
    out = {"python": platform.python_version(), "cpu": cpu_model()}
    for package in ("teleop_drake", "drake", "warp-lang", "numpy", "pyarrow"):
        try:
            out[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            out[package] = None
    return out


def block_metadata(blocks: list[BlockSpec]) -> list[dict]:
    return [{"name": b.name, "color": b.color, "size": [float(x) for x in b.size]} for b in blocks]


def trial_metadata(scenario: Scenario, spec: TrialSpec, blocks: list[BlockSpec]) -> dict:
    return {
        "format": "teleop_drake trial log 1",
        "participant": spec.participant, "condition": spec.condition, "config": spec.config,
        "seed": spec.seed, "trial": spec.trial, "task": asdict(spec.task),
        "time_limit": spec.time_limit, "log_period": spec.log_period,
        "started_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": versions(), "blocks": block_metadata(blocks),
        "scenario_yaml": yaml_dump_typed(scenario),
    }


def run_trial(scenario: Scenario, spec: TrialSpec, make_source: SourceFactory, log_dir,
              views=(None, None), blocks: list[BlockSpec] | None = None,
              realtime_rate: float = 0.0, stop_requested=None, on_ready=None) -> TrialResult:
    """Runs one trial and writes its log under `log_dir`.

    `views`: (workspace Meshcat, wrist Meshcat), either None (headless; one view). `blocks`
    defaults to the settled clutter of `spec.config`. The countdown shows in Meshcat and on the
    two-view page. `on_ready(teleop)` (optional) runs once the diagram is built, before the clock
    starts (to print where to look, to wait for the participant); `stop_requested()` (optional)
    ends the trial early when it returns True (the experimenter's stop button)."""
    meshcat, wrist_meshcat = views
    scenario = scenario.with_assist(condition=spec.condition)  # the caller's is left as it was
    blocks = make_blocks(scenario, spec.config, spec.seed) if blocks is None else blocks
    path = Path(log_dir) / spec.log_name()
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = TrialLogWriter(path, trial_metadata(scenario, spec, blocks))
    detector = EventDetector([BlockInfo(b.name, b.color, np.asarray(b.size) / 2) for b in blocks],
                             spec.task)
    recorders = []

    def observe(builder, scene, ports):
        recorder = builder.AddNamedSystem(
            "trial_recorder",
            TrialRecorder(writer, detector, [b.index() for b in scene.block_bodies],
                          scene.finger_body_indices(), spec.log_period, spec.time_limit))
        for name in (n for n in ports if recorder.HasInputPort(n)):
            builder.Connect(ports[name], recorder.GetInputPort(name))
        recorders.append(recorder)
        if meshcat is not None:
            countdown = builder.AddNamedSystem(
                "countdown", Countdown(spec.time_limit, spec.task, meshcat, show_on_page))
            builder.Connect(recorder.GetOutputPort("trial_status"),
                            countdown.GetInputPort("trial_status"))

    def show_on_page(text):  # called while simulating, once `teleop` exists
        if teleop.page is not None:
            teleop.page.set_status(text)

    teleop = build_teleop(scenario, blocks, make_source, meshcat, observers=[observe],
                          wrist_meshcat=wrist_meshcat)
    simulator = teleop.create_simulator()
    if on_ready is not None:
        on_ready(teleop)
    simulator.set_target_realtime_rate(realtime_rate)

    recorder = recorders[0]

    def status(root_context) -> TrialStatus:
        return recorder.GetOutputPort("trial_status").Eval(recorder.GetMyContextFromRoot(root_context))

    def monitor(root_context):
        if status(root_context).over:  # success or time-out, logged in the row that saw it
            return EventStatus.ReachedTermination(teleop.diagram, "trial over")
        if stop_requested is not None and stop_requested():
            return EventStatus.ReachedTermination(teleop.diagram, "stopped by the experimenter")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    ended_early = None
    try:
        try:
            teleop.advance_to(simulator, spec.time_limit + 2 * spec.log_period)
        except RuntimeError as e:
            if SOLVER_FAILURE not in str(e):
                raise
            ended_early = str(e).splitlines()[0]
            logging.getLogger(__name__).warning(
                f"{spec.trial or spec.log_name()}: {ended_early} The trial ends there; its log is "
                f"kept up to that step.")
        t_end = simulator.get_context().get_time()
    finally:
        writer.close()
        reader = getattr(teleop.source, "reader", None)  # a SpaceMouse's background thread
        if reader is not None:
            reader.stop()
        if teleop.page is not None:
            teleop.page.stop()
    final = status(simulator.get_context())
    return TrialResult(path, final.success, min(t_end, spec.time_limit), final.decoded_events(),
                       ended_early)
