# high_drop_over_a_tower_bounces_off: a kinematic episode (format: tests/test_corpus.py)
description: 'Let go 5 cm above a blue block (over a tower, so no erbut); it hits it and bounces off:
  erfal.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.1, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, 0.002], steps: 10}
  - {op: release}
  - {op: fall, k: 0, to: [0.6, 0, 0.049], steps: 3}
  - {op: fall, k: 0, to: [0.66, 0, 0.016], steps: 4}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: drop, block: blue_0}
    - {t: 3.8, code: erfal, block: blue_0}
