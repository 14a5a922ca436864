"""Differential IK for the Panda arm, as a teleoperation servo (MoveIt Servo is the model): Drake's
differential IK integrated open loop, with a nominal posture from a port, joint-velocity bounds that
keep a margin from the joint limits, slowing near singularities and sliding along their boundary,
and a damped least-squares step when Drake's solver cannot follow the commanded motion, so the arm
is never trapped.

The algorithms are plain functions, tested alone: `joint_velocity_bounds`, `singularity_scale`,
`boundary_step`, `bounded_damped_least_squares` and `next_episode` (the rate-limited status
report)."""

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
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem, ValueProducer

from teleop_drake.frames import BETA
from teleop_drake.robot.model import GRIPPER_FRAME
from teleop_drake.se3 import pose_to_vector, rotation_log, vector_to_pose

SOLUTION_FOUND = DifferentialInverseKinematicsStatus.kSolutionFound

# Joint limits (MoveIt Servo's "joint_limit_margins"): the command and the measured joints keep this
# far (rad) from every limit. The bound on a joint's velocity toward a limit falls linearly to zero
# over the last JOINT_LIMIT_RAMP before the margin, so the command decelerates (with a time constant
# of ramp / v_max, about 0.15 s) instead of stopping dead, and the PD controller's overshoot stays
# small (driven into the limits by ten motions, the plant's joints came no nearer than 0.098 rad).
JOINT_LIMIT_MARGIN = 0.1
JOINT_LIMIT_RAMP = 0.25

# Singularities, by the smallest singular value of the gripper's 6 x 7 spatial Jacobian J(q) (rad/s
# and m/s per rad/s; 0.22 at the home posture, 0.14 with the arm half stretched, 0 at full
# extension, where the elbow of the Panda is straight at q4 = -0.47 rad). Below SINGULAR_SLOW a
# step that leads toward the singularity is slowed, linearly down to none at SINGULAR_STOP, which is
# far enough from 0 that J still moves the gripper back at a usable speed (as Servo's
# lower/hard_stop_singularity_threshold, on sigma_min rather than the condition number, whose
# largest singular value says nothing about the nearness of a singularity).
SINGULAR_SLOW = 0.08
SINGULAR_STOP = 0.04
HOME_SPEED = 0.25  # of the joint speed limit (times velocity_scale) while homing in joint space
# (at 0.5, SAP failed to converge 2 s into the unwinding of tests/test_servo.py's wound wrist)

# Damping of the least-squares fallback, in the units of its weighted Jacobian's singular values (m/s
# per rad/s): motion along a direction whose singular value is below it is damped, not amplified.
DLS_DAMPING = 0.02

# Status report episodes: an episode (the IK slowed or held back the commanded motion) ends after it
# has been quiet this long, so a status that flickers at a boundary makes one episode, and no
# two lines are logged within this time.
REPORT_INTERVAL = 1.0

# Episode flags: what held the commanded motion back.
FALLBACK, SINGULAR, AT_LIMIT = 1, 2, 4
_FLAG_NAMES = ((FALLBACK, "Drake's IK could not follow, damped least squares used"),
               (SINGULAR, "slowed near a singularity"), (AT_LIMIT, "a joint at its limit margin"))


def joint_velocity_bounds(q_commanded, q_measured, lower, upper, v_max, period,
                          margin=JOINT_LIMIT_MARGIN, ramp=JOINT_LIMIT_RAMP):
    """(v_lower, v_upper): bounds on each joint's velocity that shrink to zero at `margin` inside
    its limits [lower, upper].

    The room left toward each limit is measured from whichever of the command and the measured
    joint is nearer that limit (the PD controller lags a command going toward a limit and overshoots
    one that stopped). Toward a limit the speed is at most v_max, at most room / ramp * v_max (a
    linear ramp to zero over the last `ramp` before the margin) and at most room / period (one step
    never crosses the margin); with no room left it is zero. Away from a limit the bound is always
    at least zero, so motion away from a limit is always allowed."""
    q_c, q_m = np.asarray(q_commanded, float), np.asarray(q_measured, float)
    room_up = (np.asarray(upper) - margin) - np.maximum(q_c, q_m)
    room_down = np.minimum(q_c, q_m) - (np.asarray(lower) + margin)

    def toward(room):
        return np.clip(np.minimum(v_max * room / ramp, room / period), 0.0, v_max)

    return -toward(room_down), toward(room_up)


