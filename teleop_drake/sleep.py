"""Resting blocks far from anything moving sleep: their floating joints are locked, so SAP drops
their degrees of freedom and their contacts, and the farthest leave the proximity engine too.

 station ──plant_state, body_poses, body_spatial_velocities──► BlockSleepPolicy ──sleep_state──►
     SleepingStepper (between AdvanceTo steps): apply_sleep_states changes the plant's and
     SceneGraph's context

Why it is split so. Locking a joint and removing a geometry's proximity role change the plant's
parameters and SceneGraph's state in the context, which no event of another system may touch; so
the decision is a LeafSystem (its rest timers are declared state) and `SleepingStepper` applies it
between `Simulator.AdvanceTo` steps of one `period`, the way Drake changes a context while it
simulates.

A block sleeps (state LOCKED) once it has rested `rest_time` and no robot geometry, nor a moving
block, is within reach of it; reach covers what the mover can travel before the next decision is
applied (its speed plus a headroom, over two periods) and a wake distance. A sleeping block keeps
its contact geometry, so whatever touches it before it wakes meets a block that holds still. One
also far (`deep_distance` beyond reach) from every awake block and from the robot loses its
proximity role (state DEEP): the broad phase no longer sees it, which is most of the saving. It
is given back its role (LOCKED) as soon as something awake comes within that distance, long
before anything could reach it, and wakes as any sleeper does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, CollisionFilterDeclaration, Cylinder, GeometrySet, Role, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import SimulatorStatus
from pydrake.systems.framework import BasicVector, LeafSystem

AWAKE, LOCKED, DEEP = 0, 1, 2
GRAVITY = 9.81


@dataclass(frozen=True)
class SleepParams:
    """How the policy decides; see the module docstring. Distances in metres, speeds in m/s."""

    period: float = 0.02
    rest_time: float = 0.25
    rest_speed: float = 0.001  # a block slower than this (and rest_angular_speed) rests
    rest_angular_speed: float = 0.01  # rad/s
    wake_distance: float = 0.03  # from the robot's geometry, beyond what it travels in two periods
    block_wake_distance: float = 0.01  # from a moving block, likewise
    speed_headroom: float = 0.3  # a mover may speed up by this much before the next decision
    hysteresis: float = 0.01  # an awake block sleeps this much farther than a sleeper wakes
    deep_distance: float = 0.03  # beyond reach of everything awake: the block leaves the broad phase
    drop_geometry: bool = True  # False: sleepers keep their geometry (LOCKED, never DEEP)

    @property
    def lookahead(self) -> float:
        """How long a mover may move before a decision made now reaches the plant: the decision sees
        poses up to one period old, and is applied at the next step boundary."""
        return 2.0 * self.period


def point_box_distances(points, box_centers, box_rotations, box_half_extents) -> np.ndarray:
    """D[i, k]: the distance from points[k] to box i (0 inside it)."""
    local = (points[None, :, :] - box_centers[:, None, :]) @ box_rotations  # rows: R_WB^T p_BoP
    excess = np.maximum(np.abs(local) - box_half_extents[:, None, :], 0.0)
    return np.sqrt(np.einsum("nkj,nkj->nk", excess, excess))


def block_distance_bounds(centers, rotations, half_extents, radii, columns) -> np.ndarray:
    """B[i, c]: a lower bound on the distance between block i and block columns[c] (each block's
    box against the other's bounding sphere; inf for a block and itself)."""
    to_column = point_box_distances(centers[columns], centers, rotations, half_extents)  # (N, C)
    from_column = point_box_distances(centers, centers[columns], rotations[columns],
                                      half_extents[columns]).T  # (N, C)
    bounds = np.maximum(to_column - radii[columns][None, :], from_column - radii[:, None])
    bounds[columns, np.arange(len(columns))] = np.inf
    return bounds


def decide(params: SleepParams, previous, rest_time, elapsed, block_centers, block_rotations,
           block_half_extents, block_speeds, block_angular_speeds, sphere_centers, sphere_radii,
           sphere_speeds):
    """(states, rest times) of the blocks after `elapsed` seconds, from the `previous` states (AWAKE,
    LOCKED or DEEP per block), their rest times, the blocks' poses and speeds and the robot's
    bounding spheres with their speeds. A pure function of its arguments."""
    p = params
    L = p.lookahead
    previous = np.asarray(previous)
    awake_before = previous == AWAKE
    resting = (block_speeds < p.rest_speed) & (block_angular_speeds < p.rest_angular_speed)
    rest_time = np.where(resting, np.asarray(rest_time) + elapsed, 0.0)
    radii = np.linalg.norm(block_half_extents, axis=1)
    box = (block_centers, block_rotations, block_half_extents)
    to_robot = point_box_distances(sphere_centers, *box) - sphere_radii[None, :]
    robot_reach = p.wake_distance + (sphere_speeds + p.speed_headroom) * L
    margin = np.where(awake_before, p.hysteresis, 0.0)
    near_robot = (to_robot < robot_reach[None, :] + margin[:, None]).any(axis=1)
    awake = (rest_time < p.rest_time) | near_robot
    movers = np.flatnonzero(awake_before & ~resting)
    if len(movers):
        reach = p.block_wake_distance + block_speeds[movers] * L + 0.5 * GRAVITY * L**2
        bounds = block_distance_bounds(*box, radii, movers)
        awake |= (bounds < reach[None, :] + margin[:, None]).any(axis=1)
    states = np.where(awake, AWAKE, LOCKED)
    if p.drop_geometry:
        deep_margin = np.where(previous == DEEP, 0.0, p.hysteresis)
        deep = ~awake & (to_robot > robot_reach[None, :] + p.deep_distance
                         + deep_margin[:, None]).all(axis=1)
        awake_now = np.flatnonzero(awake)
        if len(awake_now):
            # Whatever is awake might be pushed at the headroom speed, and might fall.
            reach = (p.deep_distance + (block_speeds[awake_now] + p.speed_headroom) * L
                     + 0.5 * GRAVITY * L**2)
            bounds = block_distance_bounds(*box, radii, awake_now)
            deep &= (bounds > reach[None, :] + deep_margin[:, None]).all(axis=1)
        states = np.where(deep, DEEP, states)
    return states, rest_time


@dataclass(frozen=True)
class RobotSpheres:
    """Spheres bounding each proximity geometry of the robot: body indices, centres in the body
    frame (p_BS), radii."""

    bodies: np.ndarray
    p_BS: np.ndarray
    radii: np.ndarray


def robot_bounding_spheres(plant, scene_graph, model_instance) -> RobotSpheres:
    """A bounding sphere for every proximity geometry of `model_instance`'s bodies (boxes,
    spheres and cylinders; ValueError names any other shape)."""
    inspector = scene_graph.model_inspector()
    bodies, centers, radii = [], [], []
    for index in plant.GetBodyIndices(model_instance):
        frame_id = plant.GetBodyFrameIdOrThrow(index)
        for geometry in inspector.GetGeometries(frame_id, Role.kProximity):
            shape = inspector.GetShape(geometry)
            if isinstance(shape, Sphere):
                radius = shape.radius()
            elif isinstance(shape, Box):
                radius = np.linalg.norm(shape.size()) / 2
            elif isinstance(shape, Cylinder):
                radius = np.hypot(shape.radius(), shape.length() / 2)
            else:
                raise ValueError(f"robot_bounding_spheres: no bound for a {type(shape).__name__} "
                                 f"on {plant.get_body(index).name()}; add one to teleop_drake/sleep.py.")
            bodies.append(int(index))
            centers.append(inspector.GetPoseInFrame(geometry).translation())
            radii.append(radius)
    return RobotSpheres(np.array(bodies), np.array(centers), np.array(radii))


def quaternions_to_rotations(q_wxyz) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit quaternions (n, 4), scalar first as Drake keeps them."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


class BlockSleepPolicy(LeafSystem):
    """Which blocks sleep (see the module docstring): AWAKE, LOCKED or DEEP per block.

    Input ports: plant_state (nq + nv), the plant's: the blocks' floating joints' [quaternion,
        position] and [angular, linear velocity] in the world, at `block_q_starts`,
        `block_v_starts`; body_poses (AbstractValue[list[RigidTransform]]) and
        body_spatial_velocities (AbstractValue[list[SpatialVelocity]]), the plant's, for the
        robot's bodies.
    Output ports: sleep_state (N): the states the last update decided.
    State (discrete, 2N + 1): the states, the rest times, and the time of the last update (every
    `params.period`). The blocks start awake and rested: they are meant to start settled, as
    `diagram.make_blocks` leaves them.
    """

    def __init__(self, params: SleepParams, num_positions: int, num_velocities: int,
                 block_q_starts, block_v_starts, block_half_extents, robot: RobotSpheres):
        super().__init__()
        self._params = params
        q = np.asarray(block_q_starts, dtype=int)[:, None]
        v = num_positions + np.asarray(block_v_starts, dtype=int)[:, None]
        self._q = q + np.arange(7)  # rows: qw qx qy qz x y z
        self._v = v + np.arange(6)  # rows: wx wy wz vx vy vz
        self._half = np.asarray(block_half_extents, dtype=float).reshape(-1, 3)
        self._robot = robot
        # Each robot body once; its spheres index into them.
        self._robot_bodies, self._sphere_body = np.unique(robot.bodies, return_inverse=True)
        self._n = len(self._half)
        self.DeclareVectorInputPort("plant_state", num_positions + num_velocities)
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractInputPort("body_spatial_velocities",
                                      AbstractValue.Make([SpatialVelocity()]))
        # The blocks start at rest (the station's clutter is settled before the run), so those far
        # from the robot may sleep at the first update.
        self._state = self.DeclareDiscreteState(np.concatenate(
            [np.zeros(self._n), np.full(self._n, params.rest_time), [0.0]]))
        self.DeclarePeriodicDiscreteUpdateEvent(params.period, 0.0, self._update)
        self.DeclareVectorOutputPort("sleep_state", self._n, self._calc,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        n, r = self._n, self._robot
        plant_state = self.get_input_port(0).Eval(context)
        q, v = plant_state[self._q], plant_state[self._v]
        poses = self.get_input_port(1).Eval(context)
        velocities = self.get_input_port(2).Eval(context)
        X_robot = np.array([poses[i].GetAsMatrix34() for i in self._robot_bodies])[self._sphere_body]
        V_robot = np.array([velocities[i].get_coeffs() for i in self._robot_bodies])[self._sphere_body]
        p_BS_W = (X_robot[:, :, :3] @ r.p_BS[:, :, None])[:, :, 0]
        # A point S of body B moves at |v_B + w_B x p_BS|, at most |v_B| + |w_B| |p_BS|; the
        # sphere's surface at most |w_B| r_S faster.
        speeds = (np.linalg.norm(V_robot[:, 3:], axis=1)
                  + np.linalg.norm(V_robot[:, :3], axis=1) * (np.linalg.norm(p_BS_W, axis=1) + r.radii))
        states, rest_time = decide(
            self._params, x[:n], x[n:2 * n], context.get_time() - x[2 * n],
            q[:, 4:], quaternions_to_rotations(q[:, :4]), self._half,
            np.linalg.norm(v[:, 3:], axis=1), np.linalg.norm(v[:, :3], axis=1),
            X_robot[:, :, 3] + p_BS_W, r.radii, speeds,
        )
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.concatenate([states, rest_time, [context.get_time()]]))

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[:self._n])


