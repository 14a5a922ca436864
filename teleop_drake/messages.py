"""The types that cross systems: what an operator's buttons mean, which view is in front, what
the assistance offers (a `Suggestion`, among its diagnostics the `RayHit` it pointed at) and what
the gripper holds (`Held`). Plain data, no Drake systems, so every wing (operators, control,
assistance, views, study) imports them from here and none from another wing.
"""

from dataclasses import dataclass
from enum import IntEnum, StrEnum

import numpy as np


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
class RayHit:
    """Where the pointing ray (from the gripper along its approach axis) enters a scene box."""

    distance: float  # along the ray, m
    p_WT: np.ndarray  # the hit point
    n_W: np.ndarray  # outward unit normal of the face hit
    box: int  # index into the scene's boxes
    box_id: int  # the box's id (block index, TABLE_ID for the table)


class SuggestionKind(StrEnum):
    """What a suggestion offers. A StrEnum, so `suggestion.kind == "grasp"` holds."""

    NONE = "none"
    GRASP = "grasp"
    PLACE = "place"


@dataclass(frozen=True)
class SuggestionDiagnostics:
    """How an update came to its suggestion, for the views, logs and benchmarks; nothing that
    drives the arm. The work (reach_checks, ik_calls, compute_ms) is this update's own; an offer
    kept from the last update (pointing just past a block) keeps the rest from the update that
    made it."""

    hit: RayHit | None = None  # the pointing ray's hit (explicit planners)
    R_WA: np.ndarray | None = None  # the anchor the candidates were placed around
    p_WA: np.ndarray | None = None
    n_candidates: int = 0  # candidates (or goals) checked for collision
    n_free: int = 0  # of those, collision-free (and, placements, supported)
    n_near: int = 0  # scene boxes the collision filter's broad phase kept
    compute_ms: float = 0.0  # the update's wall time
    reach_checks: int = 0  # poses checked for reachability (each with its standoff)
    ik_calls: int = 0  # inverse-kinematics solves those checks made
    unreachable: bool = False  # collision-free candidates existed, but none was reachable


@dataclass(frozen=True)
class Suggestion:
    """What the assistance offers: the gripper pose `R_WG`, `p_WG` (None when `kind` is none), the
    block it grasps or the support it places on, and how assist drives there. Construct it with
    keywords."""

    kind: SuggestionKind = SuggestionKind.NONE
    R_WG: np.ndarray | None = None
    p_WG: np.ndarray | None = None
    snapped: bool = False  # an axis-aligned snap pose, not a pattern candidate
    target_id: int = TABLE_ID  # the block the suggestion grasps, or the support it places on
    approach_W: np.ndarray | None = None  # direction of the final straight move (default: z_G)
    standoff: float = 0.10  # m before the suggestion along the approach, where the straight move starts
    R_WO: np.ndarray | None = None  # placements: the held object's pose there (for its ghost)
    p_WO: np.ndarray | None = None
    held_id: int = TABLE_ID  # placements: the block being placed
    q: np.ndarray | None = None  # the arm configuration found for it (reachability)
    diagnostics: SuggestionDiagnostics = SuggestionDiagnostics()

    def __post_init__(self):
        # A plain string is accepted (and checked): "grasp" becomes SuggestionKind.GRASP.
        if self.kind not in SuggestionKind.__members__.values():
            raise ValueError(f"Suggestion kind {self.kind!r} is none of "
                             f"{[k.value for k in SuggestionKind]}: pass one of those, or a SuggestionKind")
        object.__setattr__(self, "kind", SuggestionKind(self.kind))

    @property
    def X_WG(self):
        """The suggested gripper pose as a RigidTransform (only for a valid suggestion). Drake is
        imported here, not with the module: the planners and their benchmark also run where
        Drake is absent (the GPU machine)."""
        from pydrake.math import RigidTransform, RotationMatrix

        return RigidTransform(RotationMatrix(self.R_WG), self.p_WG)

    @property
    def valid(self) -> bool:
        return self.kind != SuggestionKind.NONE


NO_SUGGESTION = Suggestion()


@dataclass(frozen=True)
class Held:
    """What the gripper holds: the block's box index, its pose in the gripper frame, and the facet
    (box axis and sign) that rested on the support when it was picked."""

    box: int
    R_GO: np.ndarray
    p_GO: np.ndarray
    facet_axis: int
    facet_sign: float
