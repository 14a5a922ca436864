# tower_top_bounces: a kinematic episode (format: tests/test_corpus.py)
description: 'The top block of a standing tower bounces 7 mm, four times: no knock.'
kind: kinematic
dt: 0.05
blocks:
  - {color: pink, at: [0.5, 0.0]}
  - {color: pink, at: [0.5, 0.0, 0.048]}
  - {color: pink, at: [0.5, 0.0, 0.08]}
script:
  - {op: wait, seconds: 1.5}
  - {op: push, k: 2, delta: [0, 0, 0.007], steps: 2}
  - {op: push, k: 2, delta: [0, 0, -0.007], steps: 2}
  - {op: push, k: 2, delta: [0, 0, 0.007], steps: 2}
  - {op: push, k: 2, delta: [0, 0, -0.007], steps: 2}
  - {op: push, k: 2, delta: [0, 0, 0.007], steps: 2}
  - {op: push, k: 2, delta: [0, 0, -0.007], steps: 2}
  - {op: push, k: 2, delta: [0, 0, 0.007], steps: 2}
  - {op: push, k: 2, delta: [0, 0, -0.007], steps: 2}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: pink3, block: null}
    - {t: 1.05, code: tower, block: null}
