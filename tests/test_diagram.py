"""The whole teleop diagram: scripted driving, stability of a headless run, and the CLI."""

import re
import subprocess
import sys

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake import se3
from teleop_drake.diagram import build_teleop, workspace_view_rotation
from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.scripted import ScriptedSource, Waypoint, demo_script, waypoint_script


@pytest.mark.slow
@pytest.mark.integration
def test_scripted_driving_moves_the_gripper_where_commanded(scenario, settled_blocks_config1):
    target = RigidTransform(
        RotationMatrix.MakeZRotation(0.5) @ RotationMatrix(np.diag([1.0, -1.0, -1.0])),
        [0.55, 0.1, 0.25],
    )
    script = waypoint_script([Waypoint(0.0, target)], workspace_view_rotation(scenario))
    teleop = build_teleop(scenario, settled_blocks_config1,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True))
    simulator = teleop.create_simulator()
    simulator.AdvanceTo(4.0)
    X_WG = teleop.X_WG(simulator.get_context())
    assert np.linalg.norm(X_WG.translation() - target.translation()) < 0.005
    assert se3.angle_between(X_WG.rotation(), target.rotation()) < np.deg2rad(2)


@pytest.mark.slow
@pytest.mark.integration
def test_home_returns_to_the_start_posture(scenario, settled_blocks_config1):
    def script(t):
        twist, buttons = np.zeros(6), np.zeros(NUM_BUTTONS)
        if t < 1.0:
            twist[[2, 3, 5]] = [0.8, 0.8, -0.6]  # yaw, right, down
        buttons[Button.HOME] = 1.0 if 1.2 <= t < 1.3 else 0.0
        return twist, buttons

    teleop = build_teleop(scenario, settled_blocks_config1,
                          lambda s, m: ScriptedSource(script, s.control.period))
    simulator = teleop.create_simulator()
    context = teleop.plant.GetMyContextFromRoot(simulator.get_context())
    simulator.AdvanceTo(1.2)
    q_away = teleop.plant.GetPositions(context, teleop.scene.panda)[:7]
    assert np.linalg.norm(q_away - teleop.q0) > 0.1
    simulator.AdvanceTo(5.0)
    q = teleop.plant.GetPositions(context, teleop.scene.panda)[:7]
    assert np.max(np.abs(q - teleop.q0)) < np.deg2rad(3)


@pytest.mark.slow
@pytest.mark.integration
def test_ten_second_headless_run_is_stable(scenario, settled_blocks_config1):
    teleop = build_teleop(scenario, settled_blocks_config1,
                          lambda s, m: ScriptedSource(demo_script, s.control.period))
    simulator = teleop.create_simulator()
    plant = teleop.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    half_table = teleop.scene.table_size[:2] / 2
    table_center = np.array(scenario.table.center_xy)
    for t in np.arange(1.0, 10.01, 1.0):
        simulator.AdvanceTo(t)
        state = plant.GetPositionsAndVelocities(context)
        assert np.all(np.isfinite(state)), f"non-finite state at t={t}"
        panda_q = plant.GetPositions(context, teleop.scene.panda)
        panda_lower = plant.GetPositionLowerLimits()[:9]
        panda_upper = plant.GetPositionUpperLimits()[:9]
        assert np.all(panda_q >= panda_lower - 1e-3) and np.all(panda_q <= panda_upper + 1e-3)
        for body in teleop.scene.block_bodies:
            p = plant.EvalBodyPoseInWorld(context, body).translation()
            assert p[2] > 0 and np.all(np.abs(p[:2] - table_center) < half_table), body.name()
            v = plant.EvalBodySpatialVelocityInWorld(context, body)
            assert np.linalg.norm(v.translational()) < 2.0, f"{body.name()} flung at t={t}"


@pytest.mark.slow
@pytest.mark.integration
def test_the_whole_diagram_keeps_its_state_in_the_context(scenario, settled_blocks_config1):
    """Two runs side by side, a reset context and a fresh one all give the same arm and blocks,
    bit for bit (the station, control and operator systems, together)."""
    from context_checks import assert_state_lives_in_the_context

    teleop = build_teleop(scenario, settled_blocks_config1,
                          lambda s, m: ScriptedSource(demo_script, s.control.period))

    def probe(diagram, root):
        return [teleop.plant.GetPositions(teleop.plant.GetMyContextFromRoot(root)),
                teleop.X_WG(root)]

    assert_state_lives_in_the_context(teleop.diagram, probe, np.arange(0.1, 0.31, 0.1),
                                      lambda diagram, root: teleop.reset(root))


@pytest.mark.slow
@pytest.mark.integration
def test_cli_headless_prints_the_real_time_rate():
    result = subprocess.run(
        [sys.executable, "-m", "teleop_drake.cli", "run", "--headless", "--input", "scripted",
         "--duration", "1.5"],
        capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr
    last = result.stdout.strip().splitlines()[-1]
    match = re.fullmatch(r"real_time_rate=([0-9.]+) sim_seconds=([0-9.]+)", last)
    assert match, last
    assert float(match.group(2)) == pytest.approx(1.5)
    assert float(match.group(1)) > 0


@pytest.mark.integration
@pytest.mark.parametrize(
    "args, message",
    [
        (["--input", "spacemouse", "--headless", "--duration", "1"], "libhidapi-hidraw0"),
        (["--input", "keyboard", "--headless", "--duration", "1"], "needs the browser"),
        (["--input", "joystick", "--headless", "--duration", "1"], "unknown --input"),
        (["--headless"], "--headless needs --duration"),
        (["--input", "replay:/nonexistent.jsonl", "--headless", "--duration", "1"], "does not exist"),
    ],
)
def test_cli_input_errors_are_clear(args, message, capsys):
    from teleop_drake.cli import main

    assert main(["run", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.integration
def test_cli_port_in_use_is_reported(capsys):
    from pydrake.geometry import Meshcat, MeshcatParams

    from teleop_drake.cli import main

    busy = Meshcat(MeshcatParams(host="localhost"))
    port = busy.port()
    assert main(["run", "--input", "keyboard", "--port", str(port), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert f"port {port}" in err and f"--port {port + 1}" in err
