"""Pose maths on plain numpy arrays (no Drake), for the parts that also run where Drake is absent
(the collision filter's benchmark on the GPU machine). `teleop_drake.se3` builds on it."""

import numpy as np

BETA = 0.15  # m; weight of rotation against translation in the pose distance (the paper's code)


def nearest_frame_with_z(z, R_ref) -> np.ndarray:
    """The rotation whose z axis is exactly `z` (normalised) that is nearest `R_ref` (smallest
    angle between them), as a 3x3 matrix.

    Among rotations x = cos(a) e1 + sin(a) e2, y = z x x about the fixed axis z (e1, e2 any basis
    of the plane normal to z), the angle to R_ref is smallest where tr(R_ref^T R) is largest, at
    a = atan2(e2.rx - e1.ry, e1.rx + e2.ry) with rx, ry the reference's x and y columns. Projecting
    only rx onto the plane (the original Gram-Schmidt step) gives the same answer when R_ref's z
    already points along z, but not in general: pointing obliquely, the exact form is nearer.
    """
    z = np.asarray(z, dtype=float)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - (helper @ z) * z
    e1 /= np.linalg.norm(e1)
    e2 = _cross(z, e1)
    R_ref = np.asarray(R_ref, dtype=float)
    rx, ry = R_ref[:, 0], R_ref[:, 1]
    a = np.arctan2(e2 @ rx - e1 @ ry, e1 @ rx + e2 @ ry)
    x = np.cos(a) * e1 + np.sin(a) * e2
    R = np.empty((3, 3))
    R[:, 0], R[:, 1], R[:, 2] = x, _cross(z, x), z
    return R


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors: np.cross costs ~25 us on one pair (axis handling), this ~2 us, and
    the grasp update calls it on every update."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])

