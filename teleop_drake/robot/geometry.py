"""Dimensions of the Panda hand, shared by the simulation (scene.py) and the collision filter
(assist/collision/hand.py). Plain numbers, no Drake: the filter also runs where Drake is absent."""

# Frames along z: the hand frame H sits 0.1034 m behind G (panda_hand_tcp); each finger frame sits
# 0.0584 m in front of H and moves along +-y by the finger opening q.
Z_HG = 0.1034
Z_HF = 0.0584

# The URDF's hand and finger collision shapes are coarse avoidance spheres and cylinders (the hand's
# reaches 8 mm below the top of the finger pads, so no block could be grasped near its top). For
# contact we use boxes fitted to the model's collision meshes (hand.stl, finger.stl) instead:
# The hand box holds all of hand.stl (vertices x +-0.03164, y -0.10399 to 0.10043, z -0.02592 to
# 0.06596, rounded outward to 0.1 mm), the part behind the hand frame toward the flange included:
# with the gripper horizontal beside a standing block that part, 26 mm deep, would otherwise pass
# into the block. The simulation's contact box is the same, so the hand the filter keeps clear is
# the hand that touches things.
HAND_BOX_SIZE = (0.0634, 0.2045, 0.092)  # in the hand frame, z from -0.026 to 0.066
P_HAND_BOX = (0.0, -0.00175, 0.020)
FINGER_BOX_SIZE = (0.021, 0.022, 0.054)  # behind the pad: y from 0.0045 to 0.0265, z 0 to 0.054
P_FINGER_BOX = (0.0, 0.0155, 0.027)

# A block counts as held when the fingers, commanded closed, stopped on something (neither shut
# nor open: between these openings, m per finger) and the block's centre lies between the pads
# (within these |x|, |y|, |z| of the gripper frame G). Shared by the assistance and the study's
# event detector, so both call the same block "held".
HELD_OPENING = (0.004, 0.039)
PAD_REGION = (0.03, 0.06, 0.07)
