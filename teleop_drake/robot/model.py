"""Where the Panda model comes from, and its names. Plain Python, no Drake: the reachability
checker and the collision filter read it too, and they also run where Drake is absent.

The model is example-robot-data's `panda_collision.urdf` (primitive collision shapes, real
inertias, DAE visuals), installed from PyPI; its `package://example-robot-data/...` URIs resolve
once its share folder is registered in Drake's PackageMap (see `robot.panda.add_panda`)."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = ["panda_finger_joint1", "panda_finger_joint2"]
FINGER_JOINT = FINGER_JOINTS[0]  # panda_finger_joint2 mimics it (a SAP coupler constraint)
FINGER_BODIES = ["panda_leftfinger", "panda_rightfinger"]
ARM_EFFORT_LIMITS = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
GRIPPER_FRAME = "panda_hand_tcp"  # G: between the fingertips; z approach, y closing axis
PACKAGE = "example-robot-data"


def example_robot_data_share() -> Path:
    """The folder that example-robot-data installs its package (package.xml, robots/) into."""
    dist = importlib.metadata.distribution(PACKAGE)
    return Path(dist.locate_file("cmeel.prefix/share/example-robot-data"))


def panda_urdf() -> Path:
    return example_robot_data_share() / "robots/panda_description/urdf/panda_collision.urdf"