def singularity_scale(sigma: float, sigma_ahead: float, slow: float = SINGULAR_SLOW,
                      stop: float = SINGULAR_STOP) -> float:
    """The factor on a joint step near a singularity, from the smallest singular value of J now
    (`sigma`) and one step ahead along the unscaled step (`sigma_ahead`), as MoveIt Servo scales.

    A step that does not lower sigma_min (away from the singularity, or along it) is never scaled:
    1. One that lowers it is scaled by 1 above `slow`, falling linearly to 0 at `stop` and below,
    and at most so far that sigma_min, linearly extrapolated, does not pass below `stop` in this
    step."""
    if sigma_ahead >= sigma:
        return 1.0
    scale = float(np.clip((sigma - stop) / (slow - stop), 0.0, 1.0))
    return min(scale, max(sigma - stop, 0.0) / (sigma - sigma_ahead))


def boundary_step(J, V, gradient, needed: float, v_max, damping: float = DLS_DAMPING) -> np.ndarray:
    """The damped least-squares joint velocity toward the twist `V` that keeps sigma_min from
    falling: min |J dq - V|^2 + damping^2 |dq|^2 subject to gradient . dq >= needed (the rate of
    change of sigma_min, linearised), by its closed form (the unconstrained solution, or the one on
    the constraint's boundary with one Lagrange multiplier); then scaled, direction kept, so that
    no joint exceeds `v_max`. It is the motion nearest the commanded one that slides along the
    singularity's boundary or leaves it, where scaling the whole step down would stop the arm."""
    J, V, g = np.asarray(J, float), np.asarray(V, float), np.asarray(gradient, float)
    H = J.T @ J + damping**2 * np.eye(J.shape[1])
    dq = np.linalg.solve(H, J.T @ V)
    if g @ dq < needed:
        H_g = np.linalg.solve(H, g)
        dq = dq + (needed - g @ dq) / (g @ H_g) * H_g
    peak = np.max(np.abs(dq) / v_max)
    return dq / peak if peak > 1.0 else dq


def bounded_damped_least_squares(J, V, v_lower, v_upper, v_max, damping: float = DLS_DAMPING):
    """Joint velocities that realise as much of the twist `V` as `J` and the bounds allow.

    The damped least-squares solution dq = J^T (J J^T + damping^2 I)^-1 V, first scaled (direction
    kept) so that no joint exceeds `v_max`; then each joint outside [v_lower, v_upper] is held at its
    bound and the rest of the twist is solved again with the other joints, until none is outside
    (the achievable part of the twist: a joint at a limit margin does what it may, the others make up
    what they can)."""
    J, V = np.asarray(J, float), np.asarray(V, float)

    def dls(J_free, V_free):
        return J_free.T @ np.linalg.solve(J_free @ J_free.T + damping**2 * np.eye(len(V_free)), V_free)

    dq = dls(J, V)
    peak = np.max(np.abs(dq) / v_max)
    if peak > 1.0:
        V, dq = V / peak, dq / peak
    free = np.ones(len(dq), dtype=bool)
    while True:
        outside = free & ((dq < v_lower) | (dq > v_upper))
        if not outside.any():
            return dq
        dq[outside] = np.clip(dq[outside], v_lower[outside], v_upper[outside])
        free &= ~outside
        if not free.any():
            return dq
        dq[free] = dls(J[:, free], V - J[:, ~free] @ dq[~free])


