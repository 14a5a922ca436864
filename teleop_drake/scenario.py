"""Scenario configuration: dataclasses loaded from YAML, with errors that name the key.

A scenario is data. `load_scenario` reads a YAML file (or a name from `models/scenarios/`) into a
`Scenario` with Drake's `yaml_load_typed`, after a structural check of our own that reports the full
key path of anything unknown or mistyped (Drake's loader reports e.g. "could not convert string to
float" without saying which key), and a semantic check of ranges.
"""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from teleop_drake.assist.grasp import GraspConfig
from teleop_drake.assist.place import PlaceConfig
from teleop_drake.errors import UsageError

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "models" / "scenarios"
CLUTTER_CONFIGS = ("1", "2", "3", "random")
CONDITIONS = ("con", "imp", "exp")


class ScenarioError(UsageError):
    """A scenario file that cannot be used; the message names the file, the key and the fix."""


@dataclass
class TableConfig:
    """A box table whose top surface is the plane z = 0; the robot base stands on it at the origin."""

    size: list[float] = field(default_factory=lambda: [1.3, 1.4, 0.05])
    center_xy: list[float] = field(default_factory=lambda: [0.4, 0.0])
    friction: float = 0.4
    rgba: list[float] = field(default_factory=lambda: [0.55, 0.42, 0.30, 1.0])


@dataclass
class ClutterConfig:
    """Blocks in units of `unit` metres: 3 blue and 3 pink task blocks among grey distractors.

    `sizes` are the block shapes in units (the paper's five varieties). Each clutter configuration has
    a fixed seed, so the same configuration always gives the same blocks and poses.
    """

    unit: float = 0.032
    sizes: list[list[int]] = field(
        default_factory=lambda: [[1, 1, 1], [1, 1, 2], [1, 2, 2], [1, 1, 4], [2, 2, 4]]
    )
    task_block_size: list[int] = field(default_factory=lambda: [1, 1, 1])
    num_task_blocks_per_color: int = 3
    num_distractors: int = 28
    # Region of the table (world x, y) in which block centres are sampled.
    region_min: list[float] = field(default_factory=lambda: [0.35, -0.32])
    region_max: list[float] = field(default_factory=lambda: [0.72, 0.32])
    # Minimum gap between block footprints when sampled (they then settle under gravity).
    min_gap: float = 0.004
    seeds: dict[str, int] = field(default_factory=lambda: {"1": 101, "2": 202, "3": 303})
    density: float = 650.0  # kg/m^3, beech/maple wood
    friction: float = 0.5
    settle_time: float = 0.4  # s simulated before the operator takes over


@dataclass
class RobotConfig:
    """The Panda: start posture, joint PD gains (SAP implicit PD), gripper force and pads."""

    q0: list[float] = field(
        default_factory=lambda: [0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785]
    )
    kp: list[float] = field(
        default_factory=lambda: [3000.0, 3000.0, 3000.0, 3000.0, 1200.0, 1200.0, 600.0]
    )
    kd: list[float] = field(
        default_factory=lambda: [150.0, 150.0, 120.0, 120.0, 40.0, 40.0, 20.0]
    )
    finger_open: float = 0.04  # m, each finger (so 8 cm between pads)
    finger_kp: float = 2500.0
    finger_kd: float = 40.0
    finger_effort_limit: float = 60.0  # N per finger (the Panda hand's continuous force is 70 N)
    finger_speed: float = 0.1  # m/s per finger when opening or closing
    pad_friction: float = 1.0


@dataclass
class ControlConfig:
    """Twist scaling, the pose-goal integrator, the SE(3) low-pass filter and differential IK."""

    period: float = 0.01  # s, rate of integrator, filter and differential IK
    max_linear_speed: float = 0.15  # m/s at full deflection
    max_angular_speed: float = 0.8  # rad/s at full deflection
    max_goal_lead_distance: float = 0.05  # m the goal may run ahead of the measured gripper
    max_goal_lead_angle: float = 0.35  # rad
    filter_time_constant: float = 0.05  # s; alpha = 1 - exp(-period / tau)
    home_speed: float = 0.15  # m/s, also scales the angular homing rate
    # 1/s: the null space (elbow swivel) goes to the nominal posture with a ~1 s time constant, so
    # an assisted approach ends in the configuration the reachability check found.
    joint_centering_gain: float = 1.0
    start_frame: str = "world"  # "world" (workspace view) or "gripper" (wrist view)


