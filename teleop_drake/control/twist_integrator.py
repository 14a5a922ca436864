"""TwistIntegrator: operator twist -> gripper pose goal, plus the view/control-frame and home modes."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from teleop_drake import se3
from teleop_drake.messages import NUM_BUTTONS, WORKSPACE_VIEW, WRIST_VIEW, Button
from teleop_drake.robot.geometry import FINGER_BOX_SIZE, Z_HF, Z_HG
from teleop_drake.se3 import R_GD_WRIST, R_WD_WORKSPACE, pose_to_vector, vector_to_pose

# The goal's workspace, from the Panda's geometry (base at the world origin, on the table top z = 0).
# The shoulder, joint 2's axis, is 0.333 m above the base. From it the wrist (joint 6) is at most
# sqrt(0.316^2 + 0.0825^2) + sqrt(0.384^2 + 0.0825^2) = 0.719 m away (elbow straight), and the
# gripper frame G is at most sqrt(0.088^2 + (0.107 + 0.1034)^2) = 0.228 m beyond the wrist (the
# flange offset, the flange and the hand): no point farther than 0.947 m from the shoulder can be
# reached in any orientation, so a goal there only winds the arm up against its singularity.
P_W_SHOULDER = np.array([0.0, 0.0, 0.333])
REACH_RADIUS = 0.947
# The fingertips reach Z_HF + FINGER_BOX_SIZE[2] - Z_HG = 9 mm beyond G along the approach axis: with
# G this high, a gripper pointing straight down keeps them 3 mm above the table top.
MIN_GOAL_HEIGHT = Z_HF + FINGER_BOX_SIZE[2] - Z_HG + 0.003


def clamp_to_workspace(p_new, p_old, center=P_W_SHOULDER, radius: float = REACH_RADIUS,
                       z_min: float = MIN_GOAL_HEIGHT) -> np.ndarray:
    """The goal position `p_new` kept at least `z_min` high and within `radius` of `center`.

    Only motion that leads farther out is stopped: a goal that was already outside (`p_old`, e.g.
    set there) may stay as far out as it was and takes any step back in, so no command that leads
    back inside is refused and nothing jumps. The height is clamped first: pulling a point toward
    the shoulder never lowers it below the shoulder's height, which is above z_min."""
    p = np.array(p_new, dtype=float)
    p[2] = max(p[2], min(z_min, p_old[2]))
    limit = max(radius, float(np.linalg.norm(np.asarray(p_old) - center)))
    r = p - center
    distance = float(np.linalg.norm(r))
    if distance > limit:
        p = center + r * (limit / distance)
    return p


def stop_goal(X_WG_goal, X_WG_rest, X_WG_press, tap_step) -> RigidTransform:
    """The goal when the operator lets go: `X_WG_rest`, where the arm comes to rest, so it stops
    instead of running on to a goal that led it. A tap, released before the arm got going, still
    moves the goal from where the press began (`X_WG_press`) toward where the press took it, by up
    to `tap_step` (m, rad: one control tick at full speed), whichever of the two is farther from the
    press's start: every press moves the gripper, and no release sends it back."""
    X_tap = se3.step_toward(X_WG_press, X_WG_goal, *tap_step)
    if se3.pose_distance(X_tap, X_WG_press) > se3.pose_distance(X_WG_rest, X_WG_press):
        return X_tap
    return X_WG_rest


def rising(buttons, previous, button: Button) -> bool:
    return buttons[button] > 0.5 and previous[button] <= 0.5


