"""Meshcat drawing of the assistance: the pointing ray, target dot and normal tick, and the ghost
gripper at the suggestion. Everything is created once (when the simulation is initialized); each
frame only moves, scales and shows or hides it (SetTransform / SetProperty), so nothing large
crosses the websocket while driving."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Cylinder, Mesh, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import EventStatus, LeafSystem

from teleop_drake import se3
from teleop_drake.clutter import COLORS
from teleop_drake.messages import NO_SUGGESTION
from teleop_drake.robot.geometry import Z_HF, Z_HG
from teleop_drake.robot.model import example_robot_data_share
from teleop_drake.viz.meshes import stl_as_obj

ROOT = "/assist"
GHOST_COLORS = {"plain": Rgba(0.2, 0.85, 0.3, 0.35), "snapped": Rgba(1.0, 0.75, 0.1, 0.45)}
# Yellow: a suggestion is shown; red: nothing collision-free there; violet: collision-free
# candidates exist but the arm cannot reach any of them.
RAY_COLORS = {"ok": Rgba(1.0, 0.9, 0.2, 0.9), "nothing": Rgba(0.9, 0.15, 0.1, 0.9),
              "unreachable": Rgba(0.6, 0.2, 0.95, 0.9)}
REACHED_DISTANCE = 0.01  # pose distance at which the gripper "is" at the ghost: hide it
UNKNOWN = -2  # which held block's ghost Meshcat shows before the first periodic draw: any


class _AllMeshcats:
    """The few Meshcat calls the drawing makes, sent to each of several Meshcats (the two-view
    setup draws the same ray and ghost in the workspace and the wrist view)."""

    def __init__(self, meshcats):
        self.meshcats = meshcats

    def SetObject(self, *args):
        for m in self.meshcats:
            m.SetObject(*args)

    def SetTransform(self, *args):
        for m in self.meshcats:
            m.SetTransform(*args)

    def SetProperty(self, *args):
        for m in self.meshcats:
            m.SetProperty(*args)


def _as_meshcat_list(meshcat) -> list:
    """[meshcat] for one Meshcat, else the Meshcats of the sequence `meshcat`."""
    if hasattr(meshcat, "SetObject"):  # a Meshcat (pybind objects are no Sequence)
        return [meshcat]
    meshcats = list(meshcat)
    if not meshcats:
        raise ValueError("AssistanceVisualizer needs at least one Meshcat")
    return meshcats


def _z_frame(z) -> RotationMatrix:
    """Any rotation whose z axis is `z`."""
    return RotationMatrix(se3.nearest_frame_with_z(z, np.eye(3)))


@dataclass(frozen=True)
class HeldGhost:
    """The held block's ghost at a placement as a periodic update recorded it, for the next
    periodic draw: `block` (-1: none) at `X_WO`, and `before`, the block recorded by the update
    before (UNKNOWN: any might be shown, e.g. left over from an earlier run on this Meshcat).
    Frozen: each update records a new one, so two contexts never share a changing value."""

    block: int = -1
    X_WO: RigidTransform | None = None
    before: int = UNKNOWN


class AssistanceVisualizer(LeafSystem):
    """Draws the suggestion in Meshcat: the ray, target and gripper ghost, and at a placement the
    held block's ghost.

    `meshcat` is one Meshcat or a sequence of them; each gets the same objects and updates.

    Meshcat is only called from publish events. Simulator.Initialize creates the objects
    (hidden). The periodic publish draws the ray, target and gripper ghost from the inputs, and
    the held block's ghost as the `held_ghost` state says: a periodic update (same period) records
    it, so the draw hides only the block shown before (one message a frame, not one per block)
    whatever the inputs do between an update and a publish (Drake runs the publishes at time t
    before the updates at t: the held ghost follows one period later). ForcedPublish creates the
    objects and draws everything from the inputs, hiding every other block's ghost.

    Input ports: suggestion (AbstractValue[Suggestion]); X_WG (AbstractValue[RigidTransform]).
    State (abstract): held_ghost (HeldGhost; by default none, with any block possibly shown
    before, so a run from a reset context hides them all first).
    """

    def __init__(self, meshcat, period: float = 1.0 / 30.0, finger_opening: float = 0.04,
                 blocks=()):
        super().__init__()
        self._meshcat = _AllMeshcats(_as_meshcat_list(meshcat))
        self._finger_opening = finger_opening
        self._blocks = tuple(blocks)
        self.DeclareAbstractInputPort("suggestion", AbstractValue.Make(NO_SUGGESTION))
        self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self._held_ghost = self.DeclareAbstractState(AbstractValue.Make(HeldGhost()))
        self.DeclareInitializationPublishEvent(self._create_objects)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._record_held_ghost)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._draw_periodic)
        self.DeclareForcedPublishEvent(self._create_and_draw)

    def _create_objects(self, context):
        m = self._meshcat
        meshes = example_robot_data_share() / "robots/panda_description/meshes/collision"
        opening = self._finger_opening
        X_GH = RigidTransform([0.0, 0.0, -Z_HG])
        X_GL = X_GH @ RigidTransform([0.0, opening, Z_HF])
        X_GR = X_GH @ RigidTransform(RotationMatrix.MakeZRotation(np.pi), [0.0, -opening, Z_HF])
        for look, rgba in GHOST_COLORS.items():
            path = f"{ROOT}/ghost_{look}"
            m.SetObject(f"{path}/hand", Mesh(str(stl_as_obj(meshes / "hand.stl"))), rgba)
            m.SetTransform(f"{path}/hand", X_GH)
            for name, X in (("left", X_GL), ("right", X_GR)):
                m.SetObject(f"{path}/{name}", Mesh(str(stl_as_obj(meshes / "finger.stl"))), rgba)
                m.SetTransform(f"{path}/{name}", X)
            m.SetProperty(path, "visible", False)
        for look, rgba in RAY_COLORS.items():
            # A unit cylinder from z = 0 to 1 in the ray's frame, scaled along z to the hit.
            m.SetObject(f"{ROOT}/ray_{look}/line", Cylinder(0.0015, 1.0), rgba)
            m.SetTransform(f"{ROOT}/ray_{look}/line", RigidTransform([0, 0, 0.5]))
            m.SetProperty(f"{ROOT}/ray_{look}", "visible", False)
        m.SetObject(f"{ROOT}/target/dot", Sphere(0.006), RAY_COLORS["ok"])
        m.SetObject(f"{ROOT}/target/tick", Cylinder(0.002, 0.03), RAY_COLORS["ok"])
        m.SetTransform(f"{ROOT}/target/tick", RigidTransform([0, 0, 0.015]))
        m.SetProperty(f"{ROOT}/target", "visible", False)
        for b in self._blocks:  # the held block's ghost at a placement: its own colour, translucent
            r, g, bl, _ = COLORS[b.color]
            m.SetObject(f"{ROOT}/held/{b.name}", Box(*b.size), Rgba(r, g, bl, 0.4))
            m.SetProperty(f"{ROOT}/held/{b.name}", "visible", False)

    def _create_and_draw(self, context):
        self._create_objects(context)
        self._draw_suggestion(context)
        held = self._held(context)
        self._draw_held(HeldGhost(held, self._X_WO(context) if held >= 0 else None, UNKNOWN))

    def _draw_periodic(self, context):
        self._draw_suggestion(context)
        self._draw_held(context.get_abstract_state(self._held_ghost).get_value())

    def _record_held_ghost(self, context, state):
        held = self._held(context)
        before = context.get_abstract_state(self._held_ghost).get_value().block
        state.get_mutable_abstract_state(self._held_ghost).set_value(
            HeldGhost(held, self._X_WO(context) if held >= 0 else None, before))
        return EventStatus.Succeeded()

    def _held(self, context) -> int:
        """The block whose ghost belongs at the placement now (-1: none, also once reached)."""
        suggestion = self.GetInputPort("suggestion").Eval(context)
        X_WG = self.GetInputPort("X_WG").Eval(context)
        if suggestion.kind == "place" and se3.pose_distance(
                X_WG, suggestion.X_WG) > REACHED_DISTANCE:
            return suggestion.held_id
        return -1

    def _X_WO(self, context) -> RigidTransform:
        suggestion = self.GetInputPort("suggestion").Eval(context)
        return RigidTransform(RotationMatrix(suggestion.R_WO), suggestion.p_WO)

    def _draw_suggestion(self, context):
        """The ray, target and gripper ghost, from the inputs."""
        m = self._meshcat
        suggestion = self.GetInputPort("suggestion").Eval(context)
        X_WG = self.GetInputPort("X_WG").Eval(context)
        hit = suggestion.diagnostics.hit
        look = ("ok" if suggestion.valid else "unreachable" if suggestion.diagnostics.unreachable
                else "nothing")
        for name in RAY_COLORS:
            m.SetProperty(f"{ROOT}/ray_{name}", "visible", hit is not None and name == look)
        m.SetProperty(f"{ROOT}/target", "visible", hit is not None)
        if hit is not None:
            ray = f"{ROOT}/ray_{look}"
            m.SetTransform(ray, RigidTransform(X_WG.rotation(), X_WG.translation()))
            m.SetProperty(ray, "scale", [1.0, 1.0, max(hit.distance, 1e-4)])
            m.SetTransform(f"{ROOT}/target", RigidTransform(_z_frame(hit.n_W), hit.p_WT))
        shown = None
        if suggestion.valid:
            X_WS = suggestion.X_WG
            if se3.pose_distance(X_WG, X_WS) > REACHED_DISTANCE:
                shown = "snapped" if suggestion.snapped else "plain"
                m.SetTransform(f"{ROOT}/ghost_{shown}", X_WS)
        for name in GHOST_COLORS:
            m.SetProperty(f"{ROOT}/ghost_{name}", "visible", name == shown)

    def _draw_held(self, ghost: HeldGhost):
        m = self._meshcat
        maybe_shown = (range(len(self._blocks)) if ghost.before == UNKNOWN
                       else [ghost.before] if ghost.before >= 0 else [])
        for i in maybe_shown:
            if i != ghost.block:
                m.SetProperty(f"{ROOT}/held/{self._blocks[i].name}", "visible", False)
        if ghost.block >= 0:
            path = f"{ROOT}/held/{self._blocks[ghost.block].name}"
            m.SetTransform(path, ghost.X_WO)
            if ghost.block != ghost.before:
                m.SetProperty(path, "visible", True)
