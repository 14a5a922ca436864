# unstack_by_hand: a kinematic episode (format: tests/test_corpus.py)
description: 'The top of a standing tower picked up: the tower is 1 again (blue1), no erkno.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.5, 0.0, 0.048]}
script:
  - {op: wait, seconds: 1.5}
  - {op: grasp, k: 1}
  - {op: carry, k: 1, delta: [0, 0, 0.05]}
  - {op: carry, k: 1, delta: [0.1, 0, 0]}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: blue2, block: null}
    - {t: 1.85, code: blue1, block: null}
    - {t: 2.05, code: pickt, block: blue_1}
