# erbut_over_grey_clutter: a kinematic episode (format: tests/test_corpus.py)
description: 'Opened 5 cm over a grey block (no tower of its colour): erbut.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.4, 0.0]}
  - {color: grey, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.2, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, 0.002], steps: 10}
  - {op: release}
  - {op: fall, k: 0, to: [0.6, 0, 0.048], steps: 4}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: drop, block: blue_0}
    - {t: 2.4, code: erbut, block: blue_0}
    - {t: 3.65, code: unresolved, block: blue_0, reason: dropped with no target}