def next_episode(episode, t: float, flags: int, interval: float = REPORT_INTERVAL):
    """One step of the rate-limited status report: (the next episode state, a message or None).

    `episode` is [in_episode (0/1), t_start, t_last_flagged, t_last_logged, start_logged (0/1),
    flags seen]; `flags` (FALLBACK | SINGULAR | AT_LIMIT) says what held the motion back now (0:
    nothing). An episode starts at the first flagged step and ends once `interval` has passed with
    none; its start and its end (with its duration and what held it back) are logged, never two
    lines within `interval` (a start that comes too soon after the last line is logged late, with
    its start time)."""
    active, t_start, t_flagged, t_logged, start_logged, seen = episode
    message = None
    if flags:
        if not active:
            active, t_start, start_logged, seen = 1.0, t, 0.0, 0.0
        t_flagged, seen = t, float(int(seen) | flags)
        if not start_logged and t - t_logged >= interval:
            message = f"differential IK held the commanded motion back from t={t_start:.2f} s: " \
                      f"{describe(int(seen))}"
            t_logged, start_logged = t, 1.0
    elif active and t - t_flagged >= interval and t - t_logged >= interval:
        message = (f"differential IK follows the command again at t={t:.2f} s, after "
                   f"{t_flagged - t_start:.2f} s held back (t={t_start:.2f} to {t_flagged:.2f} s): "
                   f"{describe(int(seen))}")
        active, t_logged = 0.0, t
    return [active, t_start, t_flagged, t_logged, start_logged, seen], message


def describe(flags: int) -> str:
    return "; ".join(name for flag, name in _FLAG_NAMES if flags & flag)


def joint_step_toward(q, q_target, v_lower, v_upper, v_max, period: float) -> np.ndarray:
    """The joint velocity of one step along the straight joint-space line from q to `q_target`, as
    fast as the slowest joint allows at `v_max` (every joint arrives together), within the bounds
    [v_lower, v_upper]; reaching the target in one step when it is that near."""
    dq = (np.asarray(q_target, float) - np.asarray(q, float)) / period
    scale = np.max(np.abs(dq) / v_max)
    if scale > 1.0:
        dq = dq / scale
    return np.clip(dq, v_lower, v_upper)


def rest_positions(q, v, M, joint_damping):
    """The joints where a joint PD controller's damping alone brings an arm at `q`, moving at `v`,
    to rest once its command stops: q + D^-1 M v, with M the arm's mass matrix at q and D the
    diagonal of `joint_damping` (braking M dv/dt = -D v travels D^-1 M v). Held there, the PD's
    position error is zero when the arm stops, so its slow pole (stiffness over damping) has
    nothing to bring back."""
    return np.asarray(q, float) + np.linalg.solve(np.diag(joint_damping), np.asarray(M) @ v)


def diff_ik_parameters(arm_plant: MultibodyPlant, period: float, q_nominal, v_lower, v_upper,
                       joint_centering_gain: float = 1.0) -> DifferentialInverseKinematicsParameters:
    """Differential IK parameters for the Panda arm: joint velocities within [v_lower, v_upper]
    (from `joint_velocity_bounds`, which also keep the positions a margin inside the limits, so no
    position limits are set), the null space pulled toward `q_nominal` with
    `joint_centering_gain`."""
    params = DifferentialInverseKinematicsParameters(7, 7)
    params.set_time_step(period)
    params.set_joint_velocity_limits((v_lower, v_upper))
    params.set_nominal_joint_position(np.asarray(q_nominal, dtype=float))
    params.set_joint_centering_gain(joint_centering_gain * np.eye(7))
    return params


