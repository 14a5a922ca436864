"""SE(3) helpers on Drake's RigidTransform: exponential/log of rotations, geodesic interpolation,
bounded steps and the pose distance of the paper. Pure functions, no systems."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.frames import BETA, nearest_frame_with_z  # noqa: F401  (re-exported)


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


# Device axes (x right, y forward, z up) in the frame the operator looks through.
# A workspace camera straight behind the robot looking along +x_W: right = -y_W, forward = +x_W.
R_WD_WORKSPACE = RotationMatrix(np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
# Wrist camera looking along the approach axis z_G, image-up along x_G: right = +y_G,
# forward (push) = +z_G, up = +x_G.
R_GD_WRIST = RotationMatrix(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))


def workspace_device_rotation(camera_position, camera_target) -> RotationMatrix:
    """R_WD for a fixed camera: "forward" is the camera's viewing direction projected onto the
    table, "up" is world up, "right" completes the frame, so pushing the device away moves the
    gripper away from the viewer on screen whatever the camera's yaw."""
    forward = np.asarray(camera_target, float) - np.asarray(camera_position, float)
    forward[2] = 0.0
    if np.linalg.norm(forward) < 1e-9:  # looking straight down: keep the default orientation
        return R_WD_WORKSPACE
    forward /= np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(forward, up)
    return RotationMatrix(np.column_stack([right, forward, up]))