class SleepingStepper:
    """Advances a Simulator in steps of the policy's period, putting the blocks into the states
    the policy asks for between steps (see `apply_sleep_states`)."""

    def __init__(self, policy: BlockSleepPolicy, scene, period: float):
        self.policy = policy
        self.scene = scene
        self.period = period

    def apply(self, root_context) -> np.ndarray:
        """Puts the blocks into the states the policy's output asks for now; returns them."""
        states = self.policy.get_output_port().Eval(self.policy.GetMyContextFromRoot(root_context))
        apply_sleep_states(self.scene, root_context, states)
        return states

    def advance_to(self, simulator, t_final: float):
        """As `simulator.AdvanceTo(t_final)`, returning its last status; stops early where a
        monitor reports termination, as AdvanceTo does."""
        context = simulator.get_context()
        status = None
        while status is None or context.get_time() < t_final:
            self.apply(simulator.get_mutable_context())
            boundary = (np.floor(context.get_time() / self.period + 1e-9) + 1) * self.period
            status = simulator.AdvanceTo(min(boundary, t_final))
            if status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition:
                break
        return status


def applied_sleep_states(scene, root_context) -> np.ndarray:
    """The state (AWAKE, LOCKED, DEEP) each block is in, in `root_context`."""
    plant, scene_graph = scene.plant, scene.scene_graph
    plant_context = plant.GetMyContextFromRoot(root_context)
    inspector = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(root_context)).inspector()
    states = []
    for joint, geometries in zip(scene.block_joints, scene.block_geometries):
        if not joint.is_locked(plant_context):
            states.append(AWAKE)
        else:
            states.append(LOCKED if inspector.GetProximityProperties(geometries[0]) is not None
                          else DEEP)
    return np.array(states)


