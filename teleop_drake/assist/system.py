"""The Assistance LeafSystem: a thin adapter from the diagram to the grasp and placement planners."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from teleop_drake.assist.collision.types import Boxes, blocks_and_table
from teleop_drake.assist.grasp import GraspPlanner
from teleop_drake.assist.implicit import ImplicitPlanner, MotionWindow
from teleop_drake.assist.place import PlacementPlanner, support_facet
from teleop_drake.messages import NO_SUGGESTION, Held, Suggestion
from teleop_drake.robot.geometry import HELD_OPENING, PAD_REGION


class Assistance(LeafSystem):
    """Offers a grasp where the gripper points, or, while it holds a block, a placement for it;
    `period` seconds apart (default 30 Hz). Given `implicit` (the imp condition), the offer is the
    implicit planner's inferred goal instead, and the grasp and placement planners go unused.

    Input ports:
        X_WG (AbstractValue[RigidTransform]): the measured gripper pose.
        body_poses (AbstractValue[list[RigidTransform]]): from the plant.
        gripper_closed (1): 1 while the gripper is commanded closed.
        q_arm (7): the arm's measured joint positions, the seed of the reachability checks.
        twist (6), imp only: the operator's twist (the source's `twist` port); above the implicit
            planner's `input_threshold` in norm it counts as input.
        buttons (4), imp only, optional: the source's buttons; any held counts as input too (so
            holding assist, twist still, does not restart the motion window).
    Output ports:
        suggestion (AbstractValue[Suggestion]): kind, pose, snapped, target, arm configuration;
            its diagnostics (ray hit, anchor, counts, timing) apart.
        held (AbstractValue[object]): the Held record of the block in the gripper, or None.
    State (abstract): the current Suggestion, the Held record, the running count of
        inverse-kinematics checks and, imp only, the implicit planner's MotionWindow; all
        recomputed by a periodic unrestricted update. The Held record is taken when the fingers
        close on a block (its support facet is the face that rests on the support then); its pose
        in the gripper is refreshed every update, so a block that slips is placed from where it now
        sits. The planners keep nothing between updates: all of it is here, so contexts are
        independent and a reset context starts afresh.
    """

    def __init__(self, grasp_planner: GraspPlanner | None, place_planner: PlacementPlanner | None,
                 block_body_indices, block_sizes, table_size, table_center_xy, finger_body_indices,
                 period: float = 1.0 / 30.0, implicit: ImplicitPlanner | None = None):
        super().__init__()
        self._grasp = grasp_planner
        self._place = place_planner
        self.implicit = implicit
        self._block_bodies = np.asarray(block_body_indices, dtype=int)
        self._fingers = tuple(int(i) for i in finger_body_indices)
        self._block_half_extents = np.asarray(block_sizes, float).reshape(-1, 3) / 2
        self._table = (tuple(table_size), tuple(table_center_xy))
        self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorInputPort("gripper_closed", 1)
        self.DeclareVectorInputPort("q_arm", 7)
        if implicit is not None:
            self.DeclareVectorInputPort("twist", 6)
            self.DeclareVectorInputPort("buttons", 4)
        self._suggestion = self.DeclareAbstractState(AbstractValue.Make(NO_SUGGESTION))
        self._held = self.DeclareAbstractState(AbstractValue.Make(None))
        self._checks = self.DeclareAbstractState(AbstractValue.Make(0))
        self._window = (None if implicit is None
                        else self.DeclareAbstractState(AbstractValue.Make(MotionWindow())))
        self.DeclareStateOutputPort("suggestion", self._suggestion)
        self.DeclareStateOutputPort("held", self._held)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def reachability_checks(self, context) -> int:
        """Inverse-kinematics checks made so far (for reports)."""
        return context.get_abstract_state(self._checks).get_value()

    def motion_window(self, context) -> MotionWindow:
        """imp only: the implicit planner's current motion window (for tests and reports)."""
        if self._window is None:
            raise RuntimeError("motion_window: this Assistance is explicit (no implicit planner); "
                               "build it with `implicit=ImplicitPlanner(...)` to have a motion window")
        return context.get_abstract_state(self._window).get_value()

    def scene_boxes(self, body_poses) -> Boxes:
        """The blocks at their current poses, then the table (id -1)."""
        poses = [body_poses[i] for i in self._block_bodies]
        return blocks_and_table([X.translation() for X in poses], [X.rotation().matrix() for X in poses],
                                self._block_half_extents, *self._table)

    def _held_block(self, X_WG: RigidTransform, body_poses, scene: Boxes, previous: Held | None):
        """The block between the closed fingers, or None."""
        X_GW = X_WG.inverse()
        left, right = (X_GW @ body_poses[i].translation() for i in self._fingers)
        opening = (left[1] - right[1]) / 2
        if not HELD_OPENING[0] < opening < HELD_OPENING[1]:
            return None
        p_GO = (scene.centers[:-1] - X_WG.translation()) @ X_WG.rotation().matrix()
        between = np.flatnonzero(np.all(np.abs(p_GO) < PAD_REGION, axis=1))
        if len(between) == 0:
            return None
        box = int(between[np.argmin(np.linalg.norm(p_GO[between], axis=1))])
        R_GO = X_WG.rotation().matrix().T @ scene.rotations[box]
        if previous is not None and previous.box == box:  # keep the facet; refresh X_GO
            return Held(box, R_GO, p_GO[box], previous.facet_axis, previous.facet_sign)
        return Held(box, R_GO, p_GO[box], *support_facet(scene.rotations[box]))

    def _update(self, context, state):
        previous = context.get_abstract_state(self._suggestion).get_value()
        held = context.get_abstract_state(self._held).get_value()
        X_WG = self.GetInputPort("X_WG").Eval(context)
        R_WG, p_WG = X_WG.rotation().matrix(), X_WG.translation()
        body_poses = self.GetInputPort("body_poses").Eval(context)
        scene = self.scene_boxes(body_poses)
        closed = self.GetInputPort("gripper_closed").Eval(context)[0] > 0.5
        q_port = self.GetInputPort("q_arm")
        q_seed = q_port.Eval(context).copy() if q_port.HasValue(context) else None
        held = self._held_block(X_WG, body_poses, scene, held) if closed else None
        if self.implicit is not None:
            suggestion, window = self._implicit_suggestion(context, R_WG, p_WG, scene, closed, held,
                                                           q_seed)
            state.get_mutable_abstract_state(self._window).set_value(window)
        elif held is not None and self._place is not None:
            suggestion = self._place.suggest(held, R_WG, p_WG, scene, q_seed)
        elif closed:
            suggestion = NO_SUGGESTION
        else:
            suggestion = self._grasp.suggest(R_WG, p_WG, scene, previous=previous, q_seed=q_seed)
        checks = context.get_abstract_state(self._checks).get_value() + suggestion.diagnostics.reach_checks
        state.get_mutable_abstract_state(self._suggestion).set_value(suggestion)
        state.get_mutable_abstract_state(self._held).set_value(held)
        state.get_mutable_abstract_state(self._checks).set_value(checks)

    def _implicit_suggestion(self, context, R_WG, p_WG, scene, closed, held,
                             q_seed) -> tuple[Suggestion, MotionWindow]:
        """The implicit planner's offer and next motion window; closed on nothing, no offer (as
        explicit), though the motion window is still tracked."""
        twist = self.GetInputPort("twist").Eval(context)
        buttons = self.GetInputPort("buttons")
        pressed = buttons.HasValue(context) and bool(np.any(buttons.Eval(context) > 0.5))
        active = pressed or np.linalg.norm(twist) > self.implicit.config.input_threshold
        t = context.get_time()
        window = context.get_abstract_state(self._window).get_value()
        if closed and held is None:
            return NO_SUGGESTION, self.implicit.track(window, t, R_WG, p_WG, active, None)
        suggestion, window, _ = self.implicit.update(window, t, R_WG, p_WG, active, scene, held, q_seed)
        return suggestion, window