class PostureDiffIK(LeafSystem):
    """A teleoperation servo on Drake's differential IK, with a nominal-posture input port.

    Each period, at the commanded positions q:
    1. joint-velocity bounds from `joint_velocity_bounds(q, q_measured, ...)`: a 0.1 rad margin from
       every limit, measured on the simulated joints as well as on the command;
    2. Drake's `DoDifferentialInverseKinematics` toward X_AE_desired within those bounds, the null
       space pulled toward `q_nominal` (as DifferentialInverseKinematicsIntegrator does, but with the
       nominal posture from a port, so assistance can pull the arm toward the configuration its
       reachability check found);
    3. where it reports kStuck or kNoSolutionFound (it keeps the twist's direction, so one infeasible
       component, at a singularity or a joint margin, stops it all), the achievable part by
       `bounded_damped_least_squares` (rotation weighed as BETA m/rad against translation), so
       a command that leads away from a boundary always moves;
    4. below sigma_min = SINGULAR_SLOW, a step that leads toward the singularity (sigma_min one step
       ahead along it is smaller than now) is slowed (`singularity_scale`), to none at
       SINGULAR_STOP, and what the slowing takes off is replaced by `boundary_step`, the motion
       nearest the command that keeps sigma_min from falling, so the arm slides along the
       boundary toward a goal across it instead of stopping dead there (a goal across the wrist's
       singularity froze synthetic trials for minutes); a step away is never slowed;
    and integrates the velocity open loop. Joint speeds stay within `velocity_scale` of the
    Panda's. While the optional `homing` input is 1 (the operator pressed Home), it moves instead
    along the straight joint-space line to `q_nominal` at HOME_SPEED of those speeds
    (`joint_step_toward`): a Cartesian glide home cannot unwind a wrist wound against its limits,
    where synthetic operators once stood for minutes unable to point the gripper down.
    The joint controller gets the command as `desired_state`: the step's velocity, and
    until the next update the middle of the step, where the arm moving along it at that velocity
    is on average (so the position error averages zero, and a held command has zero velocity at
    once; a velocity derived from the positions would lag them a step, and the arm would coast a
    step past a command that stopped).

    Stop (where the optional `stop` input is connected; `joint_damping` is the joint controller's
    damping, Nm s/rad, None: stop at the command): on a tick where `stop` is 1 the command jumps
    to `rest_positions`, the joints where the controller's damping alone brings the moving arm to
    rest, and holds there with zero velocity, instead of stopping dead where it was and letting
    the arm overshoot and creep back (the slow pole of the overdamped joint PD, about 20/s).
    `X_WG_rest` is the gripper pose there, for the stages upstream to stop at the same pose on
    that tick.

    Input ports: X_AE_desired (AbstractValue[RigidTransform]): the gripper goal in the world;
        q_nominal (7): the posture the null space is pulled toward;
        q_measured (7): the simulated (or real) arm joints;
        stop (1), homing (1): optional.
    Output ports: joint_positions (7): the latest command;
        desired_state (14): [q (7), v (7)] for the joint controller, as above;
        X_WG_rest (AbstractValue[RigidTransform]): the gripper pose at the rest positions of the
        command now (kept up to date only where `stop` is connected).
    State (discrete): the commanded positions (7) and the step's velocity (7); the rest positions
        (7) and the gripper pose there [p (3), wxyz (4)]; the status report's episode (6, see
        `next_episode`): a warning is logged when the IK starts holding the commanded motion back
        and when it stops, at most once per REPORT_INTERVAL.
    Cache: an arm-plant context, scratch space for the kinematics at the commanded positions (as
        the Integrator's "robot context"); each context of the diagram has its own.
    """

    def __init__(self, arm_plant: MultibodyPlant, period: float, q_nominal,
                 joint_centering_gain: float = 1.0, velocity_scale: float = 0.8,
                 joint_damping=None):
        super().__init__()
        self._joint_damping = None if joint_damping is None else np.asarray(joint_damping, float)
        self._plant = arm_plant
        self._frame_E = arm_plant.GetFrameByName(GRIPPER_FRAME)
        self._period = period
        self._joint_centering_gain = joint_centering_gain
        self._limits = (arm_plant.GetPositionLowerLimits(), arm_plant.GetPositionUpperLimits())
        self._v_max = velocity_scale * arm_plant.GetVelocityUpperLimits()
        # Scratch space, not a function of the context: its positions are set inside the update
        # before each use, so it depends on nothing and is never recomputed.
        arm_context = AbstractValue.Make(arm_plant.CreateDefaultContext())
        self._arm_context = self.DeclareCacheEntry(
            "arm context", ValueProducer(allocate=arm_context.Clone, calc=lambda context, value: None),
            {self.nothing_ticket()})
        q_nominal = np.asarray(q_nominal, dtype=float)
        self.DeclareAbstractInputPort("X_AE_desired", AbstractValue.Make(RigidTransform()))
        self.DeclareVectorInputPort("q_nominal", 7)
        self.DeclareVectorInputPort("q_measured", 7)
        self.DeclareVectorInputPort("stop", 1)
        self.DeclareVectorInputPort("homing", 1)
        self._q = self.DeclareDiscreteState(q_nominal)
        self._v = self.DeclareDiscreteState(7)
        self._q_rest = self.DeclareDiscreteState(q_nominal)
        self._X_rest = self.DeclareDiscreteState(pose_to_vector(self._forward(q_nominal)))
        self._episode = self.DeclareDiscreteState([0.0, 0.0, 0.0, -np.inf, 0.0, 0.0])
        self.DeclareStateOutputPort("joint_positions", self._q)
        self.DeclareVectorOutputPort("desired_state", 14, self._calc_desired_state,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareAbstractOutputPort(
            "X_WG_rest", lambda: AbstractValue.Make(RigidTransform()),
            lambda context, output: output.set_value(
                vector_to_pose(context.get_discrete_state(self._X_rest).get_value())),
            prerequisites_of_calc={self.discrete_state_ticket(self._X_rest)})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._integrate)

    def _forward(self, q) -> RigidTransform:
        context = self._plant.CreateDefaultContext()
        self._plant.SetPositions(context, q)
        return self._plant.CalcRelativeTransform(context, self._plant.world_frame(), self._frame_E)

    def SetPositions(self, context, q) -> None:
        """Sets the commanded positions (call before simulating, like the Integrator's)."""
        q = np.asarray(q, dtype=float)
        context.SetDiscreteState(self._q, q)
        context.SetDiscreteState(self._v, np.zeros(7))
        context.SetDiscreteState(self._q_rest, q)
        context.SetDiscreteState(self._X_rest, pose_to_vector(self._forward(q)))

    def _calc_desired_state(self, context, output):
        q = context.get_discrete_state(self._q).get_value()
        v = context.get_discrete_state(self._v).get_value()
        output.SetFromVector(np.concatenate([q - self._period / 2 * v, v]))

    def _jacobian(self, arm_context, q):
        self._plant.SetPositions(arm_context, q)
        return self._plant.CalcJacobianSpatialVelocity(
            arm_context, JacobianWrtVariable.kV, self._frame_E, np.zeros(3),
            self._plant.world_frame(), self._plant.world_frame())

    def _sigma_min(self, arm_context, q) -> float:
        return float(np.linalg.svd(self._jacobian(arm_context, q), compute_uv=False)[-1])

    def _sigma_gradient(self, arm_context, q, sigma: float, h: float = 1e-6) -> np.ndarray:
        """d sigma_min / dq by forward differences (seven Jacobians, only near a singularity)."""
        return np.array([(self._sigma_min(arm_context, q + h * e) - sigma) / h for e in np.eye(7)])

    def _twist_to(self, arm_context, q, X_WE_desired: RigidTransform) -> np.ndarray:
        """The spatial velocity [w, v] that reaches `X_WE_desired` in one period from the pose at q."""
        self._plant.SetPositions(arm_context, q)
        X_WE = self._plant.CalcRelativeTransform(arm_context, self._plant.world_frame(), self._frame_E)
        return np.concatenate([rotation_log(X_WE_desired.rotation() @ X_WE.rotation().inverse()),
                               X_WE_desired.translation() - X_WE.translation()]) / self._period

    def _integrate(self, context, discrete_state):
        stop = self.GetInputPort("stop")
        if stop.HasValue(context) and stop.Eval(context)[0] > 0.5:
            q_rest = context.get_discrete_state(self._q_rest).get_value()
            discrete_state.set_value(self._q, q_rest)
            discrete_state.set_value(self._v, np.zeros(7))
            return
        q = context.get_discrete_state(self._q).get_value().copy()
        X_WE_desired = self.GetInputPort("X_AE_desired").Eval(context)
        q_nominal = self.GetInputPort("q_nominal").Eval(context)
        q_measured = self.GetInputPort("q_measured").Eval(context)
        arm_context = self._arm_context.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
        period = self._period
        v_lower, v_upper = joint_velocity_bounds(q, q_measured, *self._limits, self._v_max, period)

        homing = self.GetInputPort("homing")
        if homing.HasValue(context) and homing.Eval(context)[0] > 0.5:
            dq = joint_step_toward(q, q_nominal, v_lower, v_upper, HOME_SPEED * self._v_max, period)
            self._step(context, discrete_state, arm_context, q, dq, 0)
            return
        self._plant.SetPositions(arm_context, q)
        params = diff_ik_parameters(self._plant, period, q_nominal, v_lower, v_upper,
                                    self._joint_centering_gain)
        result = DoDifferentialInverseKinematics(
            self._plant, arm_context, X_WE_desired, self._frame_E, params)
        J = self._jacobian(arm_context, q)
        # Rotation weighed as BETA m/rad against translation (as in the pose distance): with 1 m/rad,
        # the fallbacks would give up centimetres of position for a tenth of a radian that the arm
        # cannot turn, and the gripper would wander off while the operator rolls it against a limit.
        S = np.array([BETA] * 3 + [1.0] * 3)
        flags = 0
        V_WE = None  # the twist to the goal, computed once where a fallback needs it
        if result.status == SOLUTION_FOUND:
            dq = np.asarray(result.joint_velocities)
        else:
            V_WE = self._twist_to(arm_context, q, X_WE_desired)
            dq = bounded_damped_least_squares(S[:, None] * J, S * V_WE, v_lower, v_upper,
                                              self._v_max)
            flags |= FALLBACK

        sigma = float(np.linalg.svd(J, compute_uv=False)[-1])
        if sigma < SINGULAR_SLOW:  # one more Jacobian, only near a singularity
            scale = singularity_scale(sigma, self._sigma_min(arm_context, q + period * dq))
            if scale < 1.0:
                # What the slowing takes off goes on along the boundary (or away): scaled to none,
                # a goal across the singularity froze the arm for minutes in synthetic trials.
                flags |= SINGULAR
                if V_WE is None:
                    V_WE = self._twist_to(arm_context, q, X_WE_desired)
                slide = boundary_step(S[:, None] * J, S * V_WE, self._sigma_gradient(arm_context, q, sigma),
                                      (SINGULAR_STOP - sigma) / period, self._v_max)
                dq = np.clip(scale * dq + (1.0 - scale) * slide, v_lower, v_upper)
        if np.any(v_upper <= 0.0) or np.any(v_lower >= 0.0):  # a joint's margin is used up
            flags |= AT_LIMIT
        self._step(context, discrete_state, arm_context, q, dq, flags)

    def _step(self, context, discrete_state, arm_context, q, dq, flags: int) -> None:
        """Takes the step dq: the command, its rest positions and pose, and the status report."""
        stop = self.GetInputPort("stop")
        period = self._period
        q_next = q + period * dq
        discrete_state.set_value(self._q, q_next)
        discrete_state.set_value(self._v, dq)
        if stop.HasValue(context):  # one mass matrix and one pose more, only where it can stop
            self._plant.SetPositions(arm_context, q_next)
            q_rest = q_next if self._joint_damping is None else rest_positions(
                q_next, dq, self._plant.CalcMassMatrix(arm_context), self._joint_damping)
            self._plant.SetPositions(arm_context, q_rest)
            discrete_state.set_value(self._q_rest, q_rest)
            discrete_state.set_value(self._X_rest, pose_to_vector(self._plant.CalcRelativeTransform(
                arm_context, self._plant.world_frame(), self._frame_E)))

        episode, message = next_episode(
            context.get_discrete_state(self._episode).get_value(), context.get_time(), flags)
        if message is not None:
            logging.getLogger(__name__).warning(message)
        discrete_state.set_value(self._episode, episode)
