"""The study's negative control: with `collision_filter` off the explicit planners offer the
candidate nearest the anchor whether it collides or not, where with it on they offer a free one
(checked against the numpy float64 reference); a scenario asks for it with exp only."""

import numpy as np
import pytest

from teleop_drake.assist.collision.reference import candidates_collide_reference
from teleop_drake.assist.collision.types import Boxes, CandidatePoses
from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter
from teleop_drake.assist.grasp import GraspPlanner
from teleop_drake.assist.place import PlacementPlanner, facet_frame, support_facet
from teleop_drake.assist.reach import ReachabilityChecker
from teleop_drake.messages import TABLE_ID, Held
from teleop_drake.scenario import Scenario, ScenarioError, load_scenario

R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper pointing down, fingers closing along world y
CUBE = np.full(3, 0.016)
TABLE = ([0.4, 0.0, -0.025], [0.65, 0.7, 0.025])


@pytest.fixture(scope="module")
def collision_filter():
    return WarpCollisionFilter("cpu")


def scene_of(blocks, ids) -> Boxes:
    """Blocks [(centre, half extents)], axis-aligned, with `ids`, and the table."""
    return Boxes(np.array([b[0] for b in blocks] + [TABLE[0]], dtype=float),
                 np.repeat(np.eye(3)[None], len(blocks) + 1, axis=0),
                 np.array([b[1] for b in blocks] + [TABLE[1]], dtype=float), np.array([*ids, TABLE_ID]))


def test_grasp_with_the_filter_off_offers_the_colliding_grasp_at_the_anchor(collision_filter):
    """A cube with a neighbour 5 cm away along y, where the open fingers reach, pointed at from
    above with the fingers along y: on, the offered grasp keeps the hand and its approach clear;
    off, the grasp at the anchor is offered though its finger is in the neighbour."""
    scene = scene_of([([0.5, 0.0, 0.016], CUBE), ([0.5, 0.05, 0.016], CUBE)], ids=[0, 1])
    on, off = GraspPlanner(collision_filter), GraspPlanner(collision_filter, filter_collisions=False)
    p_WG = np.array([0.5, 0.0, 0.2])
    offers = on.suggest(R_DOWN, p_WG, scene), off.suggest(R_DOWN, p_WG, scene)

    def collides(offer):
        pose = CandidatePoses(offer.R_WG[None], offer.p_WG[None])
        return bool(candidates_collide_reference(pose, on.hand_with_corridor, scene, ignore_ids=[0])[0])

    assert all(o.valid and o.target_id == 0 for o in offers)
    assert not collides(offers[0]) and collides(offers[1])
    anchor = offers[1].diagnostics
    np.testing.assert_allclose(offers[1].p_WG, anchor.p_WA, atol=1e-9)
    np.testing.assert_allclose(offers[1].R_WG, anchor.R_WA, atol=1e-9)
    # The filter still ran: both count the same free candidates, some of them rejected.
    assert offers[0].diagnostics.n_free == anchor.n_free < anchor.n_candidates


def test_placement_with_the_filter_off_offers_the_colliding_placement_at_the_anchor(collision_filter):
    """A held cube pointed down at the table 4 cm beside a standing 2x2x4 block, so that placed at
    the anchor it would lie 0.8 cm inside the block: on, the offer is clear of it; off, the anchor's
    placement is offered, the object in the block (the support check still holds: on the table)."""
    standing = ([0.5, 0.0, 0.064], [0.032, 0.032, 0.064])
    scene = scene_of([standing, ([0.5, 0.5, 0.5], CUBE)], ids=[0, 7])
    held = Held(1, R_DOWN.T, np.zeros(3), *support_facet(np.eye(3)))
    on = PlacementPlanner(collision_filter)
    off = PlacementPlanner(collision_filter, filter_collisions=False)
    p_WG = np.array([0.5, 0.04, 0.25])
    offers = on.suggest(held, R_DOWN, p_WG, scene), off.suggest(held, R_DOWN, p_WG, scene)
    boxes, _, _ = on.assembly(held, CUBE)
    R_OF, p_OF = facet_frame(held, CUBE)

    def collides(offer):
        R_WF = offer.R_WO @ R_OF
        pose = CandidatePoses(R_WF[None], (offer.R_WO @ p_OF + offer.p_WO)[None])
        return bool(candidates_collide_reference(pose, boxes, scene, ignore_ids=[7])[0])

    assert all(o.valid and o.target_id == TABLE_ID for o in offers)
    assert not collides(offers[0]) and collides(offers[1])
    assert abs(offers[1].p_WO[1] - 0.04) < 1e-9  # the object at the anchor, in the block
    assert offers[0].diagnostics.n_free == offers[1].diagnostics.n_free < offers[1].diagnostics.n_candidates


def test_with_the_filter_off_the_reach_check_solves_ik_only(collision_filter):
    """The arm's collision check goes with the filter: a reach checker whose scene holds a box
    over the whole workspace rejects every grasp with the filter on, and none with it off (IK
    alone), so the robot can still drive to the ghost."""
    reach = ReachabilityChecker(q_nominal=Scenario().robot.q0)
    canopy = ([0.45, 0.0, 0.45], [0.5, 0.5, 0.01])  # a lid the arm's links would pass through
    scene = scene_of([([0.5, 0.0, 0.016], CUBE), canopy], ids=[0, 1])
    p_WG = np.array([0.5, 0.0, 0.2])
    on = GraspPlanner(collision_filter, reach=reach).suggest(R_DOWN, p_WG, scene)
    off = GraspPlanner(collision_filter, reach=reach, filter_collisions=False).suggest(R_DOWN, p_WG, scene)
    assert not on.valid and on.diagnostics.unreachable
    assert off.valid and off.q is not None


def test_a_scenario_turns_the_filter_off_with_exp_only(tmp_path):
    path = tmp_path / "nofilter.yaml"
    path.write_text("assist:\n  condition: exp\n  collision_filter: false\n")
    assert load_scenario(str(path)).assist.collision_filter is False
    path.write_text("assist:\n  condition: imp\n  collision_filter: false\n")
    with pytest.raises(ScenarioError, match="collision_filter: false applies to the explicit condition"):
        load_scenario(str(path))
