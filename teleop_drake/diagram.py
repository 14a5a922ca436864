"""Wires the teleoperation diagram from a scenario.

 operator ──twist, buttons──► TwistIntegrator ──X_WG_goal──► SE3LowPassFilter ──► DiffIK ──[q, v]──►
 PandaDesiredState ──► MultibodyPlant (PD position control)
 operator ──buttons──► GripperCommand ──finger [q, v]──┘
 keyboard ──twist──► StopOnRelease ──stop──► TwistIntegrator, SE3LowPassFilter, DiffIK (stop where
 the arm comes to rest, DiffIK's X_WG_rest, the tick a key is released)
 MultibodyPlant ──body poses──► GripperPoseSensor ──X_WG──► TwistIntegrator (and the wrist camera)
 home posture (con) or AssistDriver (exp) ──q_nominal──► DiffIK
 MultibodyPlant ──arm_position_measured──► DiffIK (its joint-limit margins count the PD's overshoot)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
)

from teleop_drake.assist.collision import make_collision_filter
from teleop_drake.assist.grasp import GraspPlanner
from teleop_drake.assist.implicit import ImplicitPlanner
from teleop_drake.assist.place import PlacementPlanner
from teleop_drake.assist.reach import ReachabilityChecker
from teleop_drake.assist.system import Assistance
from teleop_drake.clutter import BlockSpec, clutter_seed, generate_blocks, settle_blocks
from teleop_drake.control.assist_driver import AssistDriver
from teleop_drake.control.diff_ik import PostureDiffIK
from teleop_drake.control.gripper import GripperCommand
from teleop_drake.control.se3_filter import SE3LowPassFilter
from teleop_drake.control.stop import StopOnRelease
from teleop_drake.control.twist_integrator import TwistIntegrator
from teleop_drake.messages import WORKSPACE_VIEW, WRIST_VIEW
from teleop_drake.operators.base import OperatorSource, scene_inputs
from teleop_drake.robot.model import GRIPPER_FRAME
from teleop_drake.robot.panda import make_arm_plant
from teleop_drake.scenario import Scenario
from teleop_drake.se3 import workspace_device_rotation
from teleop_drake.sleep import BlockSleepPolicy, SleepingStepper, SleepParams, robot_bounding_spheres
from teleop_drake.station import Scene, Station, add_station
from teleop_drake.viz.cameras import ViewCamera
from teleop_drake.viz.ghosts import AssistanceVisualizer
from teleop_drake.viz.operator_page import OperatorPage, add_operator_page
from teleop_drake.viz.two_view import add_two_views

SourceFactory = Callable[[Scenario, Meshcat | None], OperatorSource]
# Called with the builder, the Scene and the diagram's named output ports: "twist", "buttons"
# (the operator's raw input), "X_WG_goal", "X_WG_filtered", "X_WG", "panda_state", "q_cmd", "body_poses",
# "body_velocities", "gripper_closed", "view", "input_lost", and with assistance "suggestion",
# "assist_engaged".
Observer = Callable[[DiagramBuilder, Scene, dict], None]


@dataclass
class Teleop:
    """The built diagram and handles to its parts."""

    diagram: Diagram
    scenario: Scenario
    station: Station
    source: OperatorSource
    integrator: TwistIntegrator
    pose_filter: SE3LowPassFilter
    diff_ik: object
    gripper: GripperCommand
    meshcat: Meshcat | None
    q0: np.ndarray
    assistance: Assistance | None = None
    page: OperatorPage | None = None  # the operator's page (one or two views), with a Meshcat
    sleep: SleepingStepper | None = None  # with physics.sleep_resting_blocks

    def advance_to(self, simulator: Simulator, t: float):
        """`simulator.AdvanceTo(t)`; with sleeping blocks, in steps that apply the sleep policy
        (see teleop_drake/sleep.py). Returns the last SimulatorStatus."""
        if self.sleep is None:
            return simulator.AdvanceTo(t)
        return self.sleep.advance_to(simulator, t)

    @property
    def scene(self) -> Scene:
        return self.station.scene

    @property
    def plant(self):
        return self.scene.plant

    def create_simulator(self) -> Simulator:
        """A Simulator whose context starts at the scenario's start posture with the goal, filter
        and IK state all agreeing with it (so nothing jumps at t = 0)."""
        simulator = Simulator(self.diagram)
        self.reset(simulator.get_mutable_context())
        simulator.Initialize()
        return simulator

    def reset(self, root_context):
        """Puts the arm at its start posture, with the goal, filter and IK agreeing with it. The
        rest of the state (blocks, gripper, operator, assistance, study) keeps its values: reset
        the whole context first (`diagram.SetDefaultContext`) to start a run afresh."""
        self.station.set_arm_positions(root_context, self.q0)
        X_WG = self.X_WG(root_context)
        self.integrator.set_goal(self.integrator.GetMyMutableContextFromRoot(root_context), X_WG)
        self.pose_filter.set_pose(self.pose_filter.GetMyMutableContextFromRoot(root_context), X_WG)
        self.diff_ik.SetPositions(self.diff_ik.GetMyMutableContextFromRoot(root_context), self.q0)

    def X_WG(self, root_context):
        plant_context = self.plant.GetMyContextFromRoot(root_context)
        return self.plant.CalcRelativeTransform(
            plant_context, self.plant.world_frame(), self.scene.gripper_frame
        )


def workspace_view_rotation(scenario: Scenario):
    """R_WD of the workspace view: device axes as the operator sees them through that camera."""
    m = scenario.meshcat
    return workspace_device_rotation(m.workspace_camera_position, m.workspace_camera_target)


def make_blocks(scenario: Scenario, config: str, random_seed: int | None = None) -> list[BlockSpec]:
    """The settled blocks of clutter configuration `config` ("1", "2", "3" or "random")."""
    seed = clutter_seed(scenario.clutter, config, random_seed)
    return settle_blocks(scenario, generate_blocks(scenario.clutter, seed))


def build_teleop(
    scenario: Scenario,
    blocks: list[BlockSpec],
    make_source: SourceFactory,
    meshcat: Meshcat | None = None,
    record_path=None,
    observers: Sequence[Observer] = (),
    wrist_meshcat: Meshcat | None = None,
) -> Teleop:
    """The teleop diagram, drawn into `meshcat` (None: headless). With `wrist_meshcat` too, the
    operator gets the study's two views: `meshcat` keeps the fixed workspace camera, `wrist_meshcat`
    follows the gripper, and `Teleop.page` composes them, swap view bringing either to the front.

    Each of `observers` is called with the builder, the scene and the named output ports it may
    connect to (see `Observer`) before the diagram is built: that is how trial recorders and
    monitors join without this function knowing them."""
    builder = DiagramBuilder()
    station = add_station(builder, scenario, blocks)
    scene = station.scene
    control = scenario.control
    q0 = np.array(scenario.robot.q0)

    arm_plant = make_arm_plant()
    arm_context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(arm_context, q0)
    X_WG_home = arm_plant.CalcRelativeTransform(
        arm_context, arm_plant.world_frame(), arm_plant.GetFrameByName(GRIPPER_FRAME)
    )

    meshcats = [m for m in (meshcat, wrist_meshcat) if m is not None]
    source = builder.AddNamedSystem(
        "operator", make_source(scenario, meshcats if len(meshcats) > 1 else meshcat))
    integrator = builder.AddNamedSystem(
        "twist_integrator",
        TwistIntegrator(
            control.period,
            X_WG_home,
            max_linear_speed=control.max_linear_speed,
            max_angular_speed=control.max_angular_speed,
            max_lead_distance=control.max_goal_lead_distance,
            max_lead_angle=control.max_goal_lead_angle,
            home_speed=control.home_speed,
            start_view=WORKSPACE_VIEW if control.start_frame == "world" else WRIST_VIEW,
            R_WD_workspace=workspace_view_rotation(scenario),
            assist_linear_speed=scenario.assist.linear_speed,
            assist_angular_speed=scenario.assist.angular_speed,
        ),
    )
    pose_filter = builder.AddNamedSystem(
        "pose_filter", SE3LowPassFilter(control.period, control.filter_time_constant, X_WG_home)
    )
    diff_ik = builder.AddNamedSystem(
        "diff_ik", PostureDiffIK(arm_plant, control.period, q0, control.joint_centering_gain,
                                 joint_damping=scenario.robot.kd)
    )
    gripper = builder.AddNamedSystem(
        "gripper",
        GripperCommand(control.period, scenario.robot.finger_open, scenario.robot.finger_speed),
    )
    S = station.diagram

    builder.Connect(source.GetOutputPort("twist"), integrator.GetInputPort("twist"))
    builder.Connect(source.GetOutputPort("buttons"), integrator.GetInputPort("buttons"))
    builder.Connect(source.GetOutputPort("buttons"), gripper.GetInputPort("buttons"))
    builder.Connect(S.GetOutputPort("X_WG"), integrator.GetInputPort("X_WG_measured"))
    for name, port in scene_inputs(source).items():  # what a closed-loop operator watches
        if name == "suggestion":
            continue  # connected with the assistance below, when there is one
        upstream = gripper.GetOutputPort("closed") if name == "gripper_closed" else S.GetOutputPort(name)
        builder.Connect(upstream, port)
    builder.Connect(integrator.GetOutputPort("X_WG_goal"), pose_filter.GetInputPort("X_in"))
    builder.Connect(integrator.GetOutputPort("homing"), diff_ik.GetInputPort("homing"))  # in joint space
    builder.Connect(pose_filter.GetOutputPort("X_out"), diff_ik.GetInputPort("X_AE_desired"))
    builder.Connect(S.GetOutputPort("arm_position_measured"), diff_ik.GetInputPort("q_measured"))
    builder.Connect(diff_ik.GetOutputPort("desired_state"), S.GetInputPort("arm_desired_state"))
    builder.Connect(gripper.GetOutputPort("finger_desired_state"),
                    S.GetInputPort("finger_desired_state"))
    stop = None
    if source.stops_on_release:
        stop = builder.AddNamedSystem("stop_on_release", StopOnRelease(control.period))
        builder.Connect(source.GetOutputPort("twist"), stop.GetInputPort("twist"))
        for system, rest in ((integrator, "X_WG_rest"), (pose_filter, "X_reset")):
            builder.Connect(diff_ik.GetOutputPort("X_WG_rest"), system.GetInputPort(rest))
        builder.Connect(stop.GetOutputPort("stop"), integrator.GetInputPort("stop"))
        builder.Connect(stop.GetOutputPort("stop"), pose_filter.GetInputPort("reset"))
        builder.Connect(stop.GetOutputPort("stop"), diff_ik.GetInputPort("stop"))

    ports = {
        "twist": source.GetOutputPort("twist"),
        "buttons": source.GetOutputPort("buttons"),
        "X_WG_goal": integrator.GetOutputPort("X_WG_goal"),
        "X_WG_filtered": pose_filter.GetOutputPort("X_out"),
        "X_WG": S.GetOutputPort("X_WG"),
        "panda_state": S.GetOutputPort("panda_state"),
        "q_cmd": diff_ik.GetOutputPort("joint_positions"),
        "body_poses": S.GetOutputPort("body_poses"),
        "body_velocities": S.GetOutputPort("body_spatial_velocities"),
        "gripper_closed": gripper.GetOutputPort("closed"),
        "view": integrator.GetOutputPort("view"),
        "input_lost": source.GetOutputPort("input_lost"),
    }
    assistance = None
    if scenario.assist.condition in ("exp", "imp"):
        assistance, driver = _add_assistance(builder, scenario, station, source, integrator,
                                             gripper, meshcats)
        builder.Connect(driver.GetOutputPort("q_nominal"), diff_ik.GetInputPort("q_nominal"))
        if stop is not None:  # no stop while assistance drives the arm
            builder.Connect(driver.GetOutputPort("assist_engaged"),
                            stop.GetInputPort("assist_engaged"))
        ports["suggestion"] = assistance.GetOutputPort("suggestion")
        ports["assist_engaged"] = driver.GetOutputPort("assist_engaged")
        if "suggestion" in scene_inputs(source):  # the synthetic operator looks at the ghost
            builder.Connect(ports["suggestion"], source.GetInputPort("suggestion"))
    else:
        home = builder.AddNamedSystem("home_posture", ConstantVectorSource(q0))
        builder.Connect(home.get_output_port(), diff_ik.GetInputPort("q_nominal"))

    if meshcat is not None:
        params = MeshcatVisualizerParams(
            role=Role.kIllustration, publish_period=scenario.meshcat.publish_period
        )
        MeshcatVisualizer.AddToBuilder(builder, S.GetOutputPort("query_object"), meshcat, params)
    page = None
    if meshcat is not None and wrist_meshcat is not None:
        m = scenario.meshcat
        page = add_two_views(builder, S.GetOutputPort("query_object"), meshcat, wrist_meshcat,
                             integrator.GetOutputPort("view"), S.GetOutputPort("X_WG"),
                             m.publish_period, m.workspace_camera_position, m.workspace_camera_target,
                             host=m.host, port=wrist_meshcat.port() + 1,  # stays put across trials
                             operator=source, condition=scenario.assist.condition)
    elif meshcat is not None:
        camera = builder.AddNamedSystem(
            "view_camera",
            ViewCamera(
                meshcat,
                scenario.meshcat.publish_period,
                scenario.meshcat.workspace_camera_position,
                scenario.meshcat.workspace_camera_target,
            ),
        )
        builder.Connect(integrator.GetOutputPort("view"), camera.GetInputPort("view"))
        builder.Connect(S.GetOutputPort("X_WG"), camera.GetInputPort("X_WG"))
        page = add_operator_page(builder, meshcat, source, scenario.assist.condition,  # the keys
                                 scenario.meshcat.publish_period, host=scenario.meshcat.host,
                                 port=meshcat.port() + 2)  # where the two-view page would be

    if record_path is not None:
        from teleop_drake.operators.replay import OperatorRecorder

        recorder = builder.AddNamedSystem(
            "operator_recorder",
            OperatorRecorder(record_path, control.period, {"scenario": scenario.name}),
        )
        builder.Connect(source.GetOutputPort("twist"), recorder.GetInputPort("twist"))
        builder.Connect(source.GetOutputPort("buttons"), recorder.GetInputPort("buttons"))
        builder.Connect(source.GetOutputPort("input_lost"), recorder.GetInputPort("input_lost"))

    sleep = None
    if scenario.physics.sleep_resting_blocks:
        sleep = _add_sleep_policy(builder, scenario, station)

    for observer in observers:
        observer(builder, scene, ports)

    diagram = builder.Build()
    diagram.set_name("teleop")
    return Teleop(
        diagram, scenario, station, source, integrator, pose_filter, diff_ik, gripper, meshcat, q0,
        assistance, page, sleep,
    )


def _add_sleep_policy(builder, scenario, station) -> SleepingStepper:
    """The BlockSleepPolicy, watching the station's bodies, and the stepper that applies it."""
    p = scenario.physics
    scene = station.scene
    params = SleepParams(period=p.sleep_period, rest_time=p.sleep_rest_time,
                         wake_distance=p.sleep_wake_distance, drop_geometry=p.sleep_drop_geometry)
    plant = scene.plant
    policy = builder.AddNamedSystem("block_sleep", BlockSleepPolicy(
        params, plant.num_positions(), plant.num_velocities(),
        [j.position_start() for j in scene.block_joints], [j.velocity_start() for j in scene.block_joints],
        [np.asarray(b.size) / 2 for b in scene.blocks],
        robot_bounding_spheres(plant, scene.scene_graph, scene.panda)))
    S = station.diagram
    builder.Connect(S.GetOutputPort("plant_state"), policy.GetInputPort("plant_state"))
    builder.Connect(S.GetOutputPort("body_poses"), policy.GetInputPort("body_poses"))
    builder.Connect(S.GetOutputPort("body_spatial_velocities"),
                    policy.GetInputPort("body_spatial_velocities"))
    return SleepingStepper(policy, scene, p.sleep_period)


