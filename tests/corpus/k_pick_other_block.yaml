# pick_other_block: a kinematic episode (format: tests/test_corpus.py)
description: 'A grey block lifted 5 cm: picko.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: grey, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 1}
  - {op: carry, k: 1, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.5, code: picko, block: grey_0}
