"""The local candidate pattern: small transforms X_AC applied to an anchor pose, X_WC = X_WA X_AC.

The pattern is a product of rotations about the approach axis (yaw), approach tilts, in-plane
offsets on a hexagonal pattern, and depths along the approach axis. Its defaults give the paper's
7125 candidates in a 2 cm diameter, 1 cm thick disc: 15 yaws x 5 tilts x 19 offsets x 5 depths.
Candidates share only (yaws x tilts) distinct rotations, which the collision kernels exploit.
"""

# No `from __future__ import annotations`: yaml_load_typed reads the config field types at run time.

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PatternConfig:
    # Yaw about the approach axis: `yaw_count` values evenly over [-yaw_range, +yaw_range); the
    # hand is symmetric under a half turn, so +-90 degrees covers every finger orientation.
    yaw_count: int = field(default=15, metadata={"range": "[1, 360]"})
    yaw_range_deg: float = field(default=90.0, metadata={"range": "[0, 180] deg"})
    # Tilts of the approach axis: the axis itself plus `tilt_azimuths` directions on each cone.
    tilt_cones_deg: list[float] = field(default_factory=lambda: [8.0], metadata={"range": "[0, 90) deg"})
    tilt_azimuths: int = field(default=4, metadata={"range": "[1, 64]"})
    # In-plane offsets: the centre plus hexagonal rings (6 k points at radius r_k).
    ring_radii: list[float] = field(default_factory=lambda: [0.005, 0.010],
                                    metadata={"range": "(0, 0.05] m"})
    # Depths along the approach axis (positive = deeper, toward the surface).
    depths: list[float] = field(default_factory=lambda: [-0.005, -0.0025, 0.0, 0.0025, 0.005],
                                metadata={"range": "[-0.05, 0.05] m"})


@dataclass(frozen=True)
class CandidatePattern:
    """X_AC for candidate i is (rotations[rotation_index[i]], positions[i])."""

    rotations: np.ndarray  # (k, 3, 3) distinct R_AC
    rotation_index: np.ndarray  # (n,) int32
    positions: np.ndarray  # (n, 3) p_AC

    def __len__(self) -> int:
        return len(self.positions)

    def rotations_per_candidate(self) -> np.ndarray:
        return self.rotations[self.rotation_index]


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _tilt(cone: float, azimuth: float) -> np.ndarray:
    """Rotation that tilts the z axis by `cone` toward the in-plane direction `azimuth`."""
    axis = np.array([-np.sin(azimuth), np.cos(azimuth), 0.0])  # perpendicular to the tilt direction
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(cone) * K + (1 - np.cos(cone)) * K @ K


def hexagonal_offsets(ring_radii) -> np.ndarray:
    points = [np.zeros(2)]
    for k, r in enumerate(ring_radii, start=1):
        for j in range(6 * k):  # a hexagonal ring k has 6k points; place them on the circle
            a = 2 * np.pi * j / (6 * k)
            points.append(r * np.array([np.cos(a), np.sin(a)]))
    return np.array(points)


def make_pattern(config: PatternConfig | None = None) -> CandidatePattern:
    config = config or PatternConfig()
    # Centred on 0 (included when the count is odd), evenly spaced over the half turn.
    yaw_step = 2 * np.deg2rad(config.yaw_range_deg) / config.yaw_count
    yaws = yaw_step * (np.arange(config.yaw_count) - (config.yaw_count - 1) / 2)
    # Yaw 0 first so that ties in selection prefer the anchor's own rotation.
    yaws = yaws[np.argsort(np.abs(yaws), kind="stable")]
    tilts = [np.eye(3)] + [
        _tilt(np.deg2rad(cone), 2 * np.pi * j / config.tilt_azimuths)
        for cone in config.tilt_cones_deg
        for j in range(config.tilt_azimuths)
    ]
    rotations = np.array([tilt @ _rot_z(yaw) for yaw in yaws for tilt in tilts])
    offsets = hexagonal_offsets(config.ring_radii)
    depths = np.asarray(config.depths, dtype=float)
    depths = depths[np.argsort(np.abs(depths), kind="stable")]
    in_plane = np.repeat(offsets, len(depths), axis=0)
    along = np.tile(depths, len(offsets))
    p_AC = np.column_stack([in_plane, along])  # (offsets x depths, 3)
    rotation_index = np.repeat(np.arange(len(rotations), dtype=np.int32), len(p_AC))
    positions = np.tile(p_AC, (len(rotations), 1))
    return CandidatePattern(rotations, rotation_index, positions)


def apply_pattern(R_WA: np.ndarray, p_WA: np.ndarray, pattern: CandidatePattern):
    """World poses of all candidates: (R_WC (n, 3, 3), p_WC (n, 3))."""
    R_WC = np.einsum("ij,kjl->kil", R_WA, pattern.rotations)[pattern.rotation_index]
    p_WC = p_WA + pattern.positions @ R_WA.T
    return R_WC, p_WC
