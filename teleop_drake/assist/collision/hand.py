"""The open Panda hand as boxes in the gripper frame G (z approach, y closing axis), sized from the
same collision-mesh fits that the simulation uses (`teleop_drake.robot.geometry`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleop_drake.assist.collision.types import Boxes
from teleop_drake.robot.geometry import FINGER_BOX_SIZE, HAND_BOX_SIZE, P_HAND_BOX, Z_HF, Z_HG

FINGER_REACH_Z = 0.054  # the finger extends from its frame to z = 0.054 (finger.stl: 0.0538)
FINGER_OUTER_Y = 0.0265  # from the pad surface (y = 0) to the finger's outside
PALM, LEFT_FINGER, RIGHT_FINGER = 0, 1, 2


def panda_hand_boxes(finger_opening: float, margin: float = 0.0) -> Boxes:
    """Palm and two fingers (pads included) at `finger_opening` per finger (0 closed, 0.04 open),
    each grown by `margin` on every side. ids: 0 palm, 1 left finger (+y), 2 right finger (-y)."""
    palm_half = np.array(HAND_BOX_SIZE) / 2
    palm_center = np.array(P_HAND_BOX) - [0.0, 0.0, Z_HG]
    finger_half = np.array([FINGER_BOX_SIZE[0] / 2, FINGER_OUTER_Y / 2, FINGER_REACH_Z / 2])
    z_finger = Z_HF - Z_HG + FINGER_REACH_Z / 2
    y_finger = finger_opening + FINGER_OUTER_Y / 2
    centers = np.array([palm_center, [0.0, y_finger, z_finger], [0.0, -y_finger, z_finger]])
    half = np.array([palm_half, finger_half, finger_half]) + margin
    return Boxes(centers, np.repeat(np.eye(3)[None], 3, axis=0), half, np.array([0, 1, 2]))


def swept_back(hand: Boxes, standoff: float) -> Boxes:
    """The hand swept back along -z_G by `standoff`: each box (all aligned with G) is stretched
    backward, which is exactly the volume the hand passes through on a straight approach."""
    centers = hand.centers - [0.0, 0.0, standoff / 2]
    half = hand.half_extents + [0.0, 0.0, standoff / 2]
    return Boxes(centers, hand.rotations, half, hand.ids)


@dataclass(frozen=True)
class SweptBoxes(Boxes):
    """Boxes swept along `sweep` (3,), a translation in their parent frame: they stand for every
    translation of themselves by s sweep, s in [0, 1], the volume a straight move passes through.
    Unlike `swept_back`, exact along any direction, not only along the boxes' axes (the filters test
    the swept polytope itself; see collision/reference.py)."""

    sweep: np.ndarray = None

    def __post_init__(self):
        super().__post_init__()
        if self.sweep is None or np.shape(self.sweep) != (3,):
            raise ValueError(f"SweptBoxes needs a sweep of shape (3,), got {self.sweep!r}: pass the "
                             "translation the boxes move along, in their parent frame")


def sweep_of(boxes: Boxes) -> np.ndarray | None:
    """The sweep of `boxes` if they are SweptBoxes, else None (boxes that stay put)."""
    return boxes.sweep if isinstance(boxes, SweptBoxes) else None