def apply_sleep_states(scene, root_context, states) -> None:
    """Locks or unlocks each block's floating joint and removes or gives back its proximity
    geometry, so that block k is in states[k]. A block given back its geometry is excluded again
    from the robot's inert shapes (`Scene.inert_shapes`), as the station declared."""
    plant, scene_graph = scene.plant, scene.scene_graph
    plant_context = plant.GetMyMutableContextFromRoot(root_context)
    sg_context = scene_graph.GetMyMutableContextFromRoot(root_context)
    now = applied_sleep_states(scene, root_context)
    source = plant.get_source_id()
    model = scene_graph.model_inspector()
    for k in np.flatnonzero(now != np.asarray(states)):
        geometries = scene.block_geometries[k]
        target = int(states[k])
        if target == DEEP:
            for g in geometries:
                scene_graph.RemoveRole(sg_context, source, g, Role.kProximity)
        elif now[k] == DEEP:
            for g in geometries:
                scene_graph.AssignRole(sg_context, source, g, model.GetProximityProperties(g))
            scene_graph.collision_filter_manager(sg_context).Apply(
                CollisionFilterDeclaration().ExcludeBetween(GeometrySet(scene.inert_shapes),
                                                            GeometrySet(geometries)))
        joint = scene.block_joints[k]
        if target == AWAKE:
            joint.Unlock(plant_context)
        elif not joint.is_locked(plant_context):
            joint.Lock(plant_context)
