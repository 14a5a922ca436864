# drop_low_away_from_towers: a kinematic episode (format: tests/test_corpus.py)
description: 'Let go 1.5 cm above the table, far from any blue block: a drop (not erbut: the table is
  within 2 cm), no target, so unresolved.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.4, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.0, 0.15, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.065], steps: 10}
  - {op: release}
  - {op: fall, k: 0, to: [0.4, 0.15, 0.016], steps: 2}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: drop, block: blue_0}
    - {t: 3.55, code: unresolved, block: blue_0, reason: dropped with no target}
