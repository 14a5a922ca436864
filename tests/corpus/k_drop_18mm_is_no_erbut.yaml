# drop_18mm_is_no_erbut: a kinematic episode (format: tests/test_corpus.py)
description: 'Near miss of erbut: opened 1.8 cm over the table.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.4, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.018]}
  - {op: release}
  - {op: fall, k: 0, to: [0.4, 0, 0.016], steps: 2}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.8, code: pickt, block: blue_0}
    - {t: 1.15, code: drop, block: blue_0}
    - {t: 2.3, code: unresolved, block: blue_0, reason: dropped with no target}
