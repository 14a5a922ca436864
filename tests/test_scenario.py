"""Scenario loading: the fixed clutter configurations are reproducible; bad files get clear errors."""

import copy
import math
import re
import typing

import numpy as np
import pytest
from meshcat_input import press

from teleop_drake.cli import main
from teleop_drake.clutter import clutter_seed, generate_blocks
from teleop_drake.scenario import (
    Range,
    Scenario,
    ScenarioError,
    load_scenario,
    numeric_fields,
    scenario_from_dict,
)


def poses(blocks):
    return np.array([np.concatenate([b.X_WB.translation(), b.X_WB.rotation().matrix().ravel()])
                     for b in blocks])


def test_default_scenario_loads():
    s = load_scenario("default")
    assert s.name == "default"
    assert s.time_step > 0
    assert set(s.clutter.seeds) >= {"1", "2", "3"}


def test_the_dense_scenario_fits_its_106_blocks_and_sleeps_them():
    s = load_scenario("dense")
    assert s.physics.sleep_resting_blocks
    assert len(generate_blocks(s.clutter, clutter_seed(s.clutter, "1"))) == 106


@pytest.mark.parametrize("config", ["1", "2", "3"])
def test_configuration_is_reproducible(config):
    clutter = load_scenario("default").clutter
    a = generate_blocks(clutter, clutter_seed(clutter, config))
    b = generate_blocks(clutter, clutter_seed(clutter, config))
    assert [x.name for x in a] == [x.name for x in b]
    np.testing.assert_array_equal(poses(a), poses(b))
    colors = [x.color for x in a]
    assert colors.count("blue") == 3 and colors.count("pink") == 3
    assert 30 <= len(a) <= 36


def test_configurations_differ_and_random_varies():
    clutter = load_scenario("default").clutter
    layouts = [poses(generate_blocks(clutter, clutter_seed(clutter, c))) for c in "123"]
    assert not np.allclose(layouts[0], layouts[1]) and not np.allclose(layouts[1], layouts[2])
    r1 = generate_blocks(clutter, clutter_seed(clutter, "random", 5))
    r2 = generate_blocks(clutter, clutter_seed(clutter, "random", 6))
    assert not np.allclose(poses(r1), poses(r2))


def test_blocks_start_apart_on_the_table():
    clutter = load_scenario("default").clutter
    for block in generate_blocks(clutter, clutter_seed(clutter, "1")):
        x, y, z = block.X_WB.translation()
        assert clutter.region_min[0] <= x <= clutter.region_max[0]
        assert clutter.region_min[1] <= y <= clutter.region_max[1]
        vertical_extent = np.abs(block.X_WB.rotation().matrix()) @ block.size
        assert z == pytest.approx(vertical_extent[2] / 2, abs=1e-3)  # resting on a face


@pytest.mark.parametrize(
    "text, expected",
    [
        ("clutter:\n  unit: abc\n", "'clutter.unit' must be a float"),
        ("clutter:\n  colour: 3\n", "unknown key 'clutter.colour'"),
        ("robot:\n  q0: [0, 1, x]\n", r"'robot\.q0\[2\]' must be a float"),
        ("clutter: [1,\n", "malformed YAML"),
        ("time_step: -1\n", "time_step must be in"),
        ("robot:\n  q0: [0, 1]\n", "robot.q0 must be 7 numbers"),
        ("clutter:\n  seeds: {1: 3}\n", "keys must be strings"),
        ("physics:\n  sleep_resting_blocks: true\n  sleep_period: 0.001\n",
         r"physics.sleep_period \(0.001\) must be at least time_step \(0.003\)"),
        ("physics:\n  sleep_resting_blocks: yes please\n",
         "'physics.sleep_resting_blocks' must be a bool"),
    ],
)
def test_bad_yaml_names_the_problem(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=expected) as info:
        load_scenario(str(path))
    assert str(path) in str(info.value)


def test_unknown_scenario_lists_known_ones():
    with pytest.raises(ScenarioError, match="Unknown scenario 'nope'.*default"):
        load_scenario("nope")


