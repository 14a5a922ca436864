"""The Assistance LeafSystem: a thin adapter from the diagram to `GraspPlanner`."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from teleop_drake.assist.collision.types import Boxes
from teleop_drake.assist.grasp import NO_SUGGESTION, TABLE_ID, GraspPlanner, Suggestion


class Assistance(LeafSystem):
    """Offers a grasp where the gripper points, `period` seconds apart (default 30 Hz).

    Input ports:
        X_WG (AbstractValue[RigidTransform]): the measured gripper pose.
        body_poses (AbstractValue[list[RigidTransform]]): from the plant.
        gripper_closed (1): 1 while the gripper is commanded closed (no grasp is offered then).
    Output ports:
        suggestion (AbstractValue[Suggestion]): pose, kind, snapped, target, counts, timing.
    State (abstract): the current Suggestion, recomputed by a periodic unrestricted update.
    """

    def __init__(self, planner: GraspPlanner, block_body_indices, block_sizes, table_size,
                 table_center_xy, period: float = 1.0 / 30.0):
        super().__init__()
        self._planner = planner
        self._block_bodies = np.asarray(block_body_indices, dtype=int)
        n = len(self._block_bodies)
        table_half = np.asarray(table_size, float) / 2
        self._half_extents = np.vstack([np.asarray(block_sizes, float).reshape(n, 3) / 2, table_half])
        self._table_center = np.array([*table_center_xy, -table_half[2]])
        self._ids = np.append(np.arange(n), TABLE_ID)
        self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorInputPort("gripper_closed", 1)
        self._suggestion = self.DeclareAbstractState(AbstractValue.Make(NO_SUGGESTION))
        self.DeclareStateOutputPort("suggestion", self._suggestion)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def scene_boxes(self, body_poses) -> Boxes:
        """The blocks at their current poses, then the table (id -1)."""
        poses = [body_poses[i] for i in self._block_bodies]
        rotations = np.array([X.rotation().matrix() for X in poses] + [np.eye(3)])
        centers = np.array([X.translation() for X in poses] + [self._table_center])
        return Boxes(centers, rotations, self._half_extents, self._ids)

    def _update(self, context, state):
        previous = context.get_abstract_state(self._suggestion).get_value()
        if self.GetInputPort("gripper_closed").Eval(context)[0] > 0.5:
            suggestion = NO_SUGGESTION
        else:
            X_WG = self.GetInputPort("X_WG").Eval(context)
            scene = self.scene_boxes(self.GetInputPort("body_poses").Eval(context))
            suggestion = self._planner.suggest(X_WG.rotation().matrix(), X_WG.translation(), scene,
                                               previous=previous)
        state.get_mutable_abstract_state(self._suggestion).set_value(suggestion)


def suggestion_pose(suggestion: Suggestion) -> RigidTransform:
    from pydrake.math import RotationMatrix

    return RigidTransform(RotationMatrix(suggestion.R_WG), suggestion.p_WG)
