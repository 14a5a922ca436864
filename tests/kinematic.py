"""Kinematic scripts for the event detector: cubes moved by hand and a gripper, each step an
Observation fed to the detector with the memory it returned last time. Used by test_events.py (as
Python) and test_corpus.py (scripts stored as data in tests/corpus/)."""

from __future__ import annotations

import numpy as np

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
OPEN = 0.04  # m per finger


class World:
    """Cubes at positions we move by hand, and a gripper; `step` makes an Observation (speeds from
    the motion since the last step) and feeds it to the detector. Blocks are named by colour in
    order, as the clutter names them (blue_0, blue_1, grey_0, ...)."""

    def __init__(self, colors, positions, task=STACKING, dt=DT):
        counts: dict[str, int] = {}
        self.blocks = []
        for c in colors:
            self.blocks.append(BlockInfo(f"{c}_{counts.get(c, 0)}", c, np.full(3, H)))
            counts[c] = counts.get(c, 0) + 1
        self.p = np.array(positions, dtype=float)
        self.detector = EventDetector(self.blocks, task)
        self.memory = DetectorMemory()
        self.dt = dt
        self.t, self.last = 0.0, self.p.copy()
        self.p_WG = np.array([0.5, 0.3, 0.3])
        self.opening, self.closed, self.assist = OPEN, False, False
        self.offer: dict = {}  # suggestion fields of Observation, held until changed
        self.events: list[dict] = []

    def step(self, n=1, **suggestion):
        for _ in range(n):
            self.t += self.dt
            speed = np.linalg.norm(self.p - self.last, axis=1) / self.dt
            self.last = self.p.copy()
            obs = Observation(self.t, self.p.copy(), np.repeat(np.eye(3)[None], len(self.p), 0),
                              speed, R_DOWN, self.p_WG.copy(), self.opening, self.closed,
                              self.assist, **{**self.offer, **suggestion})
            self.memory, events = self.detector.update(self.memory, obs)
            self.events += events

    def wait(self, seconds):
        self.step(int(round(seconds / self.dt)))

    def codes(self):
        return [e["code"] for e in self.events]

    def hover_over(self, k):
        self.p_WG = self.p[k] + [0.0, 0.0, 0.005]

    def grasp(self, k):
        """The gripper over block k closes; the fingers stop on the block."""
        self.hover_over(k)
        self.closed = True
        for opening in np.linspace(OPEN, H, 6):
            self.opening = opening
            self.step()
        self.step()  # stopped on it

    def close_on_air(self):
        """The gripper closes where it is, on nothing: the fingers shut."""
        self.closed = True
        for opening in np.linspace(OPEN, 0.0, 8):
            self.opening = opening
            self.step()

    def carry(self, k, delta, steps=15):
        """Block k moves with the gripper, `delta` in `steps` steps."""
        for _ in range(steps):
            self.p[k] += np.asarray(delta) / steps
            self.p_WG += np.asarray(delta) / steps
            self.step()

    def move(self, delta, steps=15):
        """The gripper alone moves."""
        for _ in range(steps):
            self.p_WG += np.asarray(delta) / steps
            self.step()

    def push(self, k, delta, steps=5):
        """Block k (or the blocks of a list) moves by itself (pushed, falling): `delta` in `steps`
        steps."""
        for _ in range(steps):
            self.p[np.atleast_1d(k)] += np.asarray(delta) / steps
            self.step()

    def fall(self, k, to, steps=5):
        """Block k moves in a straight line to `to` in `steps` steps."""
        self.push(k, np.asarray(to, dtype=float) - self.p[k], steps)

    def slip(self, k, delta, steps=5):
        """Block k leaves the closed fingers by `delta`; the fingers shut on nothing."""
        self.opening = 0.0
        self.push(k, delta, steps)

    def release(self):
        self.closed, self.opening = False, OPEN
        self.step()

    def set_assist(self, on):
        self.assist = bool(on)
        self.step()

    def set_offer(self, **fields):
        """The suggestion on offer from now on (Observation's suggestion_* fields, by suffix)."""
        self.offer = {f"suggestion_{k}": (np.asarray(v, dtype=float) if k == "p_WO" else v)
                      for k, v in fields.items()}


def table(x, y):
    return [x, y, H]


def world_from_episode(episode: dict) -> World:
    """The World of a corpus episode: `blocks` are {color, at: [x, y] on the table or [x, y, z]}."""
    task = episode.get("task", {})
    task = TaskSpec(tuple(task.get("colors", STACKING.colors)), task.get("height", STACKING.height))
    colors = [b["color"] for b in episode["blocks"]]
    positions = [b["at"] if len(b["at"]) == 3 else table(*b["at"]) for b in episode["blocks"]]
    return World(colors, positions, task, dt=episode.get("dt", 0.05))


def run_episode(episode: dict) -> World:
    """Plays a kinematic episode's `script`: a list of {op: World method, its arguments}."""
    w = world_from_episode(episode)
    for line in episode["script"]:
        args = dict(line)
        getattr(w, args.pop("op"))(**args)
    return w
