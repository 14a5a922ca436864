"""Boxes (blocks, table, hand parts) drawn in Meshcat once, for notebooks and figures that show
an algorithm's scene without building the whole diagram."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Rgba
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.clutter import COLORS

TABLE_RGBA = Rgba(0.55, 0.4, 0.25, 1.0)


def draw_boxes(meshcat, boxes, colors=None, path: str = "/scene") -> None:
    """Draws every box of `boxes` (an `assist.collision.types.Boxes`: centers, rotations,
    half_extents, ids) under `path`: box i in `colors[i]` (a name of
    `clutter.COLORS` or an Rgba), grey by default, the table (id -1) wooden."""
    for i in range(len(boxes)):
        if boxes.ids[i] < 0:
            rgba = TABLE_RGBA
        else:
            color = "grey" if colors is None else colors[i]
            rgba = color if isinstance(color, Rgba) else Rgba(*COLORS[color])
        name = f"{path}/box_{i}"
        meshcat.SetObject(name, Box(*(2 * np.asarray(boxes.half_extents[i]))), rgba)
        meshcat.SetTransform(name, RigidTransform(RotationMatrix(boxes.rotations[i]), boxes.centers[i]))
