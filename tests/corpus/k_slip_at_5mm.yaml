# slip_at_5mm: a kinematic episode (format: tests/test_corpus.py)
description: 'The block slips out after 5 mm of lift, before the 1 cm that makes a pick: erpop and no
  pickt.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.005], steps: 5}
  - {op: slip, k: 0, delta: [0, 0.03, -0.005], steps: 3}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.75, code: erpop, block: blue_0}
