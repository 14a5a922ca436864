# air_grasp: a kinematic episode (format: tests/test_corpus.py)
description: 'The gripper closes over the table on nothing: the fingers shut. One erair.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: move, delta: [0, -0.1, 0]}
  - {op: close_on_air}
  - {op: wait, seconds: 1.0}
  - {op: release}
  - {op: wait, seconds: 0.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.15, code: erair, block: null}
