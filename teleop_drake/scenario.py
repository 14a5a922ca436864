"""Scenario configuration: dataclasses loaded from YAML, with errors that name the key.

A scenario is data. `load_scenario` reads a YAML file (or a name from `models/scenarios/`) into a
`Scenario` with Drake's `yaml_load_typed`, after a structural check of our own that reports the full
key path of anything unknown or mistyped (Drake's loader reports e.g. "could not convert string to
float" without saying which key), and semantic checks: every number must be finite and lie in the
range its field declares (metadata "range", see `Range`; a test checks that every numeric field has
one), so that a value which loads but would break the run (NaN in a Drake system, a negative speed
that reverses the controls) is reported with its key instead.
"""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.

import dataclasses
import math
import re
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

    size: list[float] = field(default_factory=lambda: [1.3, 1.4, 0.05], metadata={"range": "(0, 5] m"})
    center_xy: list[float] = field(default_factory=lambda: [0.4, 0.0], metadata={"range": "[-2, 2] m"})
    friction: float = field(default=0.4, metadata={"range": "(0, 2]"})
    rgba: list[float] = field(default_factory=lambda: [0.55, 0.42, 0.30, 1.0],
                              metadata={"range": "[0, 1]"})


@dataclass
class ClutterConfig:
    """Blocks in units of `unit` metres: 3 blue and 3 pink task blocks among grey distractors.

    `sizes` are the block shapes in units (the paper's five varieties). Each clutter configuration has
    a fixed seed, so the same configuration always gives the same blocks and poses.
    """

    unit: float = field(default=0.032, metadata={"range": "(0, 0.1] m"})
    sizes: list[list[int]] = field(
        default_factory=lambda: [[1, 1, 1], [1, 1, 2], [1, 2, 2], [1, 1, 4], [2, 2, 4]],
        metadata={"range": "[1, 8] units"},
    )
    task_block_size: list[int] = field(default_factory=lambda: [1, 1, 1],
                                       metadata={"range": "[1, 8] units"})
    num_task_blocks_per_color: int = field(default=3, metadata={"range": "[0, 20]"})
    num_distractors: int = field(default=28, metadata={"range": "[0, 200]"})
    # Region of the table (world x, y) in which block centres are sampled.
    region_min: list[float] = field(default_factory=lambda: [0.35, -0.32], metadata={"range": "[-2, 2] m"})
    region_max: list[float] = field(default_factory=lambda: [0.72, 0.32], metadata={"range": "[-2, 2] m"})
    # Minimum gap between block footprints when sampled (they then settle under gravity).
    min_gap: float = field(default=0.004, metadata={"range": "[0, 0.1] m"})
    # numpy's generators take seeds >= 0; "random" draws them below 2**31 too.
    seeds: dict[str, int] = field(default_factory=lambda: {"1": 101, "2": 202, "3": 303},
                                  metadata={"range": "[0, 2147483647]"})
    density: float = field(default=650.0, metadata={"range": "(0, 20000] kg/m^3"})  # beech/maple wood
    friction: float = field(default=0.5, metadata={"range": "(0, 2]"})
    # Simulated before the operator takes over.
    settle_time: float = field(default=0.4, metadata={"range": "[0, 10] s"})


@dataclass
class RobotConfig:
    """The Panda: start posture, joint PD gains (SAP implicit PD), gripper force and pads."""

    # The range spans all seven joints' limits (joint 4 reaches -3.07, joint 6 3.75).
    q0: list[float] = field(
        default_factory=lambda: [0.0, -0.35, 0.0, -2.3, 0.0, 1.95, 0.785],
        metadata={"range": "[-3.0718, 3.7525] rad"},
    )
    kp: list[float] = field(
        default_factory=lambda: [3000.0, 3000.0, 3000.0, 3000.0, 1200.0, 1200.0, 600.0],
        metadata={"range": "(0, 100000] Nm/rad"},
    )
    kd: list[float] = field(
        default_factory=lambda: [150.0, 150.0, 120.0, 120.0, 40.0, 40.0, 20.0],
        metadata={"range": "[0, 10000] Nm s/rad"},
    )
    # Each finger (so 8 cm between pads); the Panda hand opens no wider.
    finger_open: float = field(default=0.04, metadata={"range": "(0, 0.04] m"})
    finger_kp: float = field(default=2500.0, metadata={"range": "(0, 100000] N/m"})
    finger_kd: float = field(default=40.0, metadata={"range": "[0, 10000] N s/m"})
    # Per finger (the Panda hand's continuous force is 70 N).
    finger_effort_limit: float = field(default=60.0, metadata={"range": "(0, 200] N"})
    # Per finger when opening or closing.
    finger_speed: float = field(default=0.1, metadata={"range": "(0, 1] m/s"})
    pad_friction: float = field(default=1.0, metadata={"range": "(0, 2]"})


