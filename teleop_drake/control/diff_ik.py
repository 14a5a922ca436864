"""Differential IK for the Panda arm: a kinematic model of the 7 arm joints, and Drake's
differential IK integrated open loop with the arm's limits and a nominal posture from a port."""

from __future__ import annotations

import logging

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DifferentialInverseKinematicsStatus,
    DoDifferentialInverseKinematics,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem, ValueProducer

from teleop_drake.robot.model import GRIPPER_FRAME

SOLUTION_FOUND = int(DifferentialInverseKinematicsStatus.kSolutionFound)


def diff_ik_parameters(arm_plant: MultibodyPlant, period: float, q_nominal,
                       joint_centering_gain: float = 1.0,
                       velocity_scale: float = 0.8) -> DifferentialInverseKinematicsParameters:
    """Differential IK parameters for the Panda arm.

    Joint positions are kept inside the model's limits (shrunk by 2 degrees so the PD controllers
    never press on a hard stop), velocities within `velocity_scale` of the Panda's, and the null space
    is pulled toward `q_nominal` with `joint_centering_gain`.
    """
    params = DifferentialInverseKinematicsParameters(7, 7)
    params.set_time_step(period)
    margin = np.deg2rad(2.0)
    lower = arm_plant.GetPositionLowerLimits() + margin
    upper = arm_plant.GetPositionUpperLimits() - margin
    params.set_joint_position_limits((lower, upper))
    v_max = velocity_scale * arm_plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-v_max, v_max))
    params.set_nominal_joint_position(np.asarray(q_nominal, dtype=float))
    params.set_joint_centering_gain(joint_centering_gain * np.eye(7))
    return params


class PostureDiffIK(LeafSystem):
    """Drake's DifferentialInverseKinematicsIntegrator with a nominal-posture input port.

    Each period it solves Drake's `DoDifferentialInverseKinematics` at the commanded positions and
    integrates the velocity open loop, exactly as DifferentialInverseKinematicsIntegrator does; the
    difference is that the null-space target comes from the `q_nominal` port, so assistance can pull
    the arm toward the configuration its reachability check found. (The Integrator keeps its nominal
    posture in the system's parameters, not in the context; Drake's newer
    DifferentialInverseKinematicsController has the port, but its OSQP prints a line per solve.)

    Input ports: X_AE_desired (AbstractValue[RigidTransform]): the gripper goal in the world;
        q_nominal (7): the posture the null space is pulled toward.
    Output ports: joint_positions (7).
    State (discrete): the commanded positions (7); the last solver status (1); a warning is logged
        when it starts or stops being "solution found".
    Cache: an arm-plant context, scratch space for the kinematics at the commanded positions (as
        the Integrator's "robot context"); each context of the diagram has its own.
    """

    def __init__(self, arm_plant: MultibodyPlant, period: float, q_nominal,
                 joint_centering_gain: float = 1.0, velocity_scale: float = 0.8):
        super().__init__()
        self._plant = arm_plant
        self._frame_E = arm_plant.GetFrameByName(GRIPPER_FRAME)
        self._period = period
        self._gains = (joint_centering_gain, velocity_scale)
        # Scratch space, not a function of the context: its positions are set inside the update
        # before each use, so it depends on nothing and is never recomputed.
        arm_context = AbstractValue.Make(arm_plant.CreateDefaultContext())
        self._arm_context = self.DeclareCacheEntry(
            "arm context", ValueProducer(allocate=arm_context.Clone, calc=lambda context, value: None),
            {self.nothing_ticket()})
        q_nominal = np.asarray(q_nominal, dtype=float)
        self.DeclareAbstractInputPort("X_AE_desired", AbstractValue.Make(RigidTransform()))
        self.DeclareVectorInputPort("q_nominal", 7)
        self._q = self.DeclareDiscreteState(q_nominal)
        self._status = self.DeclareDiscreteState([float(SOLUTION_FOUND)])
        self.DeclareStateOutputPort("joint_positions", self._q)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._integrate)

    def SetPositions(self, context, q) -> None:
        """Sets the commanded positions (call before simulating, like the Integrator's)."""
        context.SetDiscreteState(self._q, np.asarray(q, dtype=float))

    def _integrate(self, context, discrete_state):
        q = context.get_discrete_state(self._q).get_value()
        X_WE_desired = self.GetInputPort("X_AE_desired").Eval(context)
        q_nominal = self.GetInputPort("q_nominal").Eval(context)
        arm_context = self._arm_context.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
        self._plant.SetPositions(arm_context, q)
        params = diff_ik_parameters(self._plant, self._period, q_nominal, *self._gains)
        result = DoDifferentialInverseKinematics(
            self._plant, arm_context, X_WE_desired, self._frame_E, params)
        if result.status != DifferentialInverseKinematicsStatus.kNoSolutionFound:
            discrete_state.set_value(self._q, q + self._period * result.joint_velocities)
        # Logged when solving starts or stops succeeding, not on every flip between "stuck" and
        # "no solution" (near a joint limit the two alternate every few steps).
        ok = result.status == DifferentialInverseKinematicsStatus.kSolutionFound
        was_ok = context.get_discrete_state(self._status)[0] == SOLUTION_FOUND
        if ok != was_ok:
            logging.getLogger(__name__).warning(
                "differential IK status became %s at t=%.3f s", result.status.name, context.get_time())
        discrete_state.set_value(self._status, [SOLUTION_FOUND if ok else float(int(result.status))])
