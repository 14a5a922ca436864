"""Renders docs/screenshot_ghost.png: the ghost gripper offered on a blue block in clutter.

    .venv/bin/python scripts/screenshot_ghost.py

A scripted operator hovers above blue_1 of configuration 1, pointing at it; the session runs
headless with Meshcat, and headless Chromium takes the picture (Debian's chromium is needed).
"""

import sys
from pathlib import Path

# The Chromium harness lives with the tests (tests/browser.py), which pytest puts on the path.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import browser
import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.diagram import build_teleop, make_blocks, workspace_view_rotation
from teleop_drake.operators.scripted import ScriptedSource, Waypoint, waypoint_script
from teleop_drake.scenario import load_scenario

OUT = Path(__file__).resolve().parent.parent / "docs" / "screenshot_ghost.png"


def main():
    scenario = load_scenario("default")
    scenario = scenario.with_assist(condition="exp")
    blocks = make_blocks(scenario, "1")
    target = next(b for b in blocks if b.name == "blue_1")
    p_top = target.X_WB.translation() + [0.0, 0.0, target.size.min() / 2]
    R_WG = RotationMatrix.MakeZRotation(0.4) @ RotationMatrix(np.diag([1.0, -1.0, -1.0]))
    hover = RigidTransform(R_WG, p_top + [0.005, 0.0, 0.22])
    script = waypoint_script([Waypoint(0.0, hover)], workspace_view_rotation(scenario))
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    teleop = build_teleop(scenario, blocks,
                          lambda s, m: ScriptedSource(script, s.control.period, closed_loop=True),
                          meshcat)
    simulator = teleop.create_simulator()
    simulator.AdvanceTo(5.0)
    meshcat.SetCameraPose(p_top + [-0.35, -0.3, 0.3], p_top + [0.0, 0.0, 0.06])
    with browser.open_page(meshcat.web_url(), width=1280, height=800) as page:
        page.wait(10.0)
        page.screenshot(OUT)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    sys.exit(main())