@dataclass
class InputConfig:
    """Operator device settings shared by all sources (values are normalised to [-1, 1])."""

    dead_band: float = 0.08
    linear_sensitivity: float = 1.0
    angular_sensitivity: float = 1.0
    spacemouse_poll_period: float = 0.005  # s, background reader
    keyboard_hold_time: float = 0.55  # s a key press stays active (covers the OS key-repeat delay)


@dataclass
class MeshcatConfig:
    port: int = 7000
    host: str = "localhost"
    publish_period: float = 1.0 / 30.0
    # Behind the robot's right shoulder, so the arm does not hide the clutter. The workspace control
    # frame follows this camera's yaw (see control.twist_integrator.workspace_device_rotation).
    workspace_camera_position: list[float] = field(default_factory=lambda: [-0.3, -0.5, 1.0])
    workspace_camera_target: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.0])


@dataclass
class AssistConfig:
    """Assistance: which condition runs, how often, on which device, and the grasp search."""

    condition: str = "exp"  # "con": none; "imp": inferred from the motion; "exp": explicit pointing
    period: float = 1.0 / 30.0
    device: str = "auto"  # collision kernels on "cpu", "cuda", or "auto" (cuda when available)
    linear_speed: float = 0.12  # m/s while assist drives
    angular_speed: float = 0.8  # rad/s
    check_reachability: bool = True  # offer only suggestions with collision-free IK (and standoff)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    place: PlaceConfig = field(default_factory=PlaceConfig)


@dataclass
class Scenario:
    name: str = "default"
    time_step: float = 0.003
    table: TableConfig = field(default_factory=TableConfig)
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    input: InputConfig = field(default_factory=InputConfig)
    meshcat: MeshcatConfig = field(default_factory=MeshcatConfig)
    assist: AssistConfig = field(default_factory=AssistConfig)

    def with_assist(self, **changes) -> "Scenario":
        """A copy with these `assist` fields changed (condition, device, ...). A loaded scenario is
        never changed in place: derived settings are new values, so no caller sees another's."""
        return dataclasses.replace(self, assist=dataclasses.replace(self.assist, **changes))


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path to an existing file, or the name of a file in models/scenarios/ (".yaml" optional)."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ScenarioError(f"Scenario file '{path}' does not exist.")
        return path
    candidate = SCENARIO_DIR / f"{name_or_path}.yaml"
    if candidate.is_file():
        return candidate
    known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")))
    raise ScenarioError(
        f"Unknown scenario '{name_or_path}'. Give a YAML file path or one of: {known}."
    )


def load_scenario(name_or_path: str = "default") -> Scenario:
    path = resolve_scenario_path(name_or_path)
    text = path.read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"{path}: malformed YAML: {e}") from None
    return scenario_from_dict(data if data is not None else {}, source=str(path))


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    try:
        check_structure(Scenario, data, path="")
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None
    scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(data), defaults=Scenario())
    problems = validate(scenario)
    if problems:
        raise ScenarioError(f"{source}: " + "; ".join(problems))
    return scenario


