# The synthetic study's scenario: the default one with resting blocks asleep (teleop_drake/sleep.py),
# which makes a 7-minute trial about 2-3x cheaper to simulate.
name: study
time_step: 0.003
clutter:
  num_distractors: 28
  seeds: {"1": 101, "2": 202, "3": 303}
control:
  max_linear_speed: 0.15
  max_angular_speed: 0.8
  filter_time_constant: 0.05
meshcat:
  port: 7000
assist:
  condition: exp     # con: no assistance; exp: explicit pointing (ray, ghost, assist button)
  device: auto       # collision kernels on cuda when a GPU is there, else cpu
  period: 0.0333333  # 30 Hz
  grasp:
    grasp_depth: 0.015
    standoff: 0.10
    snap_distance: 0.05
physics:
  sleep_resting_blocks: true
