# drop_onto_a_tower: a kinematic episode (format: tests/test_corpus.py)
description: 'Let go 1 cm above a blue block (not supported: a drop); it lands on it and stays: the outcome
  of a drop meant for that block is a place.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.1, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.038], steps: 10}
  - {op: release}
  - {op: fall, k: 0, to: [0.6, 0, 0.048], steps: 2}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: drop, block: blue_0}
    - {t: 3.55, code: place, block: blue_0}
    - {t: 3.55, code: blue2, block: null}