def _add_assistance(builder, scenario, station, source, integrator, gripper, meshcats):
    """Assistance -> AssistDriver -> TwistIntegrator, and the ghost in Meshcat. In exp the
    Assistance points (ray, anchor, candidates, filter, snap; the ray is drawn too); in imp it
    infers the goal from the motion, so it also watches the operator's input. Returns (assistance,
    driver)."""
    a = scenario.assist
    collision_filter = make_collision_filter(a.device)
    scene, S = station.scene, station.diagram
    fingers = scene.finger_body_indices()
    reach = ReachabilityChecker(q_nominal=scenario.robot.q0) if a.check_reachability else None
    if a.condition == "imp":
        planners = (None, None)
        implicit = ImplicitPlanner(collision_filter, a.grasp, a.place, reach)
    else:
        planners = (GraspPlanner(collision_filter, a.grasp, reach, filter_collisions=a.collision_filter),
                    PlacementPlanner(collision_filter, a.place, reach, filter_collisions=a.collision_filter))
        implicit = None
    assistance = builder.AddNamedSystem(
        "assistance",
        Assistance(*planners, [b.index() for b in scene.block_bodies], [b.size for b in scene.blocks],
                   scenario.table.size, scenario.table.center_xy, fingers, a.period,
                   implicit=implicit),
    )
    if implicit is not None:
        builder.Connect(source.GetOutputPort("twist"), assistance.GetInputPort("twist"))
        builder.Connect(source.GetOutputPort("buttons"), assistance.GetInputPort("buttons"))
    driver = builder.AddNamedSystem(
        "assist_driver", AssistDriver(scenario.control.period, scenario.robot.q0)
    )
    builder.Connect(S.GetOutputPort("X_WG"), assistance.GetInputPort("X_WG"))
    builder.Connect(S.GetOutputPort("body_poses"), assistance.GetInputPort("body_poses"))
    builder.Connect(gripper.GetOutputPort("closed"), assistance.GetInputPort("gripper_closed"))
    builder.Connect(S.GetOutputPort("arm_position_measured"), assistance.GetInputPort("q_arm"))
    builder.Connect(source.GetOutputPort("buttons"), driver.GetInputPort("buttons"))
    builder.Connect(assistance.GetOutputPort("suggestion"), driver.GetInputPort("suggestion"))
    builder.Connect(S.GetOutputPort("X_WG"), driver.GetInputPort("X_WG"))
    builder.Connect(driver.GetOutputPort("assist_target"), integrator.GetInputPort("assist_target"))
    builder.Connect(driver.GetOutputPort("assist_engaged"),
                    integrator.GetInputPort("assist_engaged"))
    if meshcats:
        visualizer = builder.AddNamedSystem(
            "assistance_visualizer",
            AssistanceVisualizer(meshcats, scenario.meshcat.publish_period,
                                 a.grasp.finger_opening, scene.blocks),
        )
        builder.Connect(assistance.GetOutputPort("suggestion"),
                        visualizer.GetInputPort("suggestion"))
        builder.Connect(S.GetOutputPort("X_WG"), visualizer.GetInputPort("X_WG"))
    return assistance, driver
