"""The types that cross systems: what an operator's buttons mean, which view is in front, what
the assistance offers (a `Suggestion`) and what the gripper holds (`Held`). Plain data, no Drake
systems, so every wing (operators, control, assistance, views, study) imports them from here and
none from another wing.
"""

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from teleop_drake.assist.pointing import RayHit


class Button(IntEnum):
    ASSIST = 0  # held: drive to the suggestion
    GRIPPER = 1  # press: toggle open/closed
    VIEW = 2  # press: swap workspace/wrist view (the control frame follows)
    HOME = 3  # press: return to the start posture


NUM_BUTTONS = len(Button)


# The `view` port's values: which camera is in front, and so which frame the operator's device
# axes are read in (the control frame follows the view).
WORKSPACE_VIEW, WRIST_VIEW = 0.0, 1.0

TABLE_ID = -1  # the box id of the table (blocks are 0..n-1)


@dataclass(frozen=True)
class Suggestion:
    """What the assistance offers. `R_WG`, `p_WG` are the suggested gripper pose (None if none)."""

    kind: str  # "none", "grasp" or "place"
    R_WG: np.ndarray | None = None
    p_WG: np.ndarray | None = None
    snapped: bool = False
    target_id: int = TABLE_ID  # the block the suggestion grasps
    hit: RayHit | None = None
    R_WA: np.ndarray | None = None  # the anchor
    p_WA: np.ndarray | None = None
    n_candidates: int = 0
    n_free: int = 0
    compute_ms: float = 0.0
    approach_W: np.ndarray | None = None  # direction of the final straight move (default: z_G)
    standoff: float = 0.10  # m before the suggestion along the approach, where the straight move starts
    R_WO: np.ndarray | None = None  # placements: the held object's pose there (for its ghost)
    p_WO: np.ndarray | None = None
    held_id: int = TABLE_ID  # placements: the block being placed
    q: np.ndarray | None = None  # the arm configuration found for it (reachability)
    reach_checks: int = 0  # inverse-kinematics checks this update made
    unreachable: bool = False  # collision-free candidates existed, but none was reachable

    @property
    def valid(self) -> bool:
        return self.kind != "none"


NO_SUGGESTION = Suggestion("none")


@dataclass(frozen=True)
class Held:
    """What the gripper holds: the block's box index, its pose in the gripper frame, and the facet
    (box axis and sign) that rested on the support when it was picked."""

    box: int
    R_GO: np.ndarray
    p_GO: np.ndarray
    facet_axis: int
    facet_sign: float
