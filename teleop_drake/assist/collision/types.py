"""Plain-array types that the collision filters share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Boxes:
    """Oriented boxes: box i has centre `centers[i]`, rotation `rotations[i]` (columns = box axes,
    expressed in the parent frame) and half extents `half_extents[i]`. `ids[i]` names what the box
    belongs to (a block's index, or -1 for the table), so callers can ignore some boxes."""

    centers: np.ndarray  # (m, 3)
    rotations: np.ndarray  # (m, 3, 3)
    half_extents: np.ndarray  # (m, 3)
    ids: np.ndarray  # (m,) int

    def __post_init__(self):
        m = len(self.centers)
        assert self.centers.shape == (m, 3) and self.half_extents.shape == (m, 3)
        assert self.rotations.shape == (m, 3, 3) and self.ids.shape == (m,)

    def __len__(self) -> int:
        return len(self.centers)

    def select(self, mask) -> Boxes:
        mask = np.asarray(mask)
        return Boxes(self.centers[mask], self.rotations[mask], self.half_extents[mask], self.ids[mask])


@dataclass(frozen=True)
class CandidatePoses:
    """n candidate gripper poses X_WC, as rotations (n, 3, 3) and positions (n, 3)."""

    rotations: np.ndarray
    positions: np.ndarray

    def __len__(self) -> int:
        return len(self.positions)


@dataclass(frozen=True)
class SnapSet:
    """Poses fixed to a scene box, as `grasp.snap_grasps` builds them: rotations R_BS (s, 3, 3) in
    the box frame, each `depth` inside the face its z axis enters. One is offered instead of the
    best candidate when within pose distance `distance` (weight `beta`) of it and free."""

    R_BS: np.ndarray
    depth: float
    beta: float
    distance: float


@dataclass(frozen=True)
class PatternSelection:
    """What `select_pattern` found: the best free candidate's index (None: none free), the free
    count, the near count of the broad phase, the chosen snap pose's index (None: none)."""

    best: int | None
    n_free: int
    n_near: int
    snap: int | None


def scene_boxes(blocks, table_size, table_center_xy) -> Boxes:
    """Scene boxes from `teleop_drake.station.BlockSpec`s (id = block index) and the table (id -1),
    a box of full extents `table_size` with its top face at z = 0."""
    size_z = table_size[2]
    centers = [np.asarray(b.X_WB.translation()) for b in blocks] + [[*table_center_xy, -size_z / 2]]
    rotations = [b.X_WB.rotation().matrix() for b in blocks] + [np.eye(3)]
    half = [np.asarray(b.size) / 2 for b in blocks] + [np.asarray(table_size) / 2]
    ids = list(range(len(blocks))) + [-1]
    return Boxes(
        np.array(centers, dtype=float),
        np.array(rotations, dtype=float),
        np.array(half, dtype=float),
        np.array(ids, dtype=int),
    )
