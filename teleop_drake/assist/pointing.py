"""Pointing: a ray from the gripper along its approach axis, cast against the scene's boxes."""

from __future__ import annotations

import numpy as np

from teleop_drake.assist.collision.types import Boxes
from teleop_drake.messages import RayHit  # defined there: a Suggestion's diagnostics carry one


def cast_ray(p_WO, direction_W, scene: Boxes, ignore_ids=(), max_distance: float = 3.0):
    """The first box face the ray p_WO + t * direction (t >= 0) enters, or None.

    The slab method in each box's frame: exact for every face of every rotated box. Boxes that
    contain the ray's origin are skipped (the ray starts inside them, so no face is "pointed at"),
    as are boxes whose id is in `ignore_ids` (e.g. the held object). Ties between boxes go to the
    lower index."""
    d_W = np.asarray(direction_W, dtype=float)
    d_W = d_W / np.linalg.norm(d_W)
    # Ray in every box frame at once: o_B = R^T (o - c), d_B = R^T d.
    o_B = np.einsum("kji,kj->ki", scene.rotations, np.asarray(p_WO, float) - scene.centers)
    d_B = np.einsum("kji,j->ki", scene.rotations, d_W)
    h = scene.half_extents
    # A tiny component overflows 1/d to inf like a zero one; the parallel test below handles both.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1.0 / d_B
        t1, t2 = (-h - o_B) * inv, (h - o_B) * inv
    # Axes parallel to the ray: inside the slab = any t, outside = never.
    parallel = np.abs(d_B) < 1e-12
    inside_slab = np.abs(o_B) <= h
    t_near_axis = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    t_far_axis = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    t_near = t_near_axis.max(axis=1)
    t_far = t_far_axis.min(axis=1)
    entering = (t_near <= t_far) & (t_near >= 0.0) & (t_near <= max_distance)
    if len(ignore_ids):
        entering &= ~np.isin(scene.ids, list(ignore_ids))
    if not np.any(entering):
        return None
    k = int(np.flatnonzero(entering)[np.argmin(t_near[entering])])
    axis = int(np.argmax(t_near_axis[k]))
    n_B = np.zeros(3)
    n_B[axis] = -np.sign(d_B[k, axis])  # the entered face looks back at the ray
    t = float(t_near[k])
    return RayHit(t, np.asarray(p_WO, float) + t * d_W, scene.rotations[k] @ n_B, k,
                  int(scene.ids[k]))
