"""Plain-array types that the collision filters share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleop_drake.messages import TABLE_ID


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


def blocks_and_table(centers, rotations, half_extents, table_size, table_center_xy) -> Boxes:
    """Scene boxes: block i (id i) with centre `centers[i]`, rotation `rotations[i]` and half
    extents `half_extents[i]`, then the table (id TABLE_ID), a level box of full extents
    `table_size` with its top face at z = 0 over `table_center_xy`."""
    table_half = np.asarray(table_size, float) / 2
    n = len(centers)
    return Boxes(
        np.vstack([np.reshape(centers, (n, 3)), [*table_center_xy, -table_half[2]]]).astype(float),
        np.concatenate([np.reshape(rotations, (n, 3, 3)), np.eye(3)[None]]).astype(float),
        np.vstack([np.reshape(half_extents, (n, 3)), table_half]).astype(float),
        np.append(np.arange(n), TABLE_ID).astype(int),
    )


def scene_boxes(blocks, table_size, table_center_xy) -> Boxes:
    """Scene boxes from `teleop_drake.station.BlockSpec`s (id = block index) and the table (id -1),
    as `blocks_and_table`."""
    return blocks_and_table([b.X_WB.translation() for b in blocks],
                            [b.X_WB.rotation().matrix() for b in blocks],
                            [np.asarray(b.size) / 2 for b in blocks], table_size, table_center_xy)
