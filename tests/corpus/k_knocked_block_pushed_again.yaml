# knocked_block_pushed_again: a kinematic episode (format: tests/test_corpus.py)
description: 'A knocked block keeps being pushed around on the table: one erkno.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.5, 0.0, 0.048]}
script:
  - {op: wait, seconds: 1.5}
  - {op: push, k: 1, delta: [0.05, 0, 0], steps: 3}
  - {op: fall, k: 1, to: [0.56, 0, 0.016], steps: 3}
  - {op: push, k: 1, delta: [0, 0.03, 0], steps: 4}
  - {op: push, k: 1, delta: [0, -0.03, 0], steps: 4}
  - {op: push, k: 1, delta: [0, 0.03, 0], steps: 4}
  - {op: push, k: 1, delta: [0, -0.03, 0], steps: 4}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: blue2, block: null}
    - {t: 1.55, code: erkno, block: blue_1}
    - {t: 1.55, code: blue1, block: null}