class TwistIntegrator(LeafSystem):
    """Integrates the operator's twist over a fixed step into a gripper pose goal X_WG_goal.

    The twist (device frame, normalised) is scaled to `max_linear_speed` / `max_angular_speed` and
    expressed in the world frame through `R_WD_workspace` (workspace view; see
    `workspace_device_rotation`) or in the gripper frame (wrist view); "swap view"
    toggles which, and the `view` output tells the camera. The goal may run ahead of the measured
    gripper pose by at most `max_lead_distance` / `max_lead_angle`, so it never winds up while the
    arm is blocked. "Home" glides the goal back to `X_WG_home` at `home_speed` until it arrives or
    the operator moves. The goal is kept above the table and inside the reach sphere about the
    shoulder (`clamp_to_workspace`), whatever drives it; a command that leads back inside is always
    followed. While `assist_engaged` is 1 the goal glides toward `assist_target` instead
    (at the assist speeds) and the twist is ignored; when it drops, the operator's twist moves the
    goal on from wherever it is, so nothing jumps. Rotations are applied about the gripper origin.
    On a tick where the optional `stop` input is 1 (the operator let go of a key: `StopOnRelease`)
    the goal, which leads the arm while it is driven, comes back to `X_WG_rest`, the pose where
    the arm comes to rest (`PostureDiffIK`), so the arm stops there instead of running on; a tap
    still moves it a tick's worth (`stop_goal`).

    Input ports:
        twist (6), buttons (4): the operator contract.
        X_WG_measured (AbstractValue[RigidTransform]).
        assist_target (AbstractValue[RigidTransform]), assist_engaged (1): optional.
        stop (1), X_WG_rest (AbstractValue[RigidTransform]): optional.
    Output ports:
        X_WG_goal (AbstractValue[RigidTransform]).
        view (1): 0 workspace view (world frame control), 1 wrist view (gripper frame control).
        homing (1): 1 while gliding home.
    State (discrete): goal [p_WG (3), quaternion wxyz (4)], modes [view, homing, twisting],
        previous buttons (4), the goal where the twist last became nonzero [p (3), wxyz (4)].
    """

    def __init__(
        self,
        period: float,
        X_WG_home: RigidTransform,
        max_linear_speed: float = 0.15,
        max_angular_speed: float = 0.8,
        max_lead_distance: float = 0.05,
        max_lead_angle: float = 0.35,
        home_speed: float = 0.15,
        start_view: float = WORKSPACE_VIEW,
        R_WD_workspace: RotationMatrix = R_WD_WORKSPACE,
        assist_linear_speed: float = 0.12,
        assist_angular_speed: float = 0.8,
    ):
        super().__init__()
        self._period = period
        self._R_WD_workspace = R_WD_workspace
        self._X_WG_home = X_WG_home
        self._scale = np.array([max_angular_speed] * 3 + [max_linear_speed] * 3)
        self._tap_step = (max_linear_speed * period, max_angular_speed * period)
        self._max_lead = (max_lead_distance, max_lead_angle)
        self._home_step = (home_speed * period, home_speed / 0.15 * 0.8 * period)
        self._assist_step = (assist_linear_speed * period, assist_angular_speed * period)
        self.DeclareVectorInputPort("twist", 6)
        self.DeclareVectorInputPort("buttons", NUM_BUTTONS)
        self.DeclareAbstractInputPort("X_WG_measured", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractInputPort("assist_target", AbstractValue.Make(RigidTransform()))
        self.DeclareVectorInputPort("assist_engaged", 1)
        self.DeclareVectorInputPort("stop", 1)
        self.DeclareAbstractInputPort("X_WG_rest", AbstractValue.Make(RigidTransform()))
        self._goal = self.DeclareDiscreteState(pose_to_vector(X_WG_home))
        self._modes = self.DeclareDiscreteState([start_view, 0.0, 0.0])
        self._previous = self.DeclareDiscreteState(NUM_BUTTONS)
        self._press = self.DeclareDiscreteState(pose_to_vector(X_WG_home))
        self.DeclareAbstractOutputPort(
            "X_WG_goal", lambda: AbstractValue.Make(RigidTransform()), self._calc_goal,
            prerequisites_of_calc={self.discrete_state_ticket(self._goal)},
        )
        self.DeclareVectorOutputPort(
            "view", 1, lambda c, out: out.SetAtIndex(0, c.get_discrete_state(self._modes)[0]),
            prerequisites_of_calc={self.discrete_state_ticket(self._modes)},
        )
        self.DeclareVectorOutputPort(
            "homing", 1, lambda c, out: out.SetAtIndex(0, c.get_discrete_state(self._modes)[1]),
            prerequisites_of_calc={self.discrete_state_ticket(self._modes)},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def set_goal(self, context, X_WG: RigidTransform):
        """Resets the goal (e.g. to the measured pose at the start of a session)."""
        context.SetDiscreteState(self._goal, pose_to_vector(X_WG))
        context.SetDiscreteState(self._press, pose_to_vector(X_WG))

    def _calc_goal(self, context, output):
        output.set_value(vector_to_pose(context.get_discrete_state(self._goal).get_value()))

    def _update(self, context, discrete_state):
        twist = self.get_input_port(0).Eval(context)
        buttons = self.get_input_port(1).Eval(context)
        X_WG_measured = self.get_input_port(2).Eval(context)
        previous = context.get_discrete_state(self._previous).get_value()
        view, homing, twisting = context.get_discrete_state(self._modes).get_value()
        X_WG_goal = vector_to_pose(context.get_discrete_state(self._goal).get_value())
        X_WG_press = vector_to_pose(context.get_discrete_state(self._press).get_value())
        if np.any(twist != 0) and not twisting:
            X_WG_press = X_WG_goal
        stop = self.GetInputPort("stop")
        if stop.HasValue(context) and stop.Eval(context)[0] > 0.5:
            X_WG_goal = stop_goal(X_WG_goal, self.GetInputPort("X_WG_rest").Eval(context),
                                  X_WG_press, self._tap_step)

        if rising(buttons, previous, Button.VIEW):
            view = WRIST_VIEW if view == WORKSPACE_VIEW else WORKSPACE_VIEW
        if rising(buttons, previous, Button.HOME):
            homing = 1.0
        engaged_port = self.GetInputPort("assist_engaged")
        engaged = engaged_port.HasValue(context) and engaged_port.Eval(context)[0] > 0.5
        if np.any(twist != 0) or engaged:
            homing = 0.0  # the operator (or assist) takes over at once

        if engaged:
            target = self.GetInputPort("assist_target").Eval(context)
            X_WG_goal = se3.step_toward(X_WG_goal, target, *self._assist_step)
        elif homing:
            X_WG_goal = se3.step_toward(X_WG_goal, self._X_WG_home, *self._home_step)
            if se3.pose_distance(X_WG_goal, self._X_WG_home) < 1e-4:
                homing = 0.0
        else:
            V = self._scale * twist * self._period  # [dtheta, dp] in device axes
            R_WD = (
                self._R_WD_workspace if view == WORKSPACE_VIEW
                else X_WG_measured.rotation() @ R_GD_WRIST
            )
            dtheta_W, dp_W = R_WD @ V[:3], R_WD @ V[3:]
            X_WG_goal = RigidTransform(
                se3.rotation_exp(dtheta_W) @ X_WG_goal.rotation(),
                X_WG_goal.translation() + dp_W,
            )
        p_WG_previous = context.get_discrete_state(self._goal).get_value()[:3]
        X_WG_goal.set_translation(clamp_to_workspace(X_WG_goal.translation(), p_WG_previous))
        X_WG_goal = se3.step_toward(X_WG_measured, X_WG_goal, *self._max_lead)

        discrete_state.set_value(self._goal, pose_to_vector(X_WG_goal))
        discrete_state.set_value(self._modes, [view, homing, float(np.any(twist != 0))])
        discrete_state.set_value(self._previous, buttons)
        discrete_state.set_value(self._press, pose_to_vector(X_WG_press))

