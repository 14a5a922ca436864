# slip_at_15mm: a kinematic episode (format: tests/test_corpus.py)
description: 'The block slips out after 15 mm of lift: pickt, then erpop; the fingers then shut on nothing,
  which is no erair.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.015], steps: 5}
  - {op: slip, k: 0, delta: [0, 0.03, -0.015], steps: 3}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.55, code: pickt, block: blue_0}
    - {t: 0.75, code: erpop, block: blue_0}
