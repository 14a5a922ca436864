# tower_nudged_3mm: a kinematic episode (format: tests/test_corpus.py)
description: 'Near miss of a knock: the whole 3-high tower slides 3 mm; then its top alone is nudged 3
  mm. Still standing: no erkno, no milestone.'
kind: kinematic
dt: 0.05
blocks:
  - {color: pink, at: [0.5, 0.0]}
  - {color: pink, at: [0.5, 0.0, 0.048]}
  - {color: pink, at: [0.5, 0.0, 0.08]}
script:
  - {op: wait, seconds: 1.5}
  - {op: push, k: [0, 1, 2], delta: [0.003, 0, 0], steps: 3}
  - {op: wait, seconds: 0.5}
  - {op: push, k: 2, delta: [0.003, 0, 0], steps: 2}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: pink3, block: null}
    - {t: 1.05, code: tower, block: null}
