# erbut_high_in_free_space: a kinematic episode (format: tests/test_corpus.py)
description: 'The gripper opens 10 cm over the table, nowhere near a tower: a drop flagged erbut.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.4, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0.1, 0.1]}
  - {op: release}
  - {op: fall, k: 0, to: [0.4, 0.1, 0.016], steps: 4}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 1.15, code: drop, block: blue_0}
    - {t: 1.15, code: erbut, block: blue_0}
    - {t: 2.4, code: unresolved, block: blue_0, reason: dropped with no target}
