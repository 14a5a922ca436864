# lost_far_from_anything: a kinematic episode (format: tests/test_corpus.py)
description: 'Near miss of ercon: carried 2 cm clear of the grey block, it slips out: erpop.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: grey, at: [0.582, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.03]}
  - {op: carry, k: 0, delta: [0.03, 0, 0]}
  - {op: slip, k: 0, delta: [0, 0.0, -0.03], steps: 3}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.6, code: pickt, block: blue_0}
    - {t: 2.0, code: erpop, block: blue_0}
