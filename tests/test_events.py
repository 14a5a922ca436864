"""The event detector on kinematic scripts: each event on a sequence that must produce it, and a
near miss that must not. (tests/test_study_sim.py runs some of them in the real simulation.)"""

import copy

import numpy as np
import pytest

from teleop_drake.study.runtime.events import (
    STACKING,
    BlockInfo,
    DetectorMemory,
    EventDetector,
    Observation,
    TaskSpec,
)

H = 0.016  # half of a 3.2 cm cube
R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper pointing down
DT = 1.0 / 30.0


class World:
    """Blocks as cubes at positions we move by hand, and a gripper; `step` makes an Observation
    (speeds from the motion since the last step) and feeds it to the detector with the memory it
    returned last time."""

    def __init__(self, colors, positions, task=STACKING):
        self.blocks = [BlockInfo(f"{c}_{k}", c, np.full(3, H)) for k, c in enumerate(colors)]
        self.p = np.array(positions, dtype=float)
        self.detector = EventDetector(self.blocks, task)
        self.memory = DetectorMemory()
        self.t, self.last = 0.0, self.p.copy()
        self.p_WG = np.array([0.5, 0.3, 0.3])
        self.opening, self.closed, self.assist = 0.04, False, False
        self.events = []

    def step(self, n=1, **suggestion):
        for _ in range(n):
            self.t += DT
            speed = np.linalg.norm(self.p - self.last, axis=1) / DT
            self.last = self.p.copy()
            obs = Observation(self.t, self.p.copy(), np.repeat(np.eye(3)[None], len(self.p), 0),
                              speed, R_DOWN, self.p_WG.copy(), self.opening, self.closed,
                              self.assist, **suggestion)
            self.memory, events = self.detector.update(self.memory, obs)
            self.events += events

    def codes(self):
        return [e["code"] for e in self.events]

    def hover_over(self, k):
        self.p_WG = self.p[k] + [0.0, 0.0, 0.005]

    def grasp(self, k):
        self.hover_over(k)
        self.closed = True
        for opening in np.linspace(0.04, H, 6):  # the fingers close and stop on the block
            self.opening = opening
            self.step()

    def carry(self, k, delta, steps=15):
        for _ in range(steps):
            self.p[k] += np.asarray(delta) / steps
            self.p_WG += np.asarray(delta) / steps
            self.step()

    def release(self):
        self.closed, self.opening = False, 0.04
        self.step()


def on_table(x, y):
    return [x, y, H]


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
    assert codes == ["pickt", "release", "place"], codes
    assert w.events[-1]["support"] == "blue_1" and w.events[-1]["tower_height"] == 2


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
    w.step(5)
    for _ in range(5):  # pushed off by the arm
        w.p[1] += [0.02, 0.0, 0.0]
        w.step()
    assert w.codes() == ["erkno"] and w.events[0]["was_on"] == "blue_0"

    w = World(["blue", "blue"], tower)
    w.step(5)
    w.grasp(1)
    w.carry(1, [0, 0, 0.05])
    w.carry(1, [0.1, 0, 0])
    assert "erkno" not in w.codes()


def test_towers_and_success_need_one_colour_and_a_second_of_stillness():
    def stack(x, colors):
        return [[x, 0.0, H + k * (2 * H + 0.0005)] for k in range(len(colors))]

    colors = ["blue"] * 3 + ["pink"] * 3
    w = World(colors, stack(0.5, colors[:3]) + stack(0.7, colors[3:]))
    w.step(20)
    assert w.codes() == []  # not a second yet
    w.step(15)
    assert w.codes() == ["tower", "tower", "success"]
    assert w.memory.success

    mixed = ["blue", "grey", "blue", "pink", "pink", "pink"]
    w = World(mixed, stack(0.5, mixed[:3]) + stack(0.7, mixed[3:]))
    w.step(60)
    assert w.codes() == ["tower"] and w.events[0]["color"] == "pink"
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
    assert w.codes() == ["tower", "success"]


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
