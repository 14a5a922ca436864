"""The Panda in Drake, parsed from one model file (`robot.model.panda_urdf`) for every use: the
simulated robot of the station and the arm-only kinematic plant of the differential IK."""

from __future__ import annotations

import logging
from contextlib import contextmanager

from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.robot.model import FINGER_JOINTS, PACKAGE, example_robot_data_share, panda_urdf


@contextmanager
def quiet_drake_parser():
    """The URDF's <safety_controller> tags are ignored by Drake with one warning each; hide them."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def add_panda(plant: MultibodyPlant):
    """Parses the Panda into `plant` and welds its base to the world origin. Returns the instance."""
    parser = Parser(plant)
    parser.package_map().Add(PACKAGE, str(example_robot_data_share()))
    with quiet_drake_parser():
        (panda,) = parser.AddModels(str(panda_urdf()))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", panda))
    return panda


def make_arm_plant() -> MultibodyPlant:
    """A continuous MultibodyPlant of the Panda with its fingers welded shut at zero: 7 positions,
    the arm's, for the differential IK; the gripper frame G (panda_hand_tcp) sits on the hand.

    The same model as the station's; only the finger joints (one mimicking the other through a
    coupler constraint) are replaced by welds before the plant is finalised."""
    plant = MultibodyPlant(time_step=0.0)
    add_panda(plant)
    for constraint in plant.GetConstraintIds():  # the finger mimic; RemoveJoint needs none
        plant.RemoveConstraint(constraint)
    for name in FINGER_JOINTS:
        joint = plant.GetJointByName(name)
        parent, child = joint.frame_on_parent(), joint.frame_on_child()
        plant.RemoveJoint(joint)
        plant.WeldFrames(parent, child, RigidTransform())
    plant.Finalize()
    assert plant.num_positions() == 7
    return plant
