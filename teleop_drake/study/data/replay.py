"""Replay of a trial log in Meshcat, seen from the study's workspace camera: the logged robot and
block poses posed row by row (`Replay.show`, as the coding page asks), or as a Meshcat animation
(scrubbable with the animation controls), optionally saved as one self-contained HTML file."""

from __future__ import annotations

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.clutter import BlockSpec
from teleop_drake.scenario import Scenario
from teleop_drake.se3 import vector_to_pose
from teleop_drake.station import add_scene
from teleop_drake.study.data.trial_log import TrialLog, TrialLogError


def logged_blocks(log: TrialLog) -> list[BlockSpec]:
    """The trial's blocks, at their first logged poses."""
    first = log.column("block_poses")[0].reshape(-1, 7)
    return [BlockSpec(b["name"], b["color"], np.asarray(b["size"]), vector_to_pose(first[k]))
            for k, b in enumerate(log.metadata["blocks"])]


def logged_scenario(log: TrialLog) -> Scenario:
    if "scenario_yaml" not in log.metadata:
        raise TrialLogError(f"{log.path}: no scenario in the metadata; not a teleop_drake trial log?")
    return yaml_load_typed(schema=Scenario, data=log.metadata["scenario_yaml"])


class Replay:
    """A plant posed from a log's rows, drawn by a MeshcatVisualizer into `meshcat`, whose camera
    is set to the trial scenario's workspace camera (as the operator saw the table, and as
    `viz.cameras.ViewCamera` sets it)."""

    def __init__(self, log: TrialLog, meshcat):
        if log.table.num_rows == 0:
            raise TrialLogError(f"{log.path} has no rows to replay")
        self.log = log
        scenario = logged_scenario(log)
        meshcat.SetCameraPose(scenario.meshcat.workspace_camera_position,
                              scenario.meshcat.workspace_camera_target)
        builder = DiagramBuilder()
        self.scene = add_scene(builder, scenario, logged_blocks(log))
        params = MeshcatVisualizerParams(role=Role.kIllustration)
        self.visualizer = MeshcatVisualizer.AddToBuilder(builder, self.scene.scene_graph, meshcat,
                                                         params)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.t = log.column("t")
        self._q = log.column("q")
        self._poses = log.column("block_poses").reshape(len(self.t), -1, 7)

    def pose_at(self, row: int):
        """Sets the plant to row `row`; returns the plant context."""
        plant, scene = self.scene.plant, self.scene
        plant_context = plant.GetMyMutableContextFromRoot(self.context)
        plant.SetPositions(plant_context, scene.panda, self._q[row])
        for body, pose in zip(scene.block_bodies, self._poses[row]):
            plant.SetFreeBodyPose(plant_context, body, vector_to_pose(pose))
        self.context.SetTime(float(self.t[row]))
        return plant_context

    def row_at(self, t: float) -> int:
        """The last row logged at or before `t` (the first row before it)."""
        return max(0, int(np.searchsorted(self.t, t, side="right")) - 1)

    def show(self, row: int) -> None:
        """Poses row `row` and draws it (call from the thread that made the Meshcat)."""
        self.pose_at(row)
        self.visualizer.ForcedPublish(self.visualizer.GetMyContextFromRoot(self.context))

    def record(self, stride: int = 1):
        """Publishes every `stride`-th row into a Meshcat recording and publishes it as the
        animation (play, pause and scrub with Meshcat's controls)."""
        visualizer_context = self.visualizer.GetMyContextFromRoot(self.context)
        self.visualizer.StartRecording(set_transforms_while_recording=False)
        for row in range(0, len(self.t), stride):
            self.pose_at(row)
            self.visualizer.ForcedPublish(visualizer_context)
        self.visualizer.StopRecording()
        self.visualizer.PublishRecording()
