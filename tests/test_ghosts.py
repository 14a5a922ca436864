"""The assistance drawing in Meshcat: created once, then only shown, hidden and moved."""

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.assist.pointing import RayHit
from teleop_drake.clutter import BlockSpec
from teleop_drake.messages import NO_SUGGESTION, Suggestion, SuggestionDiagnostics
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
    return Suggestion("grasp", R_DOWN, np.array([0.5, 0.0, 0.017]), snapped, 0,
                      diagnostics=SuggestionDiagnostics(hit=HIT))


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
    draw(meshcat, Suggestion(diagnostics=SuggestionDiagnostics(hit=HIT)), X_WG_ABOVE)  # pointing only
    assert visible(meshcat, f"{ROOT}/ray_nothing") and not visible(meshcat, f"{ROOT}/ray_ok")
    draw(meshcat, NO_SUGGESTION, X_WG_ABOVE)  # pointing at nothing at all
    assert not visible(meshcat, f"{ROOT}/target")
    assert not visible(meshcat, f"{ROOT}/ray_ok") and not visible(meshcat, f"{ROOT}/ray_nothing")


BLOCKS = [BlockSpec(name, "blue", np.array([0.05, 0.04, 0.03]), RigidTransform())
          for name in ("blue_1", "blue_2", "blue_3")]
PERIOD = 0.01


def place(block: int, x: float = 0.4) -> Suggestion:
    """A placement of `block` at x on the table, far from X_WG_ABOVE's gripper."""
    return Suggestion(kind="place", R_WG=R_DOWN, p_WG=np.array([x, 0.3, 0.1]), target_id=-1,
                      R_WO=np.eye(3), p_WO=np.array([x, 0.3, 0.015]), held_id=block)


def held_visible(meshcat) -> list[bool]:
    return [visible(meshcat, f"{ROOT}/held/{b.name}") for b in BLOCKS]


def visualizer_diagram(meshcat):
    """An AssistanceVisualizer with its inputs exported, and the visualizer."""
    builder = DiagramBuilder()
    visualizer = builder.AddNamedSystem("assistance_visualizer",
                                        AssistanceVisualizer(meshcat, PERIOD, blocks=BLOCKS))
    for name in ("suggestion", "X_WG"):
        builder.ExportInput(visualizer.GetInputPort(name), name)
    return builder.Build(), visualizer


def advance(simulator, diagram, visualizer, t, suggestion, X_WG=X_WG_ABOVE):
    """Fixes the inputs, advances to `t`; returns the visualizer's state as comparable values."""
    context = simulator.get_mutable_context()
    diagram.GetInputPort("suggestion").FixValue(context, suggestion)
    diagram.GetInputPort("X_WG").FixValue(context, X_WG)
    simulator.AdvanceTo(t)
    ghost = visualizer.GetMyContextFromRoot(context).get_abstract_state(0).get_value()
    return ghost.block, ghost.before, None if ghost.X_WO is None else ghost.X_WO.GetAsMatrix4().tolist()


AT_PLACE_1 = RigidTransform(RotationMatrix(R_DOWN), [0.4, 0.3, 0.1])  # reached place(1)
RUN_A = [(0.05, place(0)), (0.10, place(1)), (0.15, place(1), AT_PLACE_1), (0.20, place(2, 0.5)),
         (0.25, place(1))]
RUN_B = [(0.05, place(2)), (0.10, NO_SUGGESTION), (0.15, place(0, 0.45)), (0.20, place(0)),
         (0.25, grasp(snapped=False))]


def test_held_block_ghost_shown_moved_and_hidden_in_simulator(meshcat):
    diagram, visualizer = visualizer_diagram(meshcat)
    simulator = Simulator(diagram)
    block, before, X_WO = advance(simulator, diagram, visualizer, 0.05, place(0))
    assert (block, before) == (0, 0) and np.allclose(np.array(X_WO)[:3, 3], [0.4, 0.3, 0.015])
    assert held_visible(meshcat) == [True, False, False]
    advance(simulator, diagram, visualizer, 0.10, place(1))  # another block: the first one hides
    assert held_visible(meshcat) == [False, True, False]
    advance(simulator, diagram, visualizer, 0.15, place(1), AT_PLACE_1)  # reached: hidden
    assert held_visible(meshcat) == [False, False, False]
    assert not visible(meshcat, f"{ROOT}/ghost_plain")
    advance(simulator, diagram, visualizer, 0.20, place(2))
    assert held_visible(meshcat) == [False, False, True]
    advance(simulator, diagram, visualizer, 0.25, grasp(snapped=False))  # no placement: hidden
    assert held_visible(meshcat) == [False, False, False]
    assert visible(meshcat, f"{ROOT}/ghost_plain")


def test_forced_publish_draws_held_ghost_from_inputs(meshcat):
    visualizer = AssistanceVisualizer(meshcat, PERIOD, blocks=BLOCKS)
    context = visualizer.CreateDefaultContext()
    visualizer.GetInputPort("X_WG").FixValue(context, X_WG_ABOVE)
    for block in (2, 1):  # each ForcedPublish hides every other block's ghost
        visualizer.GetInputPort("suggestion").FixValue(context, place(block))
        visualizer.ForcedPublish(context)
        assert held_visible(meshcat) == [i == block for i in range(3)]


def test_visualizer_contexts_independent_and_reset_reproduces_run(meshcat):
    diagram, visualizer = visualizer_diagram(meshcat)

    def run(simulator, steps):
        return [(advance(simulator, diagram, visualizer, *step), held_visible(meshcat))
                for step in steps]

    alone_a, alone_b = (run(Simulator(diagram), steps) for steps in (RUN_A, RUN_B))
    sim_a, sim_b = Simulator(diagram), Simulator(diagram)
    interleaved_a, interleaved_b = [], []
    for step_a, step_b in zip(RUN_A, RUN_B):  # one shared Meshcat: compare the states only
        interleaved_a.append(advance(sim_a, diagram, visualizer, *step_a))
        interleaved_b.append(advance(sim_b, diagram, visualizer, *step_b))
    assert interleaved_a == [state for state, _ in alone_a]
    assert interleaved_b == [state for state, _ in alone_b]

    meshcat.SetProperty(f"{ROOT}/held/blue_3", "visible", True)  # left over: Initialize hides it
    context = sim_a.get_mutable_context()
    context.SetTime(0.0)
    diagram.SetDefaultContext(context)
    sim_a.Initialize()
    assert run(sim_a, RUN_A) == alone_a
