# release_2cm_beside_a_tower: a kinematic episode (format: tests/test_corpus.py)
description: 'Let go 2 cm beside a blue block (face to face), 1 cm above its top; it falls to the table
  without touching it. meant for it: erpmi.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.4, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.148, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.038], steps: 10}
  - {op: release}
  - {op: fall, k: 0, to: [0.548, 0, 0.016], steps: 3}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: drop, block: blue_0}
    - {t: 3.6, code: erpmi, block: blue_0}
