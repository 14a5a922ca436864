# pick_task_block: a kinematic episode (format: tests/test_corpus.py)
description: 'A blue block lifted 5 cm: pickt.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.5, code: pickt, block: blue_0}
