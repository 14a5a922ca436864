# grasp_then_open_unlifted: a kinematic episode (format: tests/test_corpus.py)
description: 'Near miss: fingers close on a block and open again without lifting it. No pick, no failure,
  no release.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: wait, seconds: 1.0}
  - {op: release}
  - {op: wait, seconds: 2.0}
expected:
  time_tolerance: 0.1  # s
  events: []
