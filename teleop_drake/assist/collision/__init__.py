"""Collision filtering of candidate gripper poses against the scene's boxes.

Shared types (this module) and the geometry of the open Panda hand (`hand.py`); the filters:
`reference.py` (numpy float64, the specification), `warp_filter.py` (Warp kernels, cpu and cuda),
`original_trimesh.py` (the paper's original method, for the benchmark).
"""

from teleop_drake.assist.collision.types import Boxes, CandidatePoses

__all__ = ["Boxes", "CandidatePoses", "make_collision_filter"]


def make_collision_filter(device: str):
    """The Warp collision filter on `device` ("auto": cuda when available, else cpu). Imported
    here on demand, so this package's types load without Warp."""
    from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter

    return WarpCollisionFilter(None if device == "auto" else device)
