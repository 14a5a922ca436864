# lift_9mm_is_no_pick: a kinematic episode (format: tests/test_corpus.py)
description: 'Near miss of the 1 cm lift: raised 9 mm, put back and let go. No pick, so the opening is
  no release.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.009], steps: 5}
  - {op: wait, seconds: 0.5}
  - {op: carry, k: 0, delta: [0, 0, -0.009], steps: 5}
  - {op: release}
  - {op: wait, seconds: 2.0}
expected:
  time_tolerance: 0.1  # s
  events: []
