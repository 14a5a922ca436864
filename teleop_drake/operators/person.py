"""The model of a person at the device, without Drake: skill, what they believe they see, and the
decisions they take on it. The synthetic operator (`operators/synthetic.py`) runs these in every
condition alike: assistance changes what is on offer and where the arm goes, never how the person
decides to close or open the gripper.

A person's errors come in three kinds, each with its own parameter:
- perception: each attempt misjudges where the target is by a bias drawn once (`perception_noise`,
  `yaw_noise`; over a tower `place_noise`, where it believes the top is beside the block it holds),
  plus a small jitter on every look (`look_noise`);
- motion: a servo with reaction delay, gain, speed and slowly varying velocity noise;
- slips, per opportunity: closing early (`early_close`: before the gripper has settled, or out of
  patience wherever it is), letting go of
  assist before the arm is there (`early_release`), following a ghost on another block
  (`wrong_ghost`), pressing assist with nothing on offer (`idle_assist`), pressing the gripper button
  instead of assist while holding a block (`wrong_button`).
Practice (`learning`) shrinks the errors over a person's trials, so order effects can appear.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from teleop_drake.robot.geometry import FINGER_BOX_SIZE, Z_HF, Z_HG

GRASP_DEPTH = 0.015  # m the gripper centre goes below a block's top (the assist's grasp depth too)
STILL_SPEED = 0.004  # m/s: below this the gripper seems still
TIME_EPS = 1e-6  # s
GIVE_UP_FACTOR = 3.0  # out of patience, it still acts this many tolerances off sideways
FINGERTIP = Z_HF + FINGER_BOX_SIZE[2] - Z_HG  # m the fingertips reach beyond the gripper centre


@dataclass(frozen=True)
class Skill:
    """One person's parameters. Distances in metres, angles in radians, times in seconds; the slips
    are probabilities per opportunity (per attempt, or per press)."""

    speed: float = 0.75  # fraction of full deflection it uses
    gain: float = 8.0  # deflection per metre of error (and per radian)
    delay: float = 0.25  # between seeing and acting
    velocity_noise: float = 0.2  # relative, per axis, slowly varying
    perception_noise: float = 0.0035  # per attempt: where it believes the target is (x, y; z half)
    # per placement: where it believes the tower's top is, beside the block it holds (x, y; z half)
    place_noise: float = 0.0035
    yaw_noise: float = np.deg2rad(5)  # per attempt: the target's yaw
    look_noise: float = 0.001  # per look
    grasp_tolerance: float = 0.006  # how far off a grasp or a placement it still calls aligned
    settle: float = 0.3  # how long the gripper must seem still before it closes or opens
    patience: float = 3.0  # waiting for a ghost, or for an alignment, before going on without
    place_clearance: float = 0.005  # above the support it opens the gripper at, by itself
    early_close: float = 0.05
    early_release: float = 0.05
    wrong_ghost: float = 0.1
    idle_assist: float = 0.1
    wrong_button: float = 0.02
    learning: float = 0.1  # fraction of its errors it loses with each earlier trial

    ERRORS = ("velocity_noise", "perception_noise", "place_noise", "yaw_noise", "look_noise",
              "early_close", "early_release", "wrong_ghost", "idle_assist", "wrong_button")

    def practised(self, trials: int) -> Skill:
        """This person after `trials` earlier trials: every error shrunk by (1 - learning)^trials."""
        factor = (1.0 - self.learning) ** max(int(trials), 0)
        return dataclasses.replace(self, **{name: getattr(self, name) * factor for name in self.ERRORS})


SKILLS = {
    "novice": Skill(speed=0.6, gain=10.0, delay=0.35, velocity_noise=0.35, perception_noise=0.006,
                    place_noise=0.006, yaw_noise=np.deg2rad(8), patience=4.0, place_clearance=0.008,
                    early_close=0.1, early_release=0.1, wrong_ghost=0.2, idle_assist=0.2, wrong_button=0.04),
    "intermediate": Skill(),
    "expert": Skill(speed=0.9, gain=7.0, delay=0.18, velocity_noise=0.1, perception_noise=0.002,
                    place_noise=0.002, yaw_noise=np.deg2rad(3), patience=2.5, place_clearance=0.003,
                    early_close=0.02, early_release=0.02, wrong_ghost=0.05, idle_assist=0.05,
                    wrong_button=0.01),
    # Fitted on con alone against the paper's con figures (docs/simstudy/calibration.md):
    # `scripts/calibrate_operator.py`, 32 five-minute con trials on the study's scene in two grid
    # rounds, the best grid point refined on the fitted models.
    "calibrated": Skill(perception_noise=0.017, place_noise=0.0015, early_close=0.05),
    # The positive control: no noise, no slips, no learning; still a servo with a short delay.
    "noise_free": Skill(speed=0.9, delay=0.05, velocity_noise=0.0, perception_noise=0.0,
                        place_noise=0.0, yaw_noise=0.0, look_noise=0.0, early_close=0.0, early_release=0.0,
                        wrong_ghost=0.0, idle_assist=0.0, wrong_button=0.0, learning=0.0),
}


def parse_skill(spec: str) -> Skill:
    """A skill from `NAME[,FIELD=VALUE...]`, e.g. "calibrated,patience=2,perception_noise=0.004".
    Raises ValueError naming what is wrong and what is valid."""
    name, *overrides = [part.strip() for part in str(spec).split(",")]
    if name not in SKILLS:
        raise ValueError(f"unknown synthetic skill '{name}'; use one of {', '.join(SKILLS)}")
    fields = {f.name for f in dataclasses.fields(Skill)}
    changes = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"bad skill override '{item}' in '{spec}'; use FIELD=VALUE with FIELD one "
                             f"of {', '.join(sorted(fields))}")
        try:
            changes[key] = float(value)
        except ValueError:
            raise ValueError(f"skill override '{item}': '{value}' is not a number") from None
        if not np.isfinite(changes[key]) or changes[key] < 0:
            raise ValueError(f"skill override '{item}': must be a finite number >= 0")
    return dataclasses.replace(SKILLS[name], **changes)


@dataclass(frozen=True)
class Slips:
    """The slips drawn for one attempt (each True with its skill's probability)."""

    early_close: bool = False
    early_release: bool = False
    wrong_ghost: bool = False
    idle_assist: bool = False
    wrong_button: bool = False

    @staticmethod
    def draw(skill: Skill, rng: np.random.Generator) -> Slips:
        return Slips(*(bool(rng.random() < getattr(skill, f.name)) for f in dataclasses.fields(Slips)))


class Decision(StrEnum):
    WAIT = "wait"  # keep going as it is
    ACT = "act"  # close the gripper (grasp), or open it (placement)
    ADJUST = "adjust"  # still, but not aligned: correct by itself
    GIVE_UP = "give_up"  # patience spent far from aligned: back off and try again


def grasp_error(p_GB: np.ndarray, extent_G: np.ndarray) -> np.ndarray:
    """How far (x, y, depth) a grasp is from the one a person aims for: the block's centre on the
    gripper's axis, its near face `GRASP_DEPTH` above the gripper centre. `p_GB`: the block centre
    in the gripper frame (z along the approach); `extent_G`: the block's extent along the gripper
    axes. Any orientation: a grasp from the side is judged as one from above."""
    top = p_GB[2] - extent_G[2] / 2  # the near face, on the approach axis (negative: behind G)
    # Deep enough to hold and no deeper than the block: past its far face the fingers hold nothing.
    depth = -top
    depth_error = min(depth - GRASP_DEPTH, 0.0) + max(depth - (extent_G[2] - 0.005), 0.0)
    return np.array([p_GB[0], p_GB[1], depth_error])


def place_error(p_WB: np.ndarray, bottom_W: float, p_WS: np.ndarray, clearance: float) -> np.ndarray:
    """How far (x, y, height) a held block is from where a person lets go of it: centred over the
    support's top centre `p_WS`, its bottom between touching and `clearance` above."""
    gap = bottom_W - p_WS[2]
    return np.array([p_WB[0] - p_WS[0], p_WB[1] - p_WS[1], max(gap - clearance, 0.0) + min(gap, 0.0)])


def decide(error: np.ndarray, still_for: float, waited: float, skill: Skill, slips: Slips,
           placing: bool = False) -> Decision:
    """The one rule by which a person closes the gripper on a block or opens it over a support
    (`placing`), in every condition: act once the perceived `error` is within tolerance and the
    gripper has seemed still for `settle` (a hasty person: within twice the tolerance, without
    waiting); once its patience is spent, act anyway if it is nearly there or hasty, else give up;
    when the gripper is still but not aligned, correct by itself. Nearly there: for a grasp, within
    `GIVE_UP_FACTOR` tolerances sideways and the fingertips past the block's near face; over a
    support only aligned but not yet settled, within one tolerance sideways and one
    `place_clearance` above it: a person does not let go of a block they can see is off (with the
    grasp's margins, 18 mm sideways and 24 mm up, blocks were let go of hanging over the edge of
    the tower: 42% of the place failures of the first restarted study's trials fell from more
    than 2 cm, and 8 to 14 mm off was still enough to topple them)."""
    tolerance = skill.grasp_tolerance * (2.0 if slips.early_close else 1.0)
    off = float(np.max(np.abs(error)))
    # Times are sums of update periods: compare them with a margin for their rounding.
    still_for, waited = still_for + TIME_EPS, waited + TIME_EPS
    settled = still_for >= (0.0 if slips.early_close else skill.settle)
    if off <= tolerance and settled:
        return Decision.ACT
    if waited >= skill.patience:
        sideways, height = GIVE_UP_FACTOR * tolerance, GRASP_DEPTH + FINGERTIP
        if placing:
            sideways, height = tolerance, skill.place_clearance
        nearly = np.max(np.abs(error[:2])) <= sideways and abs(error[2]) <= height
        return Decision.ACT if nearly or slips.early_close else Decision.GIVE_UP
    if still_for >= skill.settle and off > tolerance:
        return Decision.ADJUST
    return Decision.WAIT


# The geometry a person reads off the scene ---------------------------------------------------------
def block_top(p_WB, R_WB, size) -> np.ndarray:
    """The centre of a block's top face (world z up)."""
    return p_WB + [0.0, 0.0, (np.abs(R_WB) @ size)[2] / 2]


def block_yaw(R_WB: np.ndarray) -> float:
    """The yaw of a block's horizontal face axes (mod 90 degrees)."""
    up = int(np.argmax(np.abs(R_WB[2, :])))
    side = R_WB[:, (up + 1) % 3]
    return float(np.arctan2(side[1], side[0]))


def nearest_yaw(target: float, current: float, period: float = np.pi / 2) -> float:
    return current + (target - current + period / 2) % period - period / 2


def clear_finger_yaw(face_yaw: float, p_W: np.ndarray, others_W: np.ndarray, others_radius,
                     reach: float, neutral: float = 0.0, resolution: float = 0.005) -> float:
    """The gripper yaw (top-down, R_z(yaw) R_DOWN) a person picks to grasp or set down a block
    whose faces are at `face_yaw` (mod 90 degrees) at `p_W`: of the four that fit the faces, the
    one whose fingers (at `reach` either side of p_W along y_G = (sin yaw, -cos yaw)) have the most
    room from the other blocks (centres `others_W`, (n, 2 or 3), less their horizontal half
    extents `others_radius`; to `resolution`), and of those the one nearest `neutral` (a
    comfortable wrist: the yaw nearest the wrist's current one wound joint 7 to its limit,
    attempt after attempt)."""
    others = np.asarray(others_W, float).reshape(len(others_W), -1)[:, :2] if len(others_W) else None
    radius = np.asarray(others_radius, float)

    def room(yaw: float) -> float:
        if others is None:
            return 1.0
        d = reach * np.array([np.sin(yaw), -np.cos(yaw)])
        fingers = np.array([p_W[:2] + d, p_W[:2] - d])
        gaps = np.linalg.norm(others[None, :, :] - fingers[:, None, :], axis=2) - radius[None, :]
        return float(min(np.min(gaps), 1.0))

    candidates = [nearest_yaw(face_yaw, neutral) + k * np.pi / 2 for k in range(4)]
    return max(candidates, key=lambda yaw: (np.floor(room(yaw) / resolution), -abs(yaw - neutral)))


def nearest_neighbour_offset(p_WB: np.ndarray, k: int) -> np.ndarray:
    """Block k's horizontal offset (x, y) from the nearest other block."""
    d = p_WB[k, :2] - np.delete(p_WB[:, :2], k, axis=0)
    return d[np.argmin(np.linalg.norm(d, axis=1))]


def isolation(p_WB: np.ndarray, k: int) -> float:
    """How far block k is from its nearest neighbour, horizontally."""
    return float(np.linalg.norm(nearest_neighbour_offset(p_WB, k)))


def away_from_neighbour(p_WB: np.ndarray, k: int) -> np.ndarray:
    """The horizontal unit vector (3,) from block k's nearest neighbour toward block k."""
    away = nearest_neighbour_offset(p_WB, k)
    return np.r_[away / max(np.linalg.norm(away), 1e-9), 0.0]
