"""Scenario loading: the fixed clutter configurations are reproducible; bad files get clear errors."""

import numpy as np
import pytest

from teleop_drake.cli import main
from teleop_drake.clutter import clutter_seed, generate_blocks
from teleop_drake.scenario import ScenarioError, load_scenario


def poses(blocks):
    return np.array([np.concatenate([b.X_WB.translation(), b.X_WB.rotation().matrix().ravel()])
                     for b in blocks])


def test_default_scenario_loads():
    s = load_scenario("default")
    assert s.name == "default"
    assert s.time_step > 0
    assert set(s.clutter.seeds) >= {"1", "2", "3"}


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
        ("robot:\n  q0: [0, 1]\n", "robot.q0 must be 7 finite numbers"),
        ("clutter:\n  seeds: {1: 3}\n", "keys must be strings"),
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


def test_cli_reports_bad_scenario_without_traceback(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("control:\n  period: fast\n")
    assert main(["run", "--headless", "--duration", "1", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err
    assert "'control.period' must be a float" in err and "Traceback" not in err