def check_structure(schema, value, path: str) -> None:
    """Checks `value` against the type annotation `schema`, naming the key path of the first error."""
    where = path or "<top level>"
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            raise ScenarioError(f"'{where}' must be a mapping, got {value!r}.")
        hints = typing.get_type_hints(schema)
        names = {f.name for f in dataclasses.fields(schema)}
        for key, item in value.items():
            key_path = f"{path}.{key}" if path else str(key)
            if key not in names:
                raise ScenarioError(
                    f"unknown key '{key_path}'; valid keys here are: {', '.join(sorted(names))}."
                )
            check_structure(hints[key], item, key_path)
        return
    origin = typing.get_origin(schema)
    if origin is list:
        (item_type,) = typing.get_args(schema)
        if not isinstance(value, list):
            raise ScenarioError(f"'{where}' must be a list, got {value!r}.")
        for i, item in enumerate(value):
            check_structure(item_type, item, f"{where}[{i}]")
        return
    if origin is dict:
        key_type, item_type = typing.get_args(schema)
        if not isinstance(value, dict):
            raise ScenarioError(f"'{where}' must be a mapping, got {value!r}.")
        for key, item in value.items():
            if key_type is str and not isinstance(key, str):
                raise ScenarioError(f"'{where}' keys must be strings (quote them), got {key!r}.")
            check_structure(item_type, item, f"{where}.{key}")
        return
    ok = {
        float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        str: lambda v: isinstance(v, str),
        bool: lambda v: isinstance(v, bool),
    }[schema](value)
    if not ok:
        raise ScenarioError(f"'{where}' must be a {schema.__name__}, got {value!r}.")


def validate(s: Scenario) -> list[str]:
    """Semantic checks; returns a list of problems, each naming its key."""
    problems = []

    def need(condition: bool, message: str):
        if not condition:
            problems.append(message)

    def finite(values) -> bool:
        return all(math.isfinite(v) for v in values)

    need(0 < s.time_step <= 0.01, "time_step must be in (0, 0.01] s")
    need(len(s.table.size) == 3 and min(s.table.size) > 0, "table.size must be 3 positive numbers")
    need(len(s.table.center_xy) == 2, "table.center_xy must be 2 numbers")
    need(len(s.table.rgba) == 4, "table.rgba must be 4 numbers")
    c = s.clutter
    need(c.unit > 0, "clutter.unit must be positive")
    need(all(len(x) == 3 and min(x) > 0 for x in c.sizes), "clutter.sizes must be [a, b, c] units > 0")
    need(len(c.task_block_size) == 3, "clutter.task_block_size must be 3 integers")
    need(c.num_distractors >= 0, "clutter.num_distractors must be >= 0")
    need(c.num_task_blocks_per_color >= 0, "clutter.num_task_blocks_per_color must be >= 0")
    need(len(c.region_min) == 2 and len(c.region_max) == 2, "clutter.region_min/max must be [x, y]")
    if len(c.region_min) == 2 and len(c.region_max) == 2:
        need(all(a < b for a, b in zip(c.region_min, c.region_max)),
             "clutter.region_min must be below clutter.region_max")
    for key in ("1", "2", "3"):
        need(key in c.seeds, f"clutter.seeds must give a seed for configuration '{key}'")
    need(c.density > 0 and c.friction > 0, "clutter.density and clutter.friction must be positive")
    r = s.robot
    for key in ("q0", "kp", "kd"):
        values = getattr(r, key)
        need(len(values) == 7 and finite(values), f"robot.{key} must be 7 finite numbers")
    need(0 < r.finger_open <= 0.04, "robot.finger_open must be in (0, 0.04] m")
    k = s.control
    need(0 < k.period <= 0.05, "control.period must be in (0, 0.05] s")
    need(k.filter_time_constant >= 0, "control.filter_time_constant must be >= 0")
    need(k.start_frame in ("world", "gripper"), "control.start_frame must be 'world' or 'gripper'")
    need(0 <= s.input.dead_band < 1, "input.dead_band must be in [0, 1)")
    need(0 < s.meshcat.port < 65536, "meshcat.port must be a TCP port number")
    a = s.assist
    need(a.condition in CONDITIONS, f"assist.condition must be one of {', '.join(CONDITIONS)}")
    need(a.device in ("auto", "cpu", "cuda"), "assist.device must be 'auto', 'cpu' or 'cuda'")
    need(0 < a.period <= 1.0, "assist.period must be in (0, 1] s")
    need(a.grasp.pattern.yaw_count > 0, "assist.grasp.pattern.yaw_count must be positive")
    return problems
