"""Minimal reproduction: stepping a SAP MultibodyPlant after Joint::Lock crashes (SIGSEGV) when a
contact involves collision geometry registered on the world body. Pure Drake, no project code.

    .venv/bin/python bench/drake_joint_lock_repro.py CASE

CASE (each in its own process, since the crash kills it):
  world          three free boxes resting on a table registered on world_body(); lock box 0 after
                 0.2 s, step on: segmentation fault at the first step after the lock.
  world-unlocked as `world` without the lock: runs.
  world-airborne as `world`, but the locked box hangs 5 cm above the table, touching nothing, while
                 the other two rest on it: still crashes (any world contact, once anything is locked).
  world-apart    the table on the world body but nothing touching it (the boxes in free fall), one
                 locked: runs.
  welded         the table on its own body welded to the world: runs, lock and unlock alike.
"""

import sys

from pydrake.geometry import AddContactMaterial, Box, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder


def main(case: str) -> None:
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.003, discrete_contact_approximation="similar"), builder)
    props = ProximityProperties()
    AddContactMaterial(dissipation=10.0, point_stiffness=1e5, friction=CoulombFriction(0.5, 0.5),
                       properties=props)
    X_WT = RigidTransform([0, 0, -0.025])
    if case == "welded":
        table = plant.AddRigidBody("table", SpatialInertia.SolidBoxWithMass(10, 1, 1, 0.05))
        plant.WeldFrames(plant.world_frame(), table.body_frame(), X_WT)
        plant.RegisterCollisionGeometry(table, RigidTransform(), Box(1, 1, 0.05), "table", props)
    else:
        plant.RegisterCollisionGeometry(plant.world_body(), X_WT, Box(1, 1, 0.05), "table", props)
    boxes = []
    for i in range(3):
        box = plant.AddRigidBody(f"box{i}", SpatialInertia.SolidBoxWithMass(0.02, 0.03, 0.03, 0.03))
        plant.RegisterCollisionGeometry(box, RigidTransform(), Box(0.03, 0.03, 0.03), f"box{i}", props)
        z = {"world-airborne": 0.065 if i == 0 else 0.0155, "world-apart": 5.0}.get(case, 0.0155)
        plant.SetDefaultFloatingBaseBodyPose(box, RigidTransform([0.1 * i, 0, z]))
        boxes.append(box)
    plant.Finalize()
    simulator = Simulator(builder.Build())
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    joint = plant.GetJointByName("box0")  # the floating joint Drake added at Finalize
    if case == "world-airborne":
        joint.Lock(context)  # before it falls
    simulator.AdvanceTo(0.2)
    if case != "world-unlocked":
        joint.Lock(context)
    print(f"{case}: locked={joint.is_locked(context)}; stepping", flush=True)
    simulator.AdvanceTo(0.4)
    print(f"{case}: box0 at {plant.EvalBodyPoseInWorld(context, boxes[0]).translation()}", flush=True)
    joint.Unlock(context)
    simulator.AdvanceTo(0.6)
    print(f"{case}: unlocked and stepped on; box0 at "
          f"{plant.EvalBodyPoseInWorld(context, boxes[0]).translation()}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "world")
