# lost_against_a_block: a kinematic episode (format: tests/test_corpus.py)
description: 'Carried 1 mm past a grey block and swept out of the fingers by it: ercon, not erpop, and
  no erair.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: grey, at: [0.582, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.012]}
  - {op: carry, k: 0, delta: [0.049, 0, 0]}
  - {op: slip, k: 0, delta: [0, 0.03, 0], steps: 1}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.0, code: pickt, block: blue_0}
    - {t: 2.0, code: ercon, block: blue_0}
