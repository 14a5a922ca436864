"""Reachability of gripper poses: analytic Panda IK within joint limits, then arm collision checks.

    X_WG -> frankik IK on a grid of q7 values (up to 4 branches each) -> solutions within limits
         -> sorted by weighted joint distance to the seed -> the first that reproduces X_WG and
            is free of arm-scene and self-collision, or None

Frames. G is panda_hand_tcp. `frankik.fk(q)` returns X_WG itself (Drake agrees to 1e-15), but
`frankik.ik` expects the *flange* pose X_WF, F = panda_link8: X_WF = X_WG X_GF with
X_GF = RotZ(+pi/4) Tz(-0.1034) (the URDF's link8 -> hand RotZ(-pi/4), hand -> tcp Tz(0.1034),
inverted). Given X_WG instead, `ik` silently returns solutions for another pose.

frankik's solver (He & Liu 2021) has two gaps:
- it returns only the bent-elbow branch q4 <= -0.467 rad. At q4 = -0.467 the elbow's two 0.0825 m
  offsets line up and the shoulder-wrist distance is maximal; each straighter elbow q4 in
  (-0.467, -0.105) has a twin q4' = -0.934 - q4 at the same distance, which is returned. So the
  reachable workspace is not reduced, only the choice of solutions;
- near the shoulder singularity (|q2| < ~3e-3) it snaps q2 to 0 and misses the pose by up to 3 mm.
Every solution we return is therefore checked by forward kinematics against the requested pose.

Collision model: the URDF's collision shapes. Each cylinder with its end spheres is a capsule
(link5 and link7 have two). In franka_ros these capsules are placed so that their union, not each
link's own, covers the arm: e.g. link3's capsule lies on joint 3's axis and covers link2's upper arm.
The link collision meshes of links 2..7 lie at least 6 mm (link7) to 32 mm inside the union of the
capsules of links 2..7 (checked in tests/test_reach.py), and the capsules, radius 4.5 to 9 cm,
reach 1.5 to 3.3 cm beyond the meshes sideways: the check is conservative by that much.
- Arm-scene: the capsules of links 2..7 against every scene box (blocks and table). Each capsule is
  covered by spheres along its axis whose union contains it and lies within `tolerance` (2 mm)
  outside it; sphere-box tests are exact (the distance from the centre to the box). A capsule's
  bounding sphere against each box first keeps the pairs worth testing. Link0 and link1 are not
  checked: they never move (link1's capsule lies on the joint-1 axis), so a box touching them would
  make every pose "unreachable" without saying anything about the pose; they rest on the table by
  design. The hand's capsule is checked only with `check_hand`: the grasp and placement filters
  already check the exact hand boxes along the whole approach corridor, and the coarse capsule would
  reject grasps they rightly accept. The fingers are not modelled here for the same reason.
- Self: exact capsule-capsule distances between links at least three apart in the chain (closer
  ones overlap by design in these shapes), link0 and link1 included: the wrist folding into the base.
Link poses come from a batched numpy forward kinematics of the URDF chain, checked against Drake's:
all candidate solutions in one pass (8 configurations: 25 us, against 170 us for Drake's FK through
Python, which is no faster for a single one: 21 us against 19 us; bench/reach.py).
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import frankik
import numpy as np

from teleop_drake.assist.collision.types import Boxes

HAND = 8  # link frame indices: 0 = link0 (the world), 1..7 = links, 8 = hand, 9 = G
SCENE_LINKS = (2, 3, 4, 5, 6, 7)  # checked against the scene; see the module docstring
# X_GF: the flange (panda_link8, the frame frankik's IK takes) in G = panda_hand_tcp.
X_GF = np.array([[np.sqrt(0.5), -np.sqrt(0.5), 0.0, 0.0],
                 [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0],
                 [0.0, 0.0, 1.0, -0.1034],
                 [0.0, 0.0, 0.0, 1.0]])


def _transform(origin) -> np.ndarray:
    """The 4x4 pose of a URDF <origin> (rpy: fixed-axis roll, pitch, yaw)."""
    X = np.eye(4)
    if origin is None:
        return X
    r, p, y = (float(v) for v in origin.get("rpy", "0 0 0").split())
    X[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    X[:3, :3] = (np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
                 @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
                 @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]))
    return X


def segment_distances(a1, b1, a2, b2) -> np.ndarray:
    """Distances between segments a1b1 and a2b2 (arrays of points (..., 3)); Ericson's closest
    points of two segments, vectorised, zero-length segments allowed (t = 0 then, hence `t <= 0`)."""
    d1, d2, r = b1 - a1, b2 - a2, a1 - a2
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    b, c, f = np.sum(d1 * d2, -1), np.sum(d1 * r, -1), np.sum(d2 * r, -1)
    a_, e_ = np.maximum(a, 1e-12), np.maximum(e, 1e-12)
    denom = a * e - b * b
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.maximum(denom, 1e-12), 0, 1), 0.0)
    t = (b * s + f) / e_
    s = np.where(t <= 0, np.clip(-c / a_, 0, 1), np.where(t > 1, np.clip((b - c) / a_, 0, 1), s))
    t = np.clip(t, 0, 1)
    return np.linalg.norm(r + d1 * s[..., None] - d2 * t[..., None], axis=-1)


def _link_capsules(link) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """A URDF link's collision shapes as capsules (a, b, r) in the link frame: each cylinder with
    its radius; spheres are dropped where a capsule holds them (the URDF caps each cylinder with
    two), else kept as zero-length capsules."""
    capsules, spheres = [], []
    for collision in link.findall("collision"):
        X = _transform(collision.find("origin"))
        geometry = collision.find("geometry")
        if (cylinder := geometry.find("cylinder")) is not None:
            half = 0.5 * float(cylinder.get("length"))
            capsules.append((X[:3, 3] - half * X[:3, 2], X[:3, 3] + half * X[:3, 2],
                             float(cylinder.get("radius"))))
        elif (sphere := geometry.find("sphere")) is not None:
            spheres.append((X[:3, 3], float(sphere.get("radius"))))
    for p, r in spheres:  # the URDF's caps miss the cylinder ends by < 0.1 mm (rpy 1.57 for pi/2)
        if not any(segment_distances(p, p, a, b) + r <= rc + 1e-4 for a, b, rc in capsules):
            capsules.append((p, p, r))
    return capsules


def _capsule_spheres(a, b, r, tolerance) -> tuple[np.ndarray, np.ndarray]:
    """Spheres along segment ab whose union contains the capsule (a, b, r) and lies within
    `tolerance` outside it: spacing s, radius sqrt(r^2 + (s/2)^2) <= r + tolerance."""
    length = float(np.linalg.norm(b - a))
    n = int(np.ceil(length / (2 * np.sqrt((r + tolerance) ** 2 - r**2)))) + 1
    spacing = length / (n - 1)
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a), np.full(n, np.hypot(r, spacing / 2))


@dataclass(frozen=True)
class ArmModel:
    """The Panda arm's kinematic chain and collision capsules, read from the URDF.

    Link frames are numbered 0 (link0 = world) .. 7, 8 (hand), 9 (G). `joint_origins[i]` is joint
    i+1's frame in its parent link (every joint turns about its z axis); `X_7H`, `X_7G` the hand and G
    in link7. Capsule j lies on segment `cap_a[j]` `cap_b[j]` of link `cap_links[j]`, radius
    `cap_r[j]`; spheres `sphere_centers` (radii `sphere_radii`, in the link of their capsule
    `sphere_capsule`) cover it."""

    joint_origins: np.ndarray  # (7, 4, 4)
    X_7H: np.ndarray
    X_7G: np.ndarray
    lower: np.ndarray  # (7,) the URDF's joint limits
    upper: np.ndarray
    cap_links: np.ndarray  # (C,)
    cap_a: np.ndarray  # (C, 3)
    cap_b: np.ndarray
    cap_r: np.ndarray
    cap_bound: np.ndarray  # (C,) radius about the capsule's midpoint that holds its spheres
    sphere_capsule: np.ndarray  # (S,)
    sphere_centers: np.ndarray  # (S, 3)
    sphere_radii: np.ndarray  # (S,)

    @classmethod
    def from_urdf(cls, urdf=None, tolerance: float = 0.002) -> ArmModel:
        if urdf is None:  # scene.panda_urdf(), without importing Drake (this module needs none)
            share = importlib.metadata.distribution("example-robot-data").locate_file(
                "cmeel.prefix/share/example-robot-data")
            urdf = Path(share) / "robots/panda_description/urdf/panda_collision.urdf"
        root = ET.parse(urdf).getroot()
        joints = {j.get("name"): j for j in root.iter("joint")}
        links = {link.get("name"): link for link in root.iter("link")}
        origins, limits = [], []
        for i in range(1, 8):
            joint = joints[f"panda_joint{i}"]
            assert [float(v) for v in joint.find("axis").get("xyz").split()] == [0, 0, 1]
            origins.append(_transform(joint.find("origin")))
            limits.append([float(joint.find("limit").get(k)) for k in ("lower", "upper")])
        X_7H = _transform(joints["panda_joint8"].find("origin")) @ _transform(
            joints["panda_hand_joint"].find("origin"))
        X_7G = X_7H @ _transform(joints["panda_hand_tcp_joint"].find("origin"))
        names = [f"panda_link{i}" for i in range(8)] + ["panda_hand"]
        caps = [(i, *c) for i, name in enumerate(names) for c in _link_capsules(links[name])]
        spheres = [_capsule_spheres(a, b, r, tolerance) for _, a, b, r in caps]
        bound = [np.max(np.linalg.norm(c - (a + b) / 2, axis=1) + rr)
                 for (_, a, b, _), (c, rr) in zip(caps, spheres)]
        return cls(np.array(origins), X_7H, X_7G, *np.array(limits).T,
                   np.array([c[0] for c in caps]), np.array([c[1] for c in caps]),
                   np.array([c[2] for c in caps]), np.array([c[3] for c in caps]), np.array(bound),
                   np.concatenate([np.full(len(c), j) for j, (c, _) in enumerate(spheres)]),
                   np.vstack([c for c, _ in spheres]), np.concatenate([r for _, r in spheres]))

    def link_frames(self, Q: np.ndarray) -> np.ndarray:
        """World poses (K, 10, 4, 4) of the link frames (see the class docstring) for (K, 7) Q."""
        Q = np.atleast_2d(Q)
        rot = np.zeros((len(Q), 7, 4, 4))
        rot[..., 0, 0] = rot[..., 1, 1] = np.cos(Q)
        rot[..., 1, 0] = np.sin(Q)
        rot[..., 0, 1] = -rot[..., 1, 0]
        rot[..., 2, 2] = rot[..., 3, 3] = 1.0
        local = self.joint_origins @ rot
        frames = np.empty((len(Q), 10, 4, 4))
        frames[:, 0] = np.eye(4)
        for i in range(7):
            frames[:, i + 1] = frames[:, i] @ local[:, i]
        frames[:, 8] = frames[:, 7] @ self.X_7H
        frames[:, 9] = frames[:, 7] @ self.X_7G
        return frames


def _in_frames(frames, links, points) -> np.ndarray:
    """Points (n, 3) given in links (n,) as world points (K, n, 3)."""
    F = frames[:, links]
    return (F[..., :3, :3] @ points[:, :, None])[..., 0] + F[..., :3, 3]


def _spheres_hit_boxes(centers, radii, R, c, h) -> np.ndarray:
    """Whether sphere i (centre (n, 3), radius (n,)) overlaps box i (rotation R (n, 3, 3), centre
    c (n, 3), half extents h (n, 3)): the distance from the centre to the box is below the radius."""
    local = np.einsum("nj,nji->ni", centers - c, R)
    excess = np.maximum(np.abs(local) - h, 0.0)
    return np.einsum("ni,ni->n", excess, excess) < radii * radii


@dataclass(frozen=True)
class ReachCheck:
    """What one `ReachabilityChecker.check` found: `q` for the pose (None unless the pose and its
    standoff are both reachable), `q_standoff` for the standoff (None where it is unreachable or
    was not asked for), and the pose IK solves made (one, two with a standoff)."""

    q: np.ndarray | None
    q_standoff: np.ndarray | None
    ik_calls: int


class ReachabilityChecker:
    """Whether gripper poses X_WG (G = panda_hand_tcp) are reachable, with the joint configuration.

    `solve` is IK alone (joint limits shrunk by `joint_margin`, as the diff IK's); `reachable` adds
    arm-scene and self-collision for the pose and its standoff. Of the solutions, the one nearest the
    seed (the robot's current q) under sum w_i (q_i - seed_i)^2 + nominal_weight sum w_i
    (q_i - q_nominal_i)^2 wins; `joint_weights` move the proximal joints (which swing the whole arm)
    less; the nominal term (off by default) would pull solutions toward q_nominal, which is otherwise
    the seed when none is given. q7, the redundancy, is sampled every `q7_step` over its range, plus
    the seed's own q7 (so that a pose near the current one gets a solution near the current q);
    where that finds nothing, every q7_step / 5 (near the edge of the reach the q7 window narrows:
    a 5 degree grid alone missed 3 of 2000 random poses over the table that a 0.5 degree grid finds,
    with the finer fallback 1).

    Nothing on the checker changes after construction: `check` returns what one check found
    (the configurations and the IK solves it made), so one checker serves any number of contexts.
    """

    def __init__(self, q_nominal=None, joint_margin: float = np.deg2rad(2.0),
                 joint_weights=(2.0, 2.0, 1.5, 1.5, 1.0, 1.0, 1.0), nominal_weight: float = 0.0,
                 q7_step: float = np.deg2rad(5.0), tolerance: float = 0.002,
                 check_hand: bool = False, urdf=None):
        self.model = m = ArmModel.from_urdf(urdf, tolerance)
        self.lower, self.upper = m.lower + joint_margin, m.upper - joint_margin
        self.q_nominal = (np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785]) if q_nominal is None
                          else np.asarray(q_nominal, dtype=float))
        self.w = np.asarray(joint_weights, dtype=float)
        self.nominal_weight = nominal_weight
        self._q7_grids = [self._q7_grid(q7_step), self._q7_grid(q7_step / 5)]
        self._scene_caps = np.flatnonzero(np.isin(m.cap_links, SCENE_LINKS + ((HAND,) if check_hand else ())))
        self._scene_spheres = np.flatnonzero(np.isin(m.sphere_capsule, self._scene_caps))
        self._hand_rows = np.flatnonzero(m.cap_links[self._scene_caps] == HAND)
        # For each of those spheres, the index of its capsule among the scene capsules.
        self._scene_sphere_cap = np.searchsorted(self._scene_caps, m.sphere_capsule[self._scene_spheres])
        self._cap_mid = (m.cap_a + m.cap_b) / 2
        pairs = [(i, j) for i in range(len(m.cap_links)) for j in range(len(m.cap_links))
                 if m.cap_links[j] - m.cap_links[i] >= 3]
        self._self_i, self._self_j = np.array(pairs).T

    # ---- IK --------------------------------------------------------------------------------------

    def solutions(self, R_WG, p_WG, q_seed=None) -> np.ndarray:
        """The IK solutions found for X_WG within the (shrunk) limits, nearest the seed first. Not
        yet checked by FK (see `_accurate`)."""
        seed = self.q_nominal if q_seed is None else np.asarray(q_seed, dtype=float)
        X_WG = np.eye(4)
        X_WG[:3, :3], X_WG[:3, 3] = R_WG, p_WG
        X_WF = X_WG @ X_GF
        own = frankik.ik_full(X_WF, seed, float(np.clip(seed[6], self.lower[6], self.upper[6])))
        Q = self._within_limits(np.vstack([own, self._sample(X_WF, seed, self._q7_grids[0])]))
        if len(Q) == 0:  # no q7 on the grid works: perhaps a narrow window (the reach's edge)
            Q = self._within_limits(self._sample(X_WF, seed, self._q7_grids[1]))
        cost = ((Q - seed) ** 2 + self.nominal_weight * (Q - self.q_nominal) ** 2) @ self.w
        return Q[np.argsort(cost, kind="stable")]

    def _q7_grid(self, step: float) -> tuple[int, float, float]:
        """ik_sample_q7 tries q7 = centre + (i - n/2) interval / n for i < n (interval in degrees):
        (n, interval, centre) covering q7's range every `step`."""
        n = int(np.ceil((self.upper[6] - self.lower[6]) / step)) + 1
        return n, float(np.rad2deg(n * step)), self.lower[6] + 0.5 * n * step

    @staticmethod
    def _sample(X_WF, seed, grid) -> np.ndarray:
        """All IK solutions (4 branches) at each q7 of the grid, as (n, 7)."""
        n, interval, center = grid
        seed = seed.copy()
        seed[6] = center  # the rest of the seed picks q1 at the shoulder singularity
        return np.reshape(frankik.ik_sample_q7(X_WF, seed, False, n, interval, True), (-1, 7))

    def _within_limits(self, Q) -> np.ndarray:
        """The rows of Q within the limits (NaN rows fail). frankik's solutions are good to
        ~1e-8 rad, so one on a limit may lie a hair outside: kept, clipped."""
        Q = Q[np.all((Q >= self.lower - 1e-7) & (Q <= self.upper + 1e-7), axis=1)]
        return np.clip(Q, self.lower, self.upper)

    @staticmethod
    def _accurate(frames, R_WG, p_WG, tol: float = 1e-6) -> np.ndarray:
        """Which solutions reproduce X_WG (frankik near its shoulder singularity does not)."""
        X = frames[:, 9]
        return ((np.abs(X[:, :3, 3] - p_WG).max(axis=1) < tol)
                & (np.abs(X[:, :3, :3] - R_WG).max(axis=(1, 2)) < tol))

    def _first(self, R_WG, p_WG, q_seed, scene=None, ignore_ids=(), held_ids=()) -> np.ndarray | None:
        """The nearest solution that reproduces the pose (and, given a scene, is collision-free):
        the nearest 4 are tested first, since the nearest is usually fine, then all the rest."""
        R_WG, p_WG = np.asarray(R_WG, dtype=float), np.asarray(p_WG, dtype=float)
        Q = self.solutions(R_WG, p_WG, q_seed)
        for batch in (Q[:4], Q[4:]):
            if len(batch) == 0:
                break
            frames = self.model.link_frames(batch)
            ok = self._accurate(frames, R_WG, p_WG)
            if scene is not None and ok.any():
                ok[ok] = ~self.collisions(batch[ok], scene, ignore_ids, held_ids, frames[ok])
            if ok.any():
                return batch[np.argmax(ok)].copy()
        return None

    def solve(self, R_WG, p_WG, q_seed=None) -> np.ndarray | None:
        """IK within the joint limits, no collision check: the solution nearest the seed, or None."""
        return self._first(R_WG, p_WG, q_seed)

    # ---- collision -------------------------------------------------------------------------------

    def collisions(self, Q, scene: Boxes, ignore_ids=(), held_ids=(), frames=None) -> np.ndarray:
        """(K,) whether each configuration's links hit a scene box or each other (see `reachable`
        for the ids). Every test first compares bounding spheres of the capsules, which keeps very
        few pairs (for self-collision none, at 96 % of the configurations over the table)."""
        m = self.model
        frames = m.link_frames(Q) if frames is None else frames
        K = len(frames)
        mid = _in_frames(frames, m.cap_links, self._cap_mid)  # (K, C, 3)
        # Self: exact capsule distances for the pairs whose bounding spheres meet.
        i, j = self._self_i, self._self_j
        k, p = np.nonzero(np.sum((mid[:, i] - mid[:, j]) ** 2, -1) < (m.cap_bound[i] + m.cap_bound[j]) ** 2)
        hit = np.zeros(K, dtype=bool)
        if len(k):
            Fi, Fj = frames[k, m.cap_links[i[p]]], frames[k, m.cap_links[j[p]]]
            ends = [np.einsum("nij,nj->ni", F[:, :3, :3], e[c]) + F[:, :3, 3]
                    for F, c in ((Fi, i[p]), (Fj, j[p])) for e in (m.cap_a, m.cap_b)]
            hit[k[segment_distances(*ends) < m.cap_r[i[p]] + m.cap_r[j[p]]]] = True
        R, c, h, ids = scene.rotations, scene.centers, scene.half_extents, scene.ids
        if len(held_ids):
            keep = ~np.isin(ids, np.asarray(held_ids, dtype=ids.dtype))
            R, c, h, ids = R[keep], c[keep], h[keep], ids[keep]
        if len(c) == 0:
            return hit
        # Scene, broad phase: each capsule's bounding sphere against every box, all midpoints in all
        # box frames with one matrix product (K C, 3) @ (3, 3 M).
        caps = self._scene_caps
        C, M = len(caps), len(c)
        local = (mid[:, caps].reshape(-1, 3) @ R.transpose(1, 0, 2).reshape(3, -1)).reshape(K, C, M, 3)
        excess = np.maximum(np.abs(local - np.einsum("mj,mji->mi", c, R)) - h, 0.0)
        near = np.einsum("kcmi,kcmi->kcm", excess, excess) < m.cap_bound[caps][:, None] ** 2
        if len(ignore_ids) and len(self._hand_rows):
            near[:, self._hand_rows] &= ~np.isin(ids, np.asarray(ignore_ids, dtype=ids.dtype))
        if not near.any():
            return hit
        # Narrow phase: the spheres of each capsule near a box against that box.
        k, s, box = np.nonzero(near[:, self._scene_sphere_cap])
        s = self._scene_spheres[s]
        F = frames[k, m.cap_links[m.sphere_capsule[s]]]
        centers = np.einsum("nij,nj->ni", F[:, :3, :3], m.sphere_centers[s]) + F[:, :3, 3]
        hit[k[_spheres_hit_boxes(centers, m.sphere_radii[s], R[box], c[box], h[box])]] = True
        return hit

    def check(self, R_WG, p_WG, scene: Boxes, q_seed=None, ignore_ids=(), standoff: float = 0.0,
              approach_W=None, held_ids=()) -> ReachCheck:
        """Whether X_WG and its standoff (X_WG moved back by `standoff` along -approach_W, default
        z_G) both have collision-free IK solutions within the limits. The pose is solved from
        `q_seed` (default q_nominal), the standoff from the pose's solution (so both lie on one
        branch where possible); the standoff is not solved when the pose has no solution.

        `ignore_ids`: boxes the hand may touch, such as the block being grasped (the fingers
        straddle it). The links are still checked against them: reaching a block's far face, the
        arm passes over the block. As the hand is not checked by default (`check_hand`), they then
        change nothing. `held_ids`: boxes not checked at all, such as the held block when placing:
        it moves with the hand, and its scene pose (in the gripper now) is stale; leaving it in
        would reject placements below the current gripper, where the wrist will be."""
        q = self._first(R_WG, p_WG, q_seed, scene, ignore_ids, held_ids)
        if q is None or standoff <= 0.0:
            return ReachCheck(q, None, 1)
        R_WG = np.asarray(R_WG, dtype=float)
        approach = R_WG[:, 2] if approach_W is None else np.asarray(approach_W, dtype=float)
        approach = approach / np.linalg.norm(approach)
        p_WS = np.asarray(p_WG, dtype=float) - standoff * approach
        q_standoff = self._first(R_WG, p_WS, q, scene, ignore_ids, held_ids)
        return ReachCheck(None if q_standoff is None else q, q_standoff, 2)

    def reachable(self, R_WG, p_WG, scene: Boxes, q_seed=None, ignore_ids=(), standoff: float = 0.0,
                  approach_W=None, held_ids=()) -> np.ndarray | None:
        """`check`'s configuration for X_WG, or None where it or its standoff is unreachable."""
        return self.check(R_WG, p_WG, scene, q_seed, ignore_ids, standoff, approach_W, held_ids).q
