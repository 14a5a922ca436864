# mixed_stack_pushed_apart: a kinematic episode (format: tests/test_corpus.py)
description: 'A blue block on a grey one pushed off: no tower of one colour, no erkno.'
kind: kinematic
dt: 0.05
blocks:
  - {color: grey, at: [0.5, 0.0]}
  - {color: blue, at: [0.5, 0.0, 0.048]}
script:
  - {op: wait, seconds: 1.5}
  - {op: push, k: 1, delta: [0.06, 0, 0], steps: 3}
  - {op: fall, k: 1, to: [0.56, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events: []
