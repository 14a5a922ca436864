"""Only sound offers: a grasp kept across an update is checked against the scene as it is now,
placements lie on level faces only, the placement approach is checked over its whole swept volume,
and the hand's boxes hold the whole hand mesh (issue 12). Checked against the numpy float64
reference and the hand's collision meshes (hand.stl, finger.stl)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleop_drake import se3
from teleop_drake.assist.candidates import PatternConfig
from teleop_drake.assist.collision.hand import LEFT_FINGER, PALM, RIGHT_FINGER, panda_hand_boxes
from teleop_drake.assist.collision.reference import candidates_collide_reference
from teleop_drake.assist.collision.types import Boxes, CandidatePoses
from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
from teleop_drake.assist.grasp import GraspPlanner
from teleop_drake.assist.place import PlaceConfig, PlacementPlanner, support_facet
from teleop_drake.frames import nearest_frame_with_z
from teleop_drake.messages import TABLE_ID, Held
from teleop_drake.robot.geometry import Z_HF, Z_HG
from teleop_drake.robot.model import example_robot_data_share
from teleop_drake.viz.meshes import read_binary_stl

R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper pointing down, fingers closing along world y
CUBE = np.full(3, 0.016)
TABLE = ([0.4, 0.0, -0.025], [0.65, 0.7, 0.025])
MESHES = example_robot_data_share() / "robots/panda_description/meshes/collision"


@pytest.fixture(scope="module")
def collision_filter():
    return WarpCollisionFilter("cpu")


def scene_of(blocks, extra_ids=()) -> Boxes:
    """Blocks [(centre, R, half extents)] with ids 0.. (then `extra_ids`), and the table (-1)."""
    centers = [b[0] for b in blocks] + [TABLE[0]]
    rotations = [b[1] for b in blocks] + [np.eye(3)]
    half = [b[2] for b in blocks] + [TABLE[1]]
    ids = list(range(len(blocks) - len(extra_ids))) + list(extra_ids) + [TABLE_ID]
    return Boxes(np.array(centers, dtype=float), np.array(rotations, dtype=float),
                 np.array(half, dtype=float), np.array(ids))


def vertices(name: str) -> np.ndarray:
    return np.unique(read_binary_stl(MESHES / name).reshape(-1, 3), axis=0)


def hand_mesh_G(opening: float) -> np.ndarray:
    """The triangles (n, 3, 3) of the hand's and both fingers' collision meshes in G, fingers
    `opening` apart each (the right finger is the left one turned half about z, as in the URDF)."""
    finger = read_binary_stl(MESHES / "finger.stl")
    left = finger + [0.0, opening, Z_HF]
    right = finger * [-1.0, -1.0, 1.0] + [0.0, -opening, Z_HF]
    return np.concatenate([read_binary_stl(MESHES / "hand.stl"), left, right]) - [0.0, 0.0, Z_HG]


def triangles_hit_boxes(triangles_W, scene: Boxes, skip_ids=()) -> bool:
    """Whether any triangle (n, 3, 3) meets a scene box whose id is not skipped: separating axes of
    a triangle and a box (the box's 3 faces, the triangle's normal, the 9 edge-edge crosses), in
    numpy float64; touching counts."""
    for i in np.flatnonzero(~np.isin(scene.ids, list(skip_ids))):
        tri = (triangles_W - scene.centers[i]) @ scene.rotations[i]  # in the box frame
        edges = np.roll(tri, -1, axis=1) - tri  # (n, 3 edges, 3)
        normal = np.cross(edges[:, 0], edges[:, 1])[:, None]
        crosses = np.cross(np.eye(3)[None, :, None], edges[:, None]).reshape(-1, 9, 3)
        axes = np.concatenate([np.broadcast_to(np.eye(3), (len(tri), 3, 3)), normal, crosses], axis=1)
        projections = np.einsum("nkj,naj->nak", tri, axes)  # (n, 13 axes, 3 vertices)
        radius = np.abs(axes) @ scene.half_extents[i]
        separated = (projections.min(axis=2) > radius + 1e-12) | (projections.max(axis=2) < -radius - 1e-12)
        if (~separated.any(axis=1)).any():
            return True
    return False


# The hand boxes hold the hand ------------------------------------------------------------------

@pytest.mark.parametrize("opening", [0.0, 0.016, 0.04])
def test_hand_boxes_hold_every_vertex_of_the_hand_meshes(opening):
    """The palm box holds all of hand.stl, the part behind the hand frame toward the flange
    included, to 1e-6 m (the STL's float32); each finger box holds finger.stl to 0.15 mm: the
    pad's surface bulges 0.13 mm past the pad plane, where the box's inner face stays so that the
    open fingers straddle a block (the checks' 2 mm hand margin covers it)."""
    boxes = panda_hand_boxes(opening)

    def outside(points, k):
        local = np.abs((points - boxes.centers[k]) @ boxes.rotations[k])
        return float(np.max(local - boxes.half_extents[k]))

    assert outside(vertices("hand.stl") - [0.0, 0.0, Z_HG], PALM) <= 1e-6
    finger = vertices("finger.stl")
    assert outside(finger + [0.0, opening, Z_HF - Z_HG], LEFT_FINGER) <= 1.5e-4
    assert outside(finger * [-1.0, -1.0, 1.0] + [0.0, -opening, Z_HF - Z_HG], RIGHT_FINGER) <= 1.5e-4


def test_horizontal_gripper_beside_a_standing_block_keeps_the_hand_mesh_out():
    """A cube held from the side (the gripper horizontal, pointing +x) placed on a cube whose -x
    neighbour is a standing 2x2x4 block: the hand's back, behind the hand frame toward the flange,
    would reach 6.6 mm into it at the snapped placement. Every offered placement keeps the hand's
    meshes (every triangle) out of every box but the held one, along the whole approach."""
    R_WG_side = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    support = ([0.5, 0.0, 0.016], np.eye(3), CUBE)
    standing = ([0.358, 0.0, 0.064], np.eye(3), [0.032, 0.032, 0.064])
    held_cube = ([0.5, 0.5, 0.5], np.eye(3), CUBE)
    scene = scene_of([support, standing, held_cube], extra_ids=(7,))
    held = Held(2, R_WG_side.T, np.zeros(3), 2, -1.0)  # level when the gripper is horizontal
    planner = PlacementPlanner(WarpCollisionFilter("cpu"))
    # Pointing 45 degrees down at the support's top from behind and above.
    z_G = np.array([np.sqrt(0.5), 0.0, -np.sqrt(0.5)])
    R_WG = nearest_frame_with_z(z_G, R_WG_side)
    suggestion = planner.suggest(held, R_WG, np.array([0.5, 0.0, 0.032]) - 0.1 * z_G, scene)
    assert suggestion.diagnostics.hit.box_id == 0
    assert suggestion.diagnostics.n_free < len(planner.pattern)  # the standing block is in the way
    if suggestion.valid:
        mesh_W = hand_mesh_G(0.016) @ suggestion.R_WG.T + suggestion.p_WG
        for step in np.linspace(0.0, suggestion.standoff, 101):
            assert not triangles_hit_boxes(mesh_W - step * suggestion.approach_W, scene, skip_ids=(7,))


# A kept grasp is re-checked ---------------------------------------------------------------------

def kept_grasp_setup(collision_filter):
    """A cube on the table, its grasp offered pointing down at it, then the ray moved 2.5 cm across
    to the table just past its edge (within the hysteresis)."""
    planner = GraspPlanner(collision_filter)
    scene = scene_of([([0.5, 0.0, 0.016], np.eye(3), CUBE)])
    on_block = planner.suggest(R_DOWN, np.array([0.5, 0.0, 0.2]), scene)
    assert on_block.kind == "grasp" and on_block.target_id == 0
    return planner, on_block


def hand_collides(planner, suggestion, scene) -> bool:
    pose = CandidatePoses(suggestion.R_WG[None], suggestion.p_WG[None])
    return bool(candidates_collide_reference(pose, planner.hand_with_corridor, scene)[0])


def moved_scene(change):
    cube = ([0.5, 0.0, 0.016], np.eye(3), CUBE)
    if change == "slid into the fingers":  # 2.4 cm toward +y: past the open right finger's pad
        return scene_of([([0.5, 0.024, 0.016], np.eye(3), CUBE)])
    if change == "neighbour pushed in":  # another cube against the outside of a finger
        return scene_of([cube, ([0.5, -0.075, 0.016], np.eye(3), CUBE)])
    if change == "lifted 4 mm":  # now resting on something thin
        return scene_of([([0.5, 0.0, 0.020], np.eye(3), CUBE)])
    if change == "tilted 4 degrees":  # leaning, about x
        return scene_of([([0.5, 0.0, 0.017], se3.rotation_exp([np.deg2rad(4), 0, 0]).matrix(), CUBE)])
    raise ValueError(change)


@pytest.mark.parametrize("change", ["slid into the fingers", "neighbour pushed in", "lifted 4 mm",
                                    "tilted 4 degrees"])
def test_kept_grasp_goes_when_its_block_moved_or_it_now_collides(collision_filter, change):
    """Pointing just past the block keeps its grasp only while it holds in the scene as it is now:
    after the block moved (or another moved against the hand) the kept grasp is gone, and nothing
    offered collides (numpy reference, hand and approach corridor)."""
    planner, on_block = kept_grasp_setup(collision_filter)
    scene = moved_scene(change)
    if change in ("slid into the fingers", "neighbour pushed in"):
        assert hand_collides(planner, on_block, scene), "the test's move must put a box in the hand"
    # 2.5 cm across from the block's last hit, the ray on the table (for the slid cube: 2.5 cm on
    # the other side of where it was, past its new edge).
    p_WG = np.array([0.5, -0.025 if change == "slid into the fingers" else 0.025, 0.2])
    if change == "neighbour pushed in":
        p_WG = np.array([0.5, 0.025, 0.2])
    suggestion = planner.suggest(R_DOWN, p_WG, scene, previous=on_block)
    assert suggestion.p_WG is not on_block.p_WG, "the stale grasp was kept"
    assert suggestion.diagnostics.hit.box_id == TABLE_ID
    assert not suggestion.valid or not hand_collides(planner, suggestion, scene)


def test_kept_grasp_stays_while_nothing_moved(collision_filter):
    planner, on_block = kept_grasp_setup(collision_filter)
    scene = scene_of([([0.5, 0.0, 0.016], np.eye(3), CUBE)])
    kept = planner.suggest(R_DOWN, np.array([0.5, 0.025, 0.2]), scene, previous=on_block)
    assert kept.kind == "grasp" and kept.p_WG is on_block.p_WG and kept.R_WG is on_block.R_WG


# Placements on level faces only -----------------------------------------------------------------

def side_pointing_setup():
    """A standing 2x2x4 block (6.4 x 6.4 x 12.8 cm) and a cube held as picked from above."""
    standing = ([0.5, 0.0, 0.064], np.eye(3), [0.032, 0.032, 0.064])
    scene = scene_of([standing, ([0.5, 0.5, 0.5], np.eye(3), CUBE)], extra_ids=(7,))
    return scene, Held(1, R_DOWN.T, np.zeros(3), *support_facet(np.eye(3)))


def test_pointing_a_held_cube_at_a_side_face_offers_no_placement_there():
    """10 degrees down at the standing block's -x face, 10 cm above the table: no placement (a
    block placed against the side would fall when released)."""
    scene, held = side_pointing_setup()
    z_G = np.array([np.cos(np.deg2rad(10)), 0.0, -np.sin(np.deg2rad(10))])
    R_WG = nearest_frame_with_z(z_G, np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]))
    p_WG = np.array([0.468, 0.0, 0.1]) - 0.09 * z_G
    suggestion = PlacementPlanner(WarpCollisionFilter("cpu")).suggest(held, R_WG, p_WG, scene)
    hit = suggestion.diagnostics.hit
    assert hit.box_id == 0 and np.allclose(hit.n_W, [-1.0, 0.0, 0.0])
    assert not suggestion.valid


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 85.0), st.floats(-np.pi, np.pi), st.floats(0.05, 0.12), st.floats(-0.02, 0.02))
def test_every_offered_placement_rests_on_a_level_face(tilt_deg, azimuth, height, dy):
    """Pointing at the standing block from any side, down to any tilt: whatever is offered lies on
    a face within 10 degrees of level (the block's top or the table), the held cube resting on it."""
    scene, held = side_pointing_setup()
    tilt = np.deg2rad(tilt_deg)
    z_G = np.array([np.cos(tilt) * np.cos(azimuth), np.cos(tilt) * np.sin(azimuth), -np.sin(tilt)])
    target = np.array([0.5, dy, height])
    R_WG = nearest_frame_with_z(z_G, R_DOWN)
    suggestion = PlacementPlanner(WarpCollisionFilter("cpu")).suggest(held, R_WG, target - 0.15 * z_G, scene)
    if suggestion.valid:
        n = suggestion.diagnostics.hit.n_W
        assert n[2] >= np.cos(np.deg2rad(10))
        bottom = suggestion.p_WO[2] - (np.abs(suggestion.R_WO) @ CUBE)[2]
        top = 0.128 if suggestion.target_id == 0 else 0.0
        assert bottom == pytest.approx(top + PlaceConfig().clearance, abs=1e-6)