@dataclass
class ControlConfig:
    """Twist scaling, the pose-goal integrator, the SE(3) low-pass filter and differential IK."""

    # Rate of integrator, filter and differential IK.
    period: float = field(default=0.01, metadata={"range": "(0, 0.05] s"})
    # At full deflection; a negative speed would reverse the controls.
    max_linear_speed: float = field(default=0.15, metadata={"range": "(0, 2] m/s"})
    max_angular_speed: float = field(default=0.8, metadata={"range": "(0, 10] rad/s"})
    # How far the goal may run ahead of the measured gripper.
    max_goal_lead_distance: float = field(default=0.05, metadata={"range": "(0, 0.5] m"})
    max_goal_lead_angle: float = field(default=0.35, metadata={"range": "(0, 3.1416] rad"})
    # alpha = 1 - exp(-period / tau); 0: no filtering.
    filter_time_constant: float = field(default=0.05, metadata={"range": "[0, 1] s"})
    # Also scales the angular homing rate.
    home_speed: float = field(default=0.15, metadata={"range": "(0, 2] m/s"})
    # The null space (elbow swivel) goes to the nominal posture with a ~1 s time constant, so an
    # assisted approach ends in the configuration the reachability check found.
    joint_centering_gain: float = field(default=1.0, metadata={"range": "[0, 50] 1/s"})
    start_frame: str = "world"  # "world" (workspace view) or "gripper" (wrist view)


@dataclass
class InputConfig:
    """Operator device settings shared by all sources (values are normalised to [-1, 1])."""

    dead_band: float = field(default=0.08, metadata={"range": "[0, 1)"})
    # Gains on the device's deflection; a negative one would reverse the controls.
    linear_sensitivity: float = field(default=1.0, metadata={"range": "(0, 10]"})
    angular_sensitivity: float = field(default=1.0, metadata={"range": "(0, 10]"})
    # Of the background SpaceMouse reader.
    spacemouse_poll_period: float = field(default=0.005, metadata={"range": "(0, 0.1] s"})
    # How long a key press stays active (covers the OS key-repeat delay); 0 or less: keys do nothing.
    keyboard_hold_time: float = field(default=0.55, metadata={"range": "(0, 2] s"})


@dataclass
class MeshcatConfig:
    # A session listens on port to port + 3 (views, two-view page, questionnaires); ports below
    # 1024 need root.
    port: int = field(default=7000, metadata={"range": "[1024, 65532]"})
    host: str = "localhost"
    publish_period: float = field(default=1.0 / 30.0, metadata={"range": "(0, 1] s"})
    # Behind the robot's right shoulder, so the arm does not hide the clutter. The workspace control
    # frame follows this camera's yaw (see control.twist_integrator.workspace_device_rotation).
    workspace_camera_position: list[float] = field(default_factory=lambda: [-0.3, -0.5, 1.0],
                                                   metadata={"range": "[-10, 10] m"})
    workspace_camera_target: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.0],
                                                 metadata={"range": "[-10, 10] m"})


@dataclass
class AssistConfig:
    """Assistance: which condition runs, how often, on which device, and the grasp search."""

    condition: str = "exp"  # "con": none; "imp": inferred from the motion; "exp": explicit pointing
    period: float = field(default=1.0 / 30.0, metadata={"range": "(0, 1] s"})
    device: str = "auto"  # collision kernels on "cpu", "cuda", or "auto" (cuda when available)
    # While assist drives.
    linear_speed: float = field(default=0.12, metadata={"range": "(0, 2] m/s"})
    angular_speed: float = field(default=0.8, metadata={"range": "(0, 10] rad/s"})
    check_reachability: bool = True  # offer only suggestions with collision-free IK (and standoff)
    # False: offer the best-scored candidate near the anchor whether it collides or not (the study's
    # negative control). Explicit assistance (exp) only; the reach check then solves IK alone.
    collision_filter: bool = True
    grasp: GraspConfig = field(default_factory=GraspConfig)
    place: PlaceConfig = field(default_factory=PlaceConfig)


@dataclass
class PhysicsConfig:
    """Simulation shortcuts that leave what the operator sees and can do as it is (see
    teleop_drake/sleep.py)."""

    # Lock the floating joints of blocks that rest far from the robot and from moving blocks (SAP
    # then drops them), and take the farthest out of the broad phase; they wake before anything
    # comes near.
    sleep_resting_blocks: bool = False
    # How often the sleep decision is made and applied; the wake distances grow with it.
    sleep_period: float = field(default=0.02, metadata={"range": "(0, 0.1] s"})
    # How long a block must rest before it may sleep.
    sleep_rest_time: float = field(default=0.25, metadata={"range": "(0, 10] s"})
    # From the robot's geometry, beyond what it can travel before the next decision applies.
    sleep_wake_distance: float = field(default=0.03, metadata={"range": "(0, 0.5] m"})
    # False: sleeping blocks keep their contact geometry in the broad phase (slower).
    sleep_drop_geometry: bool = True


