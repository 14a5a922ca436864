# pick_warmup_pink_is_other: a kinematic episode (format: tests/test_corpus.py)
description: 'In the warm-up (blue only) a pink block is another block: picko.'
kind: kinematic
dt: 0.05
task:
  colors:
  - blue
  height: 3
blocks:
  - {color: pink, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.05]}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.5, code: picko, block: pink_0}
