"""Differential IK for the Panda arm: a kinematic model of the 7 arm joints and Drake's
DifferentialInverseKinematicsIntegrator configured with its limits and a nominal posture."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.scene import (
    GRIPPER_FRAME,
    _quiet_drake_parser,
    example_robot_data_share,
    panda_urdf,
)


def make_arm_plant() -> MultibodyPlant:
    """A continuous MultibodyPlant of the Panda with its fingers welded: 7 positions, the arm's.

    The URDF's finger joints (one mimicking the other) are turned into fixed joints, so the IK sees
    exactly the arm's degrees of freedom; the gripper frame G (panda_hand_tcp) sits on the hand.
    """
    tree = ET.parse(panda_urdf())
    for joint in tree.getroot().iter("joint"):
        if "finger" in joint.get("name"):
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "mimic", "dynamics"):
                for child in joint.findall(tag):
                    joint.remove(child)
    plant = MultibodyPlant(time_step=0.0)
    parser = Parser(plant)
    parser.package_map().Add("example-robot-data", str(example_robot_data_share()))
    with _quiet_drake_parser():
        parser.AddModelsFromString(ET.tostring(tree.getroot(), encoding="unicode"), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    assert plant.num_positions() == 7
    return plant


def make_diff_ik(
    arm_plant: MultibodyPlant,
    period: float,
    q_nominal,
    joint_centering_gain: float = 0.05,
    velocity_scale: float = 0.8,
) -> DifferentialInverseKinematicsIntegrator:
    """DifferentialInverseKinematicsIntegrator driving frame G to the `X_AE_desired` input.

    Joint positions are kept inside the model's limits (shrunk by 2 degrees so the PD controllers
    never press on a hard stop), velocities within `velocity_scale` of the Panda's, and the null space
    is pulled toward `q_nominal` with `joint_centering_gain`.
    """
    params = DifferentialInverseKinematicsParameters(7, 7)
    margin = np.deg2rad(2.0)
    lower = arm_plant.GetPositionLowerLimits() + margin
    upper = arm_plant.GetPositionUpperLimits() - margin
    params.set_joint_position_limits((lower, upper))
    v_max = velocity_scale * arm_plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-v_max, v_max))
    params.set_nominal_joint_position(np.asarray(q_nominal, dtype=float))
    params.set_joint_centering_gain(joint_centering_gain * np.eye(7))
    return DifferentialInverseKinematicsIntegrator(
        arm_plant,
        arm_plant.GetFrameByName(GRIPPER_FRAME),
        period,
        params,
        log_only_when_result_state_changes=True,
    )
