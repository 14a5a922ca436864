# pop_as_the_fingers_close: a kinematic episode (format: tests/test_corpus.py)
description: 'The fingers stop on the block, then it pops out sideways as they squeeze: erpop before any
  lift.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: slip, k: 0, delta: [0, 0.04, 0], steps: 2}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.5, code: erpop, block: blue_0}
