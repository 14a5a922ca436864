# fall_off_the_edge_is_erfal: a kinematic episode (format: tests/test_corpus.py)
description: 'Let go half over a blue block; it lands on its edge and tips off to the table: it touched
  the tower and fell, erfal.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.116, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.038], steps: 10}
  - {op: release}
  - {op: fall, k: 0, to: [0.616, 0, 0.049], steps: 2}
  - {op: fall, k: 0, to: [0.634, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: drop, block: blue_0}
    - {t: 3.7, code: erfal, block: blue_0}
