# regrasp_after_a_slip: a kinematic episode (format: tests/test_corpus.py)
description: 'After a slip, a new attempt picks it up: pickt, erpop, pickt.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.03]}
  - {op: slip, k: 0, delta: [0, 0, -0.03], steps: 3}
  - {op: release}
  - {op: wait, seconds: 0.5}
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.03]}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.6, code: pickt, block: blue_0}
    - {t: 1.25, code: erpop, block: blue_0}
    - {t: 2.4, code: pickt, block: blue_0}
