"""The paper's original collision filter, re-implemented in Warp as the benchmark baseline.

The open hand is 36 triangles (3 boxes x 12), the scene (blocks and table, a `Boxes`) one triangle
mesh with a BVH. One thread per candidate pose moves the 36 triangles to the pose, asks the BVH for
the scene triangles whose bounding boxes overlap each hand triangle's (`mesh_query_aabb`) and tests
each pair exactly (`intersect_tri_tri`, single precision, as the original). A candidate collides if
any pair of triangles intersects.

Known flaw, kept on purpose: only surfaces are tested, so full containment is missed. A hand box
entirely inside a block (or a small block entirely inside the palm box) has no intersecting triangle
pair and is reported free. The exact box filters (`reference.py`, `warp_filter.py`) catch it.

A second inherited error, conservative: Warp's Moeller test zeroes a vertex's distance to the other
triangle's plane below 1e-6 in units of twice that triangle's area (m^3), about 1 mm for the hand's
centimetre triangles. A block edge that passes within ~1 mm of a hand face counts as touching, so a
few candidates next to blocks are reported colliding though they are free (in the default scene up
to 1.5 % of the pattern around one task block, 0.4 % over bench/filter_stage.py's anchors; none
when the whole scene is scaled up tenfold).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from teleop_drake.assist.collision.types import Boxes, CandidatePoses

# Corner k of a box has sign +1 on axis a where bit (2 - a) of k is set: k = 4 bx + 2 by + bz.
_SIGNS = np.array([[1 if k & (4 >> a) else -1 for a in range(3)] for k in range(8)], dtype=float)
# Two triangles per face, wound so that their normals point out of the box (-x, +x, -y, +y, -z, +z).
BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], dtype=np.int32)


def box_corners(center, R, half) -> np.ndarray:
    """The 8 corners (8, 3) of the box with centre `center`, rotation `R` (columns = box axes) and
    half extents `half`."""
    return np.asarray(center) + (_SIGNS * np.asarray(half)) @ np.asarray(R).T


def box_triangles(center, R, half) -> np.ndarray:
    """The 12 surface triangles (12, 3, 3) of a box, wound outward."""
    return box_corners(center, R, half)[BOX_FACES]


def boxes_mesh_arrays(boxes: Boxes) -> tuple[np.ndarray, np.ndarray]:
    """Points (8 m, 3) and triangle indices (12 m, 3) of all the boxes' surfaces."""
    points = np.concatenate([box_corners(c, R, h) for c, R, h in
                             zip(boxes.centers, boxes.rotations, boxes.half_extents)]).reshape(-1, 3)
    indices = (BOX_FACES[None] + 8 * np.arange(len(boxes))[:, None, None]).reshape(-1, 3)
    return points, indices


@wp.kernel
def _collide_kernel(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), indices: wp.array(dtype=wp.int32),
                    hand: wp.array(dtype=wp.vec3), rotations: wp.array(dtype=wp.mat33),
                    positions: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    R = rotations[i]
    p = positions[i]
    for t in range(hand.shape[0] // 3):
        a = R * hand[3 * t] + p
        b = R * hand[3 * t + 1] + p
        c = R * hand[3 * t + 2] + p
        query = wp.mesh_query_aabb(mesh, wp.min(wp.min(a, b), c), wp.max(wp.max(a, b), c))
        for f in query:
            u0 = points[indices[3 * f]]
            u1 = points[indices[3 * f + 1]]
            u2 = points[indices[3 * f + 2]]
            if wp.intersect_tri_tri(a, b, c, u0, u1, u2) != 0:
                out[i] = 1
                return
    out[i] = 0


class TrimeshCollisionFilter:
    """`set_scene(scene)` once per scene change, then `collides(candidates, hand)` per update.
    Device arrays (mesh, hand triangles, candidate buffers) are kept and reused between calls."""

    def __init__(self, device: str | None = None):
        self.device = device or ("cuda" if wp.is_cuda_available() else "cpu")
        self._mesh: wp.Mesh | None = None
        self._hand_key: bytes | None = None
        self._hand = None
        self._capacity = 0

    def set_scene(self, scene: Boxes) -> None:
        """Triangulates `scene` into the mesh: refits the BVH when the box count is unchanged,
        otherwise builds a new mesh."""
        points, indices = boxes_mesh_arrays(scene)
        points = points.astype(np.float32)
        if self._mesh is not None and self._mesh.points.shape[0] == len(points):
            self._mesh.points.assign(points)
            self._mesh.refit()
            return
        self._mesh = wp.Mesh(points=wp.array(points, dtype=wp.vec3, device=self.device),
                             indices=wp.array(indices.ravel(), dtype=wp.int32, device=self.device))

    def _upload_hand(self, hand: Boxes) -> None:
        key = np.concatenate([hand.centers.ravel(), hand.rotations.ravel(), hand.half_extents.ravel()])
        key = key.tobytes()
        if key != self._hand_key:
            triangles = np.concatenate([box_triangles(c, R, h) for c, R, h in
                                        zip(hand.centers, hand.rotations, hand.half_extents)])
            self._hand = wp.array(triangles.reshape(-1, 3).astype(np.float32), dtype=wp.vec3,
                                  device=self.device)
            self._hand_key = key

    def _reserve(self, n: int) -> None:
        if n > self._capacity:
            self._capacity = max(n, 2 * self._capacity)
            self._rotations = wp.empty(self._capacity, dtype=wp.mat33, device=self.device)
            self._positions = wp.empty(self._capacity, dtype=wp.vec3, device=self.device)
            self._out = wp.empty(self._capacity, dtype=wp.int32, device=self.device)

    def collides(self, candidates: CandidatePoses, hand: Boxes) -> np.ndarray:
        """Bool (n,): does the hand (boxes in the gripper frame) at candidate pose X_WC touch the
        scene's surfaces? Containment is missed (see the module docstring)."""
        if self._mesh is None:
            raise RuntimeError("call set_scene() before collides()")
        n = len(candidates)
        if n == 0:
            return np.zeros(0, dtype=bool)
        self._upload_hand(hand)
        self._reserve(n)
        rotations, positions = self._rotations[:n], self._positions[:n]
        rotations.assign(np.ascontiguousarray(candidates.rotations, dtype=np.float32))
        positions.assign(np.ascontiguousarray(candidates.positions, dtype=np.float32))
        out = self._out[:n]
        wp.launch(_collide_kernel, dim=n, device=self.device,
                  inputs=[self._mesh.id, self._mesh.points, self._mesh.indices, self._hand,
                          rotations, positions, out])
        return out.numpy().astype(bool)
