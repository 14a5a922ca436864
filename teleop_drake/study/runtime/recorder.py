"""TrialRecorder: samples the teleop diagram at a fixed rate into a trial log, labelling events."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import EventStatus, LeafSystem

from teleop_drake.assist.system import suggestion_pose
from teleop_drake.messages import NO_SUGGESTION, NUM_BUTTONS
from teleop_drake.se3 import pose_to_vector
from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events
from teleop_drake.study.runtime.events import EventDetector, Observation

NAN_POSE = np.full(7, np.nan)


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
    A row at or after `time_limit` without success carries a "timeout" event and sets
    `timed_out`, so a runner can stop.
    Output ports: none. Writing the file is a side effect of a periodic publish (like a
    visualizer); the detector keeps its memory in Python, so one recorder serves one simulation.
    """

    def __init__(self, writer: TrialLogWriter, detector: EventDetector, block_body_indices,
                 finger_body_indices, period: float = 0.05, time_limit: float = np.inf):
        super().__init__()
        self.writer = writer
        self.detector = detector
        self.time_limit = time_limit
        self.timed_out = False
        self.events: list[dict] = []  # every event so far, for the runner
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
        self.DeclarePeriodicPublishEvent(period, 0.0, self._record)

    def _record(self, context) -> EventStatus:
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
        suggestion = (port("suggestion").Eval(context) if port("suggestion").HasValue(context)
                      else NO_SUGGESTION)
        engaged = port("assist_engaged")
        assist = bool(engaged.HasValue(context) and engaged.Eval(context)[0] > 0.5)
        t = context.get_time()
        events = self.detector.update(Observation(
            t, p_WB, R_WB, speed, X_WG.rotation().matrix(), X_WG.translation(), opening, closed,
            assist, suggestion.target_id, suggestion.valid, suggestion.snapped, suggestion.kind))
        if t >= self.time_limit - 1e-9 and not self.detector.success and not self.timed_out:
            self.timed_out = True
            events.append({"t": round(t, 4), "code": "timeout", "block": None})
        self.events += events
        panda = port("panda_state").Eval(context)
        X_WS = (pose_to_vector(suggestion_pose(suggestion)) if suggestion.valid else NAN_POSE)
        self.writer.append({
            "t": t,
            "twist": port("twist").Eval(context),
            "buttons": port("buttons").Eval(context),
            "X_WG_goal": pose_to_vector(port("X_WG_goal").Eval(context)),
            "X_WG_filtered": pose_to_vector(port("X_WG_filtered").Eval(context)),
            "X_WG": pose_to_vector(X_WG),
            "q": panda[:9], "v": panda[9:],
            "q_cmd": port("q_cmd").Eval(context),
            "block_poses": np.array([pose_to_vector(poses[i]) for i in self._blocks]).ravel(),
            "block_speed": speed,
            "gripper_closed": closed,
            "finger_opening": opening,
            "assist_engaged": assist,
            "suggestion_kind": suggestion.kind,
            "suggestion_pose": X_WS,
            "suggestion_snapped": bool(suggestion.snapped),
            "suggestion_reachable": bool(suggestion.valid and suggestion.q is not None),
            "suggestion_unreachable": bool(suggestion.unreachable),
            "suggestion_target": int(suggestion.target_id),
            "n_candidates": int(suggestion.n_candidates),
            "n_free": int(suggestion.n_free),
            "assist_compute_ms": float(suggestion.compute_ms),
            "events": encode_events(events),
        })
        return EventStatus.Succeeded()