@dataclass
class Scenario:
    name: str = "default"
    time_step: float = field(default=0.003, metadata={"range": "(0, 0.01] s"})
    table: TableConfig = field(default_factory=TableConfig)
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    input: InputConfig = field(default_factory=InputConfig)
    meshcat: MeshcatConfig = field(default_factory=MeshcatConfig)
    assist: AssistConfig = field(default_factory=AssistConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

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


@dataclass
class Range:
    """The values a numeric scenario field accepts, declared on the field as its metadata "range":
    an interval, then an optional unit, e.g. "(0, 0.05] s" (every element of a list, and every
    value of a mapping, must lie in it)."""

    text: str
    low: float
    high: float
    low_open: bool
    high_open: bool

    PATTERN: typing.ClassVar = re.compile(r"([\[(])\s*([^,\s]+)\s*,\s*([^\])\s]+)\s*([\])])(\s+\S.*)?")

    @classmethod
    def parse(cls, text: str) -> "Range":
        match = cls.PATTERN.fullmatch(text)
        if match is None:
            raise ValueError(f"range {text!r} is not an interval such as '(0, 0.05] s'")
        opening, low, high, closing, _ = match.groups()
        return cls(text, float(low), float(high), opening == "(", closing == ")")

    def __contains__(self, x: float) -> bool:
        above = x > self.low if self.low_open else x >= self.low
        below = x < self.high if self.high_open else x <= self.high
        return math.isfinite(x) and above and below


def holds_numbers(hint) -> bool:
    """Whether values of the type `hint` are numbers or lists or mappings of them (a bool is not a
    number here: it has no range)."""
    if typing.get_origin(hint) in (list, dict):
        return holds_numbers(typing.get_args(hint)[-1])
    return hint in (int, float)


def numeric_fields(schema, path: str = ""):
    """(key path, field) for every field holding numbers in the dataclass `schema` and in the
    dataclasses inside it, e.g. ("control.period", <its field>)."""
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        key = f"{path}.{f.name}" if path else f.name
        if dataclasses.is_dataclass(hints[f.name]):
            yield from numeric_fields(hints[f.name], key)
        elif holds_numbers(hints[f.name]):
            yield key, f


def numbers(value, key: str):
    """(key path, number) for each number in a field's value, e.g. ("robot.kp[3]", 3000.0)."""
    if isinstance(value, list):
        for i, item in enumerate(value):
            yield from numbers(item, f"{key}[{i}]")
    elif isinstance(value, dict):
        for name, item in value.items():
            yield from numbers(item, f"{key}.{name}")
    else:
        yield key, value


def range_problems(s: Scenario) -> list[str]:
    """One problem per number outside its field's declared range (NaN and infinities never lie in
    one), naming its key: a number that loads but cannot run (a Drake assertion, a reversed
    control) is caught here, before anything is built."""
    problems = []
    for key, f in numeric_fields(Scenario):
        allowed = Range.parse(f.metadata["range"])
        value = s
        for name in key.split("."):
            value = getattr(value, name)
        for where, x in numbers(value, key):
            if x not in allowed:
                problems.append(f"{where} must be in {allowed.text}, got {x!r}")
    return problems


def validate(s: Scenario) -> list[str]:
    """Semantic checks; returns a list of problems, each naming its key: the ranges of the numbers,
    then what no single range says (lengths, orderings, names)."""
    problems = range_problems(s)

    def need(condition: bool, message: str):
        if not condition:
            problems.append(message)

    need(len(s.table.size) == 3, "table.size must be 3 numbers")
    need(len(s.table.center_xy) == 2, "table.center_xy must be 2 numbers")
    need(len(s.table.rgba) == 4, "table.rgba must be 4 numbers")
    c = s.clutter
    need(all(len(x) == 3 for x in c.sizes), "clutter.sizes must be [a, b, c] units")
    need(len(c.task_block_size) == 3, "clutter.task_block_size must be 3 integers")
    need(len(c.region_min) == 2 and len(c.region_max) == 2, "clutter.region_min/max must be [x, y]")
    if len(c.region_min) == 2 and len(c.region_max) == 2:
        need(all(a < b for a, b in zip(c.region_min, c.region_max)),
             "clutter.region_min must be below clutter.region_max")
    for key in ("1", "2", "3"):
        need(key in c.seeds, f"clutter.seeds must give a seed for configuration '{key}'")
    for key in ("q0", "kp", "kd"):
        need(len(getattr(s.robot, key)) == 7, f"robot.{key} must be 7 numbers")
    need(s.control.start_frame in ("world", "gripper"),
         "control.start_frame must be 'world' or 'gripper'")
    a = s.assist
    need(a.condition in CONDITIONS, f"assist.condition must be one of {', '.join(CONDITIONS)}")
    need(a.device in ("auto", "cpu", "cuda"), "assist.device must be 'auto', 'cpu' or 'cuda'")
    need(not s.physics.sleep_resting_blocks or s.physics.sleep_period >= s.time_step,
         f"physics.sleep_period ({s.physics.sleep_period}) must be at least time_step "
         f"({s.time_step}), since the sleep decision is applied between plant steps; raise "
         "physics.sleep_period or lower time_step")
    need(a.collision_filter or a.condition == "exp",
         "assist.collision_filter: false applies to the explicit condition only; set assist.condition "
         "to exp or the filter back on")
    return problems
