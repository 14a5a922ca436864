"""The assistance drawing in Meshcat: created once, then only shown, hidden and moved."""

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.assist.pointing import RayHit
from teleop_drake.messages import NO_SUGGESTION, Suggestion
from teleop_drake.viz.ghosts import ROOT, AssistanceVisualizer


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat(MeshcatParams(host="localhost"))


def visible(meshcat, path) -> bool:
    # Meshcat's packed message for a boolean property ends with msgpack's true (0xc3) or false.
    return meshcat._GetPackedProperty(path, "visible").endswith(b"\xc3")


def draw(meshcat, suggestion, X_WG):
    visualizer = AssistanceVisualizer(meshcat)
    context = visualizer.CreateDefaultContext()
    visualizer.GetInputPort("suggestion").FixValue(context, suggestion)
    visualizer.GetInputPort("X_WG").FixValue(context, X_WG)
    visualizer.ForcedPublish(context)


R_DOWN = np.diag([1.0, -1.0, -1.0])
HIT = RayHit(0.2, np.array([0.5, 0.0, 0.032]), np.array([0.0, 0.0, 1.0]), 0, 0)
X_WG_ABOVE = RigidTransform(RotationMatrix(R_DOWN), [0.5, 0.0, 0.232])


def grasp(snapped: bool) -> Suggestion:
    return Suggestion("grasp", R_DOWN, np.array([0.5, 0.0, 0.017]), snapped, 0, HIT)


def test_ghost_ray_and_target_for_a_suggestion(meshcat):
    draw(meshcat, grasp(snapped=False), X_WG_ABOVE)
    for path in ("ghost_plain", "ghost_plain/hand", "ghost_snapped", "ray_ok", "target/dot"):
        assert meshcat.HasPath(f"{ROOT}/{path}")
    assert visible(meshcat, f"{ROOT}/ghost_plain") and not visible(meshcat, f"{ROOT}/ghost_snapped")
    assert visible(meshcat, f"{ROOT}/ray_ok") and not visible(meshcat, f"{ROOT}/ray_nothing")
    assert visible(meshcat, f"{ROOT}/target")
    draw(meshcat, grasp(snapped=True), X_WG_ABOVE)  # a distinct look when snapped
    assert visible(meshcat, f"{ROOT}/ghost_snapped") and not visible(meshcat, f"{ROOT}/ghost_plain")


def test_ghost_hidden_when_reached_and_ray_red_when_nothing(meshcat):
    suggestion = grasp(snapped=False)
    at_ghost = RigidTransform(RotationMatrix(suggestion.R_WG), suggestion.p_WG)
    draw(meshcat, suggestion, at_ghost)
    assert not visible(meshcat, f"{ROOT}/ghost_plain")
    draw(meshcat, Suggestion("none", hit=HIT), X_WG_ABOVE)  # pointing, but nothing to offer
    assert visible(meshcat, f"{ROOT}/ray_nothing") and not visible(meshcat, f"{ROOT}/ray_ok")
    draw(meshcat, NO_SUGGESTION, X_WG_ABOVE)  # pointing at nothing at all
    assert not visible(meshcat, f"{ROOT}/target")
    assert not visible(meshcat, f"{ROOT}/ray_ok") and not visible(meshcat, f"{ROOT}/ray_nothing")
