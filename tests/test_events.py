"""The event detector on kinematic scripts: each event on a sequence that must produce it, and a
near miss that must not; the defects issue 13 found, each a script that gave the wrong labels
before. (tests/test_corpus.py runs the labelled episodes of tests/corpus/, some physical.)"""

import copy

import numpy as np
import pytest
from kinematic import DT, R_DOWN, World
from kinematic import table as on_table

from teleop_drake.study.runtime.events import Observation, TaskSpec

H = 0.016


def test_air_grasp_fires_once_and_not_when_closing_on_a_block():
    w = World(["blue"], [on_table(0.5, 0.0)])
    w.closed = True
    for opening in np.linspace(0.04, 0.0, 8):
        w.opening = opening
        w.step()
    w.step(10)
    assert w.codes() == ["erair"]

    w = World(["blue"], [on_table(0.5, 0.0)])
    w.grasp(0)
    w.step(10)
    assert "erair" not in w.codes()


def test_pick_of_a_task_block_and_of_another():
    w = World(["blue", "grey"], [on_table(0.5, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    assert w.codes() == []  # closed on it, not lifted yet
    w.carry(0, [0, 0, 0.05])
    assert w.codes() == ["pickt"] and w.events[0]["block"] == "blue_0"
    w.release()
    w.grasp(1)
    w.carry(1, [0, 0, 0.05])
    assert w.codes()[-1] == "picko"


def test_slip_in_free_space_is_erpop_and_steady_holding_is_not():
    w = World(["blue", "grey"], [on_table(0.5, 0.0), on_table(0.8, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.1])
    w.step(30)
    assert "erpop" not in w.codes() and "ercon" not in w.codes()
    w.opening = 0.0  # it falls out of the fingers, which shut, touching nothing
    for _ in range(10):
        w.p[0, 2] -= 0.01
        w.step()
    assert w.codes().count("erpop") == 1 and "ercon" not in w.codes()


def test_lost_against_another_block_is_ercon():
    w = World(["blue", "grey"], [on_table(0.5, 0.0), on_table(0.5 + 2 * H + 0.05, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.01 + 0.002])
    w.carry(0, [0.05 - 0.001, 0, 0])  # now 1 mm from the grey block, still held
    w.p[0] += [0.0, 0.03, 0.0]  # swept out of the fingers by the contact; they shut
    w.opening = 0.0
    w.step(6)
    assert "ercon" in w.codes() and "erpop" not in w.codes()


def test_stack_is_release_then_place_with_no_error():
    w = World(["blue", "blue"], [on_table(0.5, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 2 * H + 0.02])
    w.carry(0, [0.1, 0, 0])
    w.carry(0, [0, 0, -0.02 + 0.001])  # resting 1 mm above the other's top: supported
    w.release()
    w.step(40)
    codes = w.codes()
    assert codes == ["pickt", "release", "place", "blue2"], codes
    place = w.events[2]
    assert place["support"] == "blue_1" and place["tower_height"] == 2


def test_missed_place_is_erpmi_and_a_fall_after_touching_is_erfal():
    # Released over the other block but it ends on the table beside it, never touching it.
    w = World(["blue", "blue"], [on_table(0.5, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0.1 + 2 * H + 0.0035, 0, 2 * H + 0.03])  # just off its edge, within the margin
    w.release()
    w.carry(0, [0.0, 0.0, -(2 * H + 0.03)], steps=5)  # falls straight down beside it
    w.step(40)
    assert w.codes() == ["pickt", "drop", "erpmi"], w.codes()

    w = World(["blue", "blue"], [on_table(0.5, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0.1 + H, 0, 2 * H + 0.01])  # half over the other's top
    w.release()
    w.p[0] += [0.0, 0.0, -0.009]  # lands on the other's top edge ...
    w.step(2)
    w.p[0] = [0.6 + 2 * H + 0.001, 0.0, H]  # ... and tips off onto the table
    w.step(40)
    assert w.codes() == ["pickt", "drop", "erfal"], w.codes()


def test_knocked_tower_is_erkno_and_unstacking_by_hand_is_not():
    tower = [on_table(0.5, 0.0), [0.5, 0.0, 3 * H + 0.0005]]
    w = World(["blue", "blue"], tower)
    w.step(35)  # stands: a second at rest
    for _ in range(5):  # pushed off by the arm
        w.p[1] += [0.02, 0.0, 0.0]
        w.step()
    assert w.codes() == ["blue2", "erkno", "blue1"]
    assert w.events[1]["block"] == "blue_1" and w.events[1]["tower"] == "blue_0"

    w = World(["blue", "blue"], tower)
    w.step(35)
    w.grasp(1)
    w.carry(1, [0, 0, 0.05])
    w.carry(1, [0.1, 0, 0])
    assert w.codes() == ["blue2", "blue1", "pickt"]


def test_towers_and_success_need_one_colour_and_a_second_of_stillness():
    def stack(x, colors):
        return [[x, 0.0, H + k * (2 * H + 0.0005)] for k in range(len(colors))]

    colors = ["blue"] * 3 + ["pink"] * 3
    w = World(colors, stack(0.5, colors[:3]) + stack(0.7, colors[3:]))
    w.step(20)
    assert w.codes() == []  # not a second yet
    w.step(15)
    assert w.codes() == ["blue3", "tower", "pink3", "tower", "success"]
    assert w.memory.success

    mixed = ["blue", "grey", "blue", "pink", "pink", "pink"]
    w = World(mixed, stack(0.5, mixed[:3]) + stack(0.7, mixed[3:]))
    w.step(60)
    assert w.codes() == ["pink3", "tower"] and w.events[1]["color"] == "pink"
    assert not w.memory.success


def test_assistance_events_on_edges_only():
    w = World(["blue"], [on_table(0.5, 0.0)])
    w.step(2)
    w.step(3, suggestion_valid=True, suggestion_target=0, suggestion_kind="grasp")
    w.step(3, suggestion_valid=True, suggestion_target=0, suggestion_snapped=True,
           suggestion_kind="grasp")
    w.assist = True
    w.step(3)
    w.assist = False
    w.step(1)
    assert w.codes() == ["suggestion", "snap", "assist_on", "assist_off"]


@pytest.mark.parametrize("height", [2, 3])
def test_task_height_is_a_parameter(height):
    colors = ["blue"] * height
    w = World(colors, [[0.5, 0.0, H + k * (2 * H + 0.0005)] for k in range(height)],
              TaskSpec(colors=("blue",), height=height))
    w.step(40)
    assert w.codes() == [f"blue{height}", "tower", "success"]


def test_update_leaves_the_memory_it_is_given_unchanged():
    """The same memory and observation give the same events every time: `update` returns a new
    memory instead of changing its argument, so a memory held in a Context is never shared."""
    w = World(["blue", "blue"], [on_table(0.5, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 2 * H + 0.02])
    w.carry(0, [0.1, 0, 0])
    w.carry(0, [0, 0, -0.02 + 0.001])
    before = copy.deepcopy(w.memory)
    obs = Observation(w.t + DT, w.p.copy(), np.repeat(np.eye(3)[None], 2, 0), np.zeros(2), R_DOWN,
                      w.p_WG.copy(), 0.04, False)  # the fingers open: a release
    first_memory, first = w.detector.update(w.memory, obs)
    second_memory, second = w.detector.update(w.memory, obs)
    assert [e["code"] for e in first] == ["release"] and first == second
    assert w.memory == before and first_memory == second_memory != before
    assert first_memory.pending is not second_memory.pending


# The defects of issue 13, each a script that gave the wrong labels before it was fixed. ----------

def test_a_slip_is_one_pick_failure_not_also_an_air_grasp():
    """The fingers shut on nothing after the block slipped out: that is the same attempt's erpop,
    not an erair besides; and an ercon is not followed by an erair either."""
    w = World(["blue"], [on_table(0.5, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.1])
    w.slip(0, [0, 0, -0.1], steps=10)
    w.step(10)
    assert w.codes() == ["pickt", "erpop"], w.codes()

    w = World(["blue", "grey"], [on_table(0.5, 0.0), on_table(0.5 + 2 * H + 0.05, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.012])
    w.carry(0, [0.05 - 0.001, 0, 0])  # now 1 mm from the grey block
    w.slip(0, [0.0, 0.03, 0.0], steps=1)  # swept out of the fingers by the contact
    w.step(10)
    assert w.codes() == ["pickt", "ercon"], w.codes()


def test_a_lost_block_is_never_a_place():
    w = World(["blue"], [on_table(0.5, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.05])
    w.slip(0, [0, 0, -0.05], steps=5)  # falls back onto the table and lies still
    w.wait(6.0)
    w.release()
    w.wait(6.0)
    assert w.codes() == ["pickt", "erpop"], w.codes()


@pytest.mark.parametrize("lift, expected", [(0.005, ["erpop"]), (0.015, ["pickt", "erpop"])])
def test_a_slip_before_the_lift_is_erpop(lift, expected):
    w = World(["blue"], [on_table(0.5, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, lift], steps=5)
    w.slip(0, [0, 0.03, -lift], steps=3)
    w.step(10)
    assert w.codes() == expected, w.codes()
    assert w.events[-1]["lifted"] == (lift > 0.01)


def test_fingers_sweeping_past_a_block_high_between_the_pads_are_an_air_grasp():
    w = World(["blue"], [on_table(0.5, 0.0)])
    w.p_WG = w.p[0] + [0.0, 0.0, 0.045]  # the block's centre within PAD_REGION, below the pads
    w.close_on_air()
    w.step(10)
    assert w.codes() == ["erair"], w.codes()


def _carry_beside(w, gap, above=0.01):
    """Block 0 carried to `gap` beside block 1 (face to face, horizontally), its bottom `above`
    over block 1's top."""
    w.grasp(0)
    w.carry(0, [0, 0, 2 * H + above])
    x = w.p[1, 0] - 2 * H - gap
    w.carry(0, [x - w.p[0, 0], 0, 0])


@pytest.mark.parametrize("gap, expected", [
    (0.01, ["pickt", "drop", "erpmi"]),
    (0.02, ["pickt", "drop", "erpmi"]),
    (0.04, ["pickt", "drop", "erbut", "unresolved"]),  # meant for no tower, 4.2 cm up
])
def test_a_release_beside_a_tower_that_lands_on_the_table_is_erpmi(gap, expected):
    w = World(["blue", "blue"], [on_table(0.4, 0.0), on_table(0.6, 0.0)])
    _carry_beside(w, gap)
    w.release()
    w.fall(0, on_table(*w.p[0, :2]), steps=3)
    w.wait(2.0)
    assert w.codes() == expected, w.codes()
    assert w.events[1]["meant_for"] == ("blue_1" if gap < 0.03 else None)


def test_a_release_near_the_placement_on_offer_is_meant_for_its_target():
    """A grey block (no tower of its colour) released 2 cm off the place the suggestion offered on
    another grey block is meant for it: missing it is erpmi."""
    w = World(["grey", "grey"], [on_table(0.4, 0.0), on_table(0.6, 0.0)])
    w.set_offer(valid=True, kind="place", target=1, p_WO=[0.6, 0.0, 5 * H])
    _carry_beside(w, 0.02)
    w.release()
    w.set_offer()
    w.fall(0, on_table(*w.p[0, :2]), steps=3)
    w.wait(2.0)
    assert [c for c in w.codes() if c != "suggestion"] == ["picko", "drop", "erpmi"], w.codes()


def test_a_knock_is_counted_once_per_collapse_and_bounces_are_none():
    colors = ["pink"] * 3
    w = World(colors, [[0.5, 0.0, H + k * 2 * H] for k in range(3)])
    w.wait(1.2)
    for _ in range(4):  # the top block bounces 7 mm, several times, on its tower
        w.push(2, [0, 0, 0.007], steps=2)
        w.push(2, [0, 0, -0.007], steps=2)
    w.wait(1.5)
    assert w.codes() == ["pink3", "tower"], w.codes()
    w.push(1, [0.03, 0, 0], steps=3)  # the middle block is struck; the top one goes with it
    w.fall(1, on_table(0.56, 0.0), steps=4)
    w.fall(2, on_table(0.60, 0.0), steps=6)
    for _ in range(6):  # and they roll on the table for a while
        w.push(2, [0.01, 0, 0], steps=3)
        w.push(1, [0.01, 0, 0], steps=3)
    w.wait(2.0)
    assert w.codes() == ["pink3", "tower", "erkno", "pink1"], w.codes()
    assert w.events[2]["block"] == "pink_1" and w.events[2]["blocks"][0] == "pink_1"


def test_pushing_clutter_apart_is_no_knock():
    w = World(["grey", "grey", "blue"], [on_table(0.5, 0.0), [0.5, 0.0, 3 * H], on_table(0.7, 0)])
    w.wait(1.5)
    w.push(1, [0.06, 0, -2 * H], steps=4)
    w.wait(1.5)
    assert w.codes() == [], w.codes()


def test_success_needs_both_towers_standing_at_once():
    colors = ["blue"] * 3 + ["pink"] * 3
    blue = [[0.5, 0.0, H + k * 2 * H] for k in range(3)]
    pink = [on_table(0.7, 0.0), on_table(0.7, 0.1), on_table(0.7, 0.2)]
    w = World(colors, blue + pink)
    w.wait(1.5)
    w.fall(2, on_table(0.5, 0.1))  # the blue tower loses its top
    w.wait(1.5)
    for k, z in ((4, 3 * H), (5, 5 * H)):  # the pink one is built
        w.fall(k, [0.7, 0.0, z])
        w.wait(1.5)
    assert w.codes() == ["blue3", "tower", "erkno", "blue2", "pink2", "pink3", "tower"], w.codes()
    assert not w.memory.success


def test_every_release_gets_an_outcome():
    w = World(["blue", "blue"], [on_table(0.4, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.012])
    w.release()
    w.fall(0, on_table(0.4, 0.0), steps=2)  # onto the table, where it keeps creeping
    w.push(0, [0.05, 0, 0], steps=int(5 / DT))
    w.step(5)
    assert w.codes() == ["pickt", "drop", "unresolved"], w.codes()
    assert w.events[-1]["reason"] == "not at rest"
    assert w.events[-1]["t"] <= w.events[1]["t"] + 4.0 + 1e-6

    w = World(["blue", "blue"], [on_table(0.4, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.015])
    w.carry(0, [0, 0, -0.013], steps=3)
    w.release()
    w.step(3)
    w.grasp(0)  # grasped again before it settled
    assert w.codes() == ["pickt", "release", "unresolved"], w.codes()
    assert w.events[-1]["reason"] == "grasped again"


def test_an_opening_high_in_free_space_is_a_drop_flagged_erbut():
    w = World(["blue", "blue"], [on_table(0.4, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0.1, 0.1])
    w.release()
    w.fall(0, on_table(0.4, 0.1), steps=4)
    w.wait(2.0)
    assert w.codes() == ["pickt", "drop", "erbut", "unresolved"], w.codes()
    assert w.events[1]["erbut"] and w.events[2]["t"] == w.events[1]["t"]

    w = World(["blue", "blue"], [on_table(0.4, 0.0), on_table(0.6, 0.0)])
    w.grasp(0)
    w.carry(0, [0, 0, 0.018])  # 1.8 cm over the table: something is below within 2 cm
    w.release()
    w.fall(0, on_table(0.4, 0.0), steps=2)
    w.wait(2.0)
    assert w.codes() == ["pickt", "drop", "unresolved"], w.codes()


def test_milestones_follow_a_towers_height():
    w = World(["blue"] * 3, [on_table(0.4, 0.0), on_table(0.5, 0.0), on_table(0.6, 0.0)])
    w.wait(0.5)
    for k, z in ((1, 3 * H), (2, 5 * H)):
        w.grasp(k)
        w.carry(k, [0, 0, 0.1])
        w.carry(k, [0.4 - w.p[k, 0], 0, 0])
        w.carry(k, [0, 0, z + 0.001 - w.p[k, 2]])
        w.release()
        w.move([0, 0, 0.1])
        w.wait(1.2)
    w.fall(2, on_table(0.4, 0.1))
    w.wait(1.5)
    codes = [c for c in w.codes() if c not in ("pickt", "release")]
    assert codes == ["place", "blue2", "place", "blue3", "tower", "erkno", "blue2"], w.codes()
