# warmup_tower: a kinematic episode (format: tests/test_corpus.py)
description: 'The warm-up''s task (one blue tower of three): tower, success.'
kind: kinematic
dt: 0.05
task:
  colors:
  - blue
  height: 3
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.0, 0.048]}
  - {color: blue, at: [0.45, 0.0, 0.08]}
  - {color: pink, at: [0.6, 0.0]}
script:
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: blue3, block: null}
    - {t: 1.05, code: tower, block: null}
    - {t: 1.05, code: success, block: null}
