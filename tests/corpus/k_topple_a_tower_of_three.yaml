# topple_a_tower_of_three: a kinematic episode (format: tests/test_corpus.py)
description: 'A standing 3-high pink tower toppled: its top two fall, one erkno for the collapse (naming
  the lowest block knocked), pink1.'
kind: kinematic
dt: 0.05
blocks:
  - {color: pink, at: [0.5, 0.0]}
  - {color: pink, at: [0.5, 0.0, 0.048]}
  - {color: pink, at: [0.5, 0.0, 0.08]}
script:
  - {op: wait, seconds: 1.5}
  - {op: push, k: 1, delta: [0.03, 0, 0], steps: 2}
  - {op: push, k: 2, delta: [0.05, 0, 0], steps: 2}
  - {op: fall, k: 1, to: [0.56, 0, 0.016], steps: 3}
  - {op: fall, k: 2, to: [0.62, 0, 0.016], steps: 5}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: pink3, block: null}
    - {t: 1.05, code: tower, block: null}
    - {t: 1.55, code: erkno, block: pink_1}
    - {t: 1.55, code: pink1, block: null}