# The placement approach is swept ----------------------------------------------------------------

def test_placement_approach_is_checked_over_its_whole_swept_volume(collision_filter):
    """A cube held tilted 30 degrees about x_G, so that at the placement the gripper is tilted and
    its boxes slant across the vertical approach. A 0.6 mm box on the path that the palm's outer
    corner sweeps, halfway between two of the copies 2.5 cm apart that the approach was once
    checked at (and clear of all of them): the one candidate, which passes through it, is not
    offered."""
    R_GO = se3.rotation_exp([np.deg2rad(30), 0, 0]).matrix()
    held = Held(2, R_GO, np.zeros(3), *support_facet(R_DOWN @ R_GO))
    one = PlaceConfig(snap_distance=0.0, pattern=PatternConfig(yaw_count=1, tilt_cones_deg=[],
                                                               ring_radii=[], depths=[0.0]))
    planner = PlacementPlanner(collision_filter, one)
    # On a post narrower than the cube, so that the slanting fingertips pass beside it.
    post = ([0.5, 0.0, 0.05], np.eye(3), [0.02, 0.008, 0.05])
    far = ([2.0, 2.0, 0.5], np.eye(3), np.full(3, 0.0003))  # the obstacle, off the table for now
    free = scene_of([post, far, ([0.5, 0.0, 0.5], np.eye(3), CUBE)], extra_ids=(7,))
    R_WG, p_WG = R_DOWN, np.array([0.5, 0.0, 0.35])
    offer = planner.suggest(held, R_WG, p_WG, free)
    assert offer.valid and offer.target_id == 0
    # The palm's box (as checked: with the margin) at the placement, tilted 30 degrees across the
    # vertical approach: the vertical line through its vertex of largest y touches it only there,
    # so 3.75 cm up that vertex's path (between the samples at 2.5 and 5 cm) lies 6 mm outside
    # every sampled copy.
    assembly = planner.assembly(held, CUBE)[0]
    X_WF = CandidatePoses(offer.diagnostics.R_WA[None], offer.diagnostics.p_WA[None])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    palm_F = assembly.centers[PALM] + (corners * assembly.half_extents[PALM]) @ assembly.rotations[PALM].T
    corners_W = palm_F @ X_WF.rotations[0].T + X_WF.positions[0]
    up = -offer.approach_W
    obstacle = (corners_W[np.argmax(corners_W[:, 1])] + 0.0375 * up, np.eye(3), np.full(3, 0.0003))
    scene = scene_of([post, obstacle, ([0.5, 0.0, 0.5], np.eye(3), CUBE)], extra_ids=(7,))
    assert not planner.suggest(held, R_WG, p_WG, scene).valid
    # The obstacle is where it should be: clear of the copies, in the swept volume.
    plain = Boxes(assembly.centers, assembly.rotations, assembly.half_extents, assembly.ids)
    for k in range(5):  # the old check's samples, 2.5 cm apart: all clear of the obstacle
        sample = CandidatePoses(X_WF.rotations, X_WF.positions + 0.025 * k * up)
        assert not candidates_collide_reference(sample, plain, scene, ignore_ids=(7,))[0]
    assert candidates_collide_reference(X_WF, assembly, scene, ignore_ids=(7,))[0]
