"""TrialRecorder: samples the teleop diagram at a fixed rate into a trial log, labelling events."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from teleop_drake.messages import NO_SUGGESTION, NUM_BUTTONS
from teleop_drake.se3 import pose_to_vector
from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events
from teleop_drake.study.runtime.events import DetectorMemory, EventDetector, Observation

NAN_POSE = np.full(7, np.nan)


@dataclass(frozen=True)
class TrialStatus:
    """Where a trial stands as of the log's last row: the recorder's `trial_status` output.
    Immutable (events are the log's JSON strings), so contexts copying it share nothing mutable."""

    t: float = -np.inf  # time of the last row (-inf before the first)
    success: bool = False
    timed_out: bool = False
    events: tuple[str, ...] = ()  # every event so far, as the log's "events" column holds them
    row_events: tuple[str, ...] = ()  # those of the last row

    @property
    def over(self) -> bool:
        return self.success or self.timed_out

    def decoded_events(self) -> list[dict]:
        return [json.loads(e) for e in self.events]


@dataclass(frozen=True)
class _Sample:
    """One row's worth of detection: what the detector saw, its memory after, the status after."""

    obs: Observation
    memory: DetectorMemory
    status: TrialStatus


class TrialRecorder(LeafSystem):
    """Every `period` seconds, one row of the trial log: the operator's raw input, the pose goal
    before and after the low-pass filter, the robot's state and command, every block's pose and
    speed, the suggestion on offer and its timing, and the events the EventDetector labels.

    Input ports:
        twist (6), buttons (4): the operator's raw input.
        X_WG_goal, X_WG_filtered, X_WG (AbstractValue[RigidTransform]): the integrated goal, the
            filtered goal the IK tracks, and the measured gripper pose.
        panda_state (18): the Panda's 9 positions and 9 velocities (arm and fingers).
        q_cmd (7): the arm command from the differential IK.
        body_poses (AbstractValue[list[RigidTransform]]), body_velocities
            (AbstractValue[list[SpatialVelocity]]): from the plant.
        gripper_closed (1).
        suggestion (AbstractValue[Suggestion]), assist_engaged (1): left unconnected in `con`.
        input_lost (1): optional; 1 while the operator's device has gone silent (logged as is).
    Output port:
        trial_status (AbstractValue[TrialStatus]): success, time-out and the events as of the last
            row written (at a row time, that row's, though its update has not run yet), so a
            runner's monitor stops on the row that saw the end. A row at or after `time_limit`
            without success carries a "timeout" event and sets `timed_out`.
    State (abstract): the detector's memory (DetectorMemory) and the TrialStatus, both replaced
        (never changed in place) by a periodic unrestricted update.
    Cache: "sample", the detector stepped on the current inputs from the state: the update at t
        stores it, the publish at t writes it, so both use one computation.
    Writing the row is a side effect of a periodic publish, the writer a sink every context writes
    to (like a visualizer's Meshcat); nothing else is kept outside the Context. Drake handles the
    publish at t *before* the update at t (at the end of the step reaching t; the update starts the
    next step), and both see the same context, so the row written at t is the sample the update at
    t then commits: the same events, the same memory. Changing an input between the two (FixValue
    after AdvanceTo stopped on a row time) would make them differ.
    """

    def __init__(self, writer: TrialLogWriter, detector: EventDetector, block_body_indices,
                 finger_body_indices, period: float = 0.05, time_limit: float = np.inf):
        super().__init__()
        self.writer = writer
        self.detector = detector
        self.time_limit = time_limit
        self._period = period
        self._blocks = np.asarray(block_body_indices, dtype=int)
        self._fingers = tuple(int(i) for i in finger_body_indices)
        self.DeclareVectorInputPort("twist", 6)
        self.DeclareVectorInputPort("buttons", NUM_BUTTONS)
        for name in ("X_WG_goal", "X_WG_filtered", "X_WG"):
            self.DeclareAbstractInputPort(name, AbstractValue.Make(RigidTransform()))
        self.DeclareVectorInputPort("panda_state", 18)
        self.DeclareVectorInputPort("q_cmd", 7)
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractInputPort("body_velocities", AbstractValue.Make([SpatialVelocity()]))
        self.DeclareVectorInputPort("gripper_closed", 1)
        self.DeclareAbstractInputPort("suggestion", AbstractValue.Make(NO_SUGGESTION))
        self.DeclareVectorInputPort("assist_engaged", 1)
        self.DeclareVectorInputPort("input_lost", 1)
        self._memory = self.DeclareAbstractState(AbstractValue.Make(DetectorMemory()))
        self._status = self.DeclareAbstractState(AbstractValue.Make(TrialStatus()))
        self._sample = self.DeclareCacheEntry(
            "sample", ValueProducer(allocate=AbstractValue.Make(None).Clone, calc=self._calc_sample))
        self.DeclareAbstractOutputPort("trial_status", lambda: AbstractValue.Make(TrialStatus()),
                                       self._calc_status)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._commit)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._write_row)

    def _row_due(self, context) -> bool:
        """Whether the context is at a row time whose update has not run yet: between the publish
        and the update at t (see the class docstring), the state is one row behind."""
        t = context.get_time()
        # Drake times a periodic event at exactly offset + k * period; a step of another system
        # may end an ulp before (0.003 * 100 = 0.3 < 0.05 * 6), and there no row was written.
        on_a_row = t == round(t / self._period) * self._period
        return on_a_row and t > context.get_abstract_state(self._status).get_value().t

    def _calc_status(self, context, value) -> None:
        value.set_value(self._sample.Eval(context).status if self._row_due(context)
                        else context.get_abstract_state(self._status).get_value())

    def _suggestion(self, context):
        port = self.GetInputPort("suggestion")
        return port.Eval(context) if port.HasValue(context) else NO_SUGGESTION

    def _observe(self, context) -> Observation:
        port = self.GetInputPort
        poses = port("body_poses").Eval(context)
        velocities = port("body_velocities").Eval(context)
        X_WG = port("X_WG").Eval(context)
        R_WB = np.array([poses[i].rotation().matrix() for i in self._blocks])
        p_WB = np.array([poses[i].translation() for i in self._blocks])
        speed = np.array([np.linalg.norm(velocities[i].translational()) for i in self._blocks])
        left, right = (X_WG.inverse() @ poses[i].translation() for i in self._fingers)
        opening = float(left[1] - right[1]) / 2
        closed = bool(port("gripper_closed").Eval(context)[0] > 0.5)
        suggestion = self._suggestion(context)
        engaged = port("assist_engaged")
        assist = bool(engaged.HasValue(context) and engaged.Eval(context)[0] > 0.5)
        return Observation(
            context.get_time(), p_WB, R_WB, speed, X_WG.rotation().matrix(), X_WG.translation(),
            opening, closed, assist, suggestion.target_id, suggestion.valid, suggestion.snapped,
            suggestion.kind, suggestion.p_WO)

    def _calc_sample(self, context, value) -> None:
        obs = self._observe(context)
        last = context.get_abstract_state(self._status).get_value()
        memory, events = self.detector.update(
            context.get_abstract_state(self._memory).get_value(), obs)
        timeout = obs.t >= self.time_limit - 1e-9 and not memory.success and not last.timed_out
        if timeout:
            events.append({"t": round(obs.t, 4), "code": "timeout", "block": None})
        row_events = tuple(encode_events(events))
        value.set_value(_Sample(obs, memory, TrialStatus(
            obs.t, memory.success, last.timed_out or timeout, last.events + row_events, row_events)))

    def _commit(self, context, state) -> None:
        sample = self._sample.Eval(context)
        state.get_mutable_abstract_state(self._memory).set_value(sample.memory)
        state.get_mutable_abstract_state(self._status).set_value(sample.status)

    def _write_row(self, context) -> EventStatus:
        sample = self._sample.Eval(context)
        obs = sample.obs
        port = self.GetInputPort
        poses = port("body_poses").Eval(context)
        suggestion = self._suggestion(context)
        panda = port("panda_state").Eval(context)
        X_WS = (pose_to_vector(suggestion.X_WG) if suggestion.valid else NAN_POSE)
        self.writer.write_row({
            "t": obs.t,
            "twist": port("twist").Eval(context),
            "buttons": port("buttons").Eval(context),
            "input_lost": bool(port("input_lost").HasValue(context)
                               and port("input_lost").Eval(context)[0] > 0.5),
            "X_WG_goal": pose_to_vector(port("X_WG_goal").Eval(context)),
            "X_WG_filtered": pose_to_vector(port("X_WG_filtered").Eval(context)),
            "X_WG": pose_to_vector(port("X_WG").Eval(context)),
            "q": panda[:9], "v": panda[9:],
            "q_cmd": port("q_cmd").Eval(context),
            "block_poses": np.array([pose_to_vector(poses[i]) for i in self._blocks]).ravel(),
            "block_speed": obs.speed,
            "gripper_closed": obs.closed,
            "finger_opening": obs.finger_opening,
            "assist_engaged": obs.assist_engaged,
            "suggestion_kind": suggestion.kind,
            "suggestion_pose": X_WS,
            "suggestion_snapped": bool(suggestion.snapped),
            "suggestion_reachable": bool(suggestion.valid and suggestion.q is not None),
            "suggestion_unreachable": bool(suggestion.diagnostics.unreachable),
            "suggestion_target": int(suggestion.target_id),
            "n_candidates": int(suggestion.diagnostics.n_candidates),
            "n_free": int(suggestion.diagnostics.n_free),
            "assist_compute_ms": float(suggestion.diagnostics.compute_ms),
            "events": list(sample.status.row_events),
        })
        return EventStatus.Succeeded()