@pytest.mark.parametrize("text, expected", [
    ("control:\n  period: fast\n", "'control.period' must be a float"),
    ("control:\n  max_linear_speed: .nan\n", "control.max_linear_speed must be in (0, 2] m/s, got nan"),
])
def test_cli_reports_bad_scenario_without_traceback(tmp_path, capsys, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["run", "--headless", "--duration", "1", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "text, expected",
    [  # each loaded, then failed in the run: a Drake assertion, a traceback, or silently
        ("control:\n  max_linear_speed: .nan\n", "control.max_linear_speed must be in (0, 2] m/s, got nan"),
        ("control:\n  max_goal_lead_distance: -1\n",
         "control.max_goal_lead_distance must be in (0, 0.5] m, got -1.0"),
        ("clutter:\n  friction: .inf\n", "clutter.friction must be in (0, 2], got inf"),
        ("control:\n  max_linear_speed: -0.15\n",
         "control.max_linear_speed must be in (0, 2] m/s, got -0.15"),
        ("input:\n  keyboard_hold_time: -1\n", "input.keyboard_hold_time must be in (0, 2] s, got -1.0"),
        ("robot:\n  kd: [1, 1, 1, 1, 1, 1, -.inf]\n", "robot.kd[6] must be in [0, 10000] Nm s/rad, got -inf"),
        ("clutter:\n  seeds: {'1': -5, '2': 2, '3': 3}\n",
         "clutter.seeds.1 must be in [0, 2147483647], got -5"),
    ],
)
def test_numbers_out_of_range_name_the_key_and_the_range(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(info.value) == f"{path}: {expected}"


def test_every_numeric_field_declares_a_range_its_default_lies_in():
    """A field holding numbers cannot be added without a range (its metadata "range")."""
    fields = dict(numeric_fields(Scenario))
    # The walk reaches nested configs, lists of lists and mappings, and skips bools and strings.
    assert {"time_step", "clutter.sizes", "clutter.seeds", "assist.grasp.pattern.yaw_count",
            "assist.place.pattern.depths", "meshcat.port"} <= set(fields)
    assert not {"assist.check_reachability", "meshcat.host", "name"} & set(fields)
    default = Scenario()
    for key, f in fields.items():
        assert "range" in f.metadata, f"{key} declares no range"
        allowed = Range.parse(f.metadata["range"])
        value = default
        for name in key.split("."):
            value = getattr(value, name)
        flat = value.values() if isinstance(value, dict) else np.ravel(value)
        assert all(x in allowed for x in flat), f"{key}'s default {value} is outside {allowed.text}"


def out_of_range(hint, value):
    """A value of type `hint` like `value` with its first number (or, in an empty list, one added)
    replaced by one no range holds: NaN, or 10**12 for an int."""
    if typing.get_origin(hint) is list:
        (item,) = typing.get_args(hint)
        return [out_of_range(item, value[0] if value else None), *value[1:]]
    if typing.get_origin(hint) is dict:
        first = next(iter(value))
        return {**value, first: out_of_range(typing.get_args(hint)[1], value[first])}
    return 10**12 if hint is int else math.nan


def test_every_number_is_range_checked():
    default = Scenario()
    for key, _ in numeric_fields(Scenario):
        *parents, name = key.split(".")
        value = default
        for part in parents:
            value = getattr(value, part)
        hint = typing.get_type_hints(type(value))[name]
        data = leaf = {}
        for part in parents:
            leaf = leaf.setdefault(part, {})
        leaf[name] = out_of_range(hint, getattr(value, name))
        with pytest.raises(ScenarioError, match=rf"^<dict>: {re.escape(key)}\S* must be in "):
            scenario_from_dict(data)


def test_range_bounds_open_and_closed():
    r = Range.parse("[0, 1) s")
    assert 0 in r and 0.5 in r and 1 not in r and -1e-12 not in r and math.nan not in r
    assert math.inf not in Range.parse("(0, inf)")
    with pytest.raises(ValueError, match="not an interval"):
        Range.parse("0 to 1")


@pytest.fixture
def loaded_scenarios(monkeypatch):
    """Every scenario the CLI loads, each with a copy taken as it was loaded."""
    import teleop_drake.cli

    loaded = []

    def load(name):
        scenario = load_scenario(name)
        loaded.append((scenario, copy.deepcopy(scenario)))
        return scenario

    monkeypatch.setattr(teleop_drake.cli, "load_scenario", load)
    return loaded


@pytest.mark.slow
@pytest.mark.integration
def test_commands_never_change_the_scenario_they_load(tmp_path, loaded_scenarios, monkeypatch,
                                                      settled_blocks_config1, capsys):
    """`run` (headless, and as a logged trial) and `study` with --condition/--device or a session's
    conditions run derived scenarios: the one loaded is as it was loaded."""
    import teleop_drake.diagram

    monkeypatch.setattr(teleop_drake.diagram, "make_blocks",
                        lambda scenario, config, seed=None: settled_blocks_config1)
    quick = ["--headless", "--input", "scripted", "--duration", "0.05"]
    assert main(["run", *quick, "--condition", "con", "--device", "cpu"]) == 0
    assert main(["run", *quick, "--condition", "imp", "--device", "cpu",
                 "--log-dir", str(tmp_path / "run")]) == 0
    assert main(["study", "--participant", "1", "--input", "scripted", "--headless",
                 "--warmup-time", "0.05", "--trial-time", "0.05", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "real_time_rate=" in out and out.count("trial_log=") == 7  # 1 run + 6 session trials
    assert len(loaded_scenarios) == 3
    for scenario, as_loaded in loaded_scenarios:
        assert scenario == as_loaded
        assert (scenario.assist.condition, scenario.assist.device) == ("exp", "auto")


def test_the_demo_never_changes_its_callers_scenario(loaded_scenarios, monkeypatch, capsys):
    """The demo runs explicit pointing and --device on copies, whether it runs or, as here, stops
    at once (no block to pick: a usage error naming the fix)."""
    import teleop_drake.demo
    from teleop_drake.demo import run_pick_place
    from teleop_drake.errors import UsageError
    from teleop_drake.scenario import scenario_from_dict

    monkeypatch.setattr(teleop_drake.demo, "make_blocks", lambda scenario, config, seed=None: [])
    scenario = scenario_from_dict({"assist": {"condition": "con", "device": "cpu"}})
    as_given = copy.deepcopy(scenario)
    with pytest.raises(UsageError, match="fewer than two blue blocks.*pick another configuration"):
        run_pick_place(scenario, "1")
    assert scenario == as_given
    assert main(["demo", "pick-place", "--device", "cpu"]) == 2
    assert "pick another configuration" in capsys.readouterr().err
    ((loaded, as_loaded),) = loaded_scenarios
    assert loaded == as_loaded and loaded.assist.device == "auto"


@pytest.mark.integration
def test_switching_conditions_in_a_session_runs_a_new_scenario(tmp_path, settled_blocks_config1,
                                                               capsys):
    """The interactive run's "Condition" buttons: the session goes on under the new condition
    (a new scenario; the caller's keeps its own), recording each condition to its own file."""
    from pydrake.geometry import Meshcat, MeshcatParams

    from teleop_drake.operators.registry import InputChoice
    from teleop_drake.operators.scripted import ScriptedSource, demo_script
    from teleop_drake.run import run_conditions

    class Experimenter(ScriptedSource):
        """The scripted operator, and an experimenter who clicks `label` 0.2 s in (Meshcat is
        only ever called from the thread that made it: here, the simulation's)."""

        def __init__(self, period, meshcat, label):
            super().__init__(demo_script, period)
            self.DeclarePeriodicPublishEvent(1e6, 0.2, lambda context: press(meshcat, label))

    def factory(scenario, meshcat):  # under exp, switch to con; under con, stop
        label = "Condition: con" if scenario.assist.condition == "exp" else "Stop session"
        return Experimenter(scenario.control.period, meshcat, label)

    meshcat = Meshcat(MeshcatParams(host="localhost"))
    scenario = load_scenario("default").with_assist(device="cpu")
    as_given = copy.deepcopy(scenario)
    record = tmp_path / "input.jsonl"
    assert run_conditions(scenario, settled_blocks_config1, InputChoice("scripted"), factory,
                          (meshcat, None), None, str(record),
                          make_factory=lambda choice, blocks: factory) == 0
    err = capsys.readouterr().err
    assert "condition exp;" in err and "switching to condition con" in err and "condition con;" in err
    assert record.exists() and (tmp_path / "input.con.jsonl").exists()
    assert scenario == as_given


def test_a_clutter_that_does_not_fit_is_a_usage_error():
    import dataclasses

    from teleop_drake.errors import UsageError

    clutter = dataclasses.replace(Scenario().clutter, num_distractors=400)
    with pytest.raises(UsageError, match="Could not fit 406 blocks.*lower clutter.num_distractors"):
        generate_blocks(clutter, 1)
