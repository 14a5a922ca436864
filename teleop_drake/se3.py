"""SE(3) helpers on Drake's RigidTransform: exponential/log of rotations, geodesic interpolation,
bounded steps and the pose distance of the paper. Pure functions, no systems."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RotationMatrix

BETA = 0.15  # m; weight of rotation against translation in `pose_distance` (the paper's code)


def rotation_exp(w) -> RotationMatrix:
    """The rotation by angle |w| about w / |w|."""
    w = np.asarray(w, dtype=float)
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return RotationMatrix()
    return RotationMatrix(AngleAxis(angle, w / angle))


def rotation_log(R: RotationMatrix) -> np.ndarray:
    """The rotation vector w with rotation_exp(w) == R, |w| <= pi."""
    angle_axis = R.ToAngleAxis()
    return angle_axis.angle() * angle_axis.axis()


def interpolate(X_from: RigidTransform, X_to: RigidTransform, alpha: float) -> RigidTransform:
    """Goes `alpha` of the way from X_from to X_to: straight in position, along the geodesic in
    rotation (never entrywise on rotation matrices)."""
    p = X_from.translation() + alpha * (X_to.translation() - X_from.translation())
    R_from = X_from.rotation()
    w = rotation_log(R_from.inverse() @ X_to.rotation())
    return RigidTransform(R_from @ rotation_exp(alpha * w), p)


def step_toward(
    X_from: RigidTransform, X_to: RigidTransform, max_distance: float, max_angle: float
) -> RigidTransform:
    """Moves from X_from toward X_to by at most max_distance (m) and max_angle (rad); the position
    and rotation parts each take the largest step within their bound."""
    dp = X_to.translation() - X_from.translation()
    distance = float(np.linalg.norm(dp))
    if distance > max_distance:
        dp *= max_distance / distance
    R_from = X_from.rotation()
    w = rotation_log(R_from.inverse() @ X_to.rotation())
    angle = float(np.linalg.norm(w))
    if angle > max_angle:
        w *= max_angle / angle
    return RigidTransform(R_from @ rotation_exp(w), X_from.translation() + dp)


def angle_between(R_a: RotationMatrix, R_b: RotationMatrix) -> float:
    return float(np.linalg.norm(rotation_log(R_a.inverse() @ R_b)))


def pose_distance(X: RigidTransform, Y: RigidTransform, beta: float = BETA) -> float:
    """d(X, Y)^2 = |p_X - p_Y|^2 + 2 beta^2 (1 - tr(R_Y^T R_X) / 3)."""
    dp = X.translation() - Y.translation()
    trace = float(np.trace(Y.rotation().matrix().T @ X.rotation().matrix()))
    return float(np.sqrt(dp @ dp + 2 * beta**2 * max(0.0, 1 - trace / 3)))


def pose_to_vector(X: RigidTransform) -> np.ndarray:
    """[p (3), quaternion wxyz (4)], the layout poses take in discrete state."""
    return np.concatenate([X.translation(), X.rotation().ToQuaternion().wxyz()])


def vector_to_pose(v) -> RigidTransform:
    q = np.asarray(v[3:7], dtype=float)
    return RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(v[:3], dtype=float))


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
    e2 = np.cross(z, e1)
    R_ref = np.asarray(R_ref, dtype=float)
    rx, ry = R_ref[:, 0], R_ref[:, 1]
    a = np.arctan2(e2 @ rx - e1 @ ry, e1 @ rx + e2 @ ry)
    x = np.cos(a) * e1 + np.sin(a) * e2
    return np.column_stack([x, np.cross(z, x), z])

