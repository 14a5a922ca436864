# A dense table: 3 blue + 3 pink task blocks among 100 grey distractors over a 0.48 x 1.0 m region
# (106 blocks, three times the default's). Resting blocks far from the robot and from moving blocks
# sleep (their joints locked, the farthest out of the broad phase) so that it runs in real time on
# two cores; see teleop_drake/sleep.py and BENCHMARKS.md. Every other key is the default's.
name: dense
clutter:
  num_distractors: 100
  region_min: [0.30, -0.5]
  region_max: [0.78, 0.5]
physics:
  sleep_resting_blocks: true
