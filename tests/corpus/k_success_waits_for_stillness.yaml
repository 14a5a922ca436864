# success_waits_for_stillness: a kinematic episode (format: tests/test_corpus.py)
description: 'Both towers stand but the pink top wobbles (1 mm steps) for 2 s: success only once everything
  has been still for 1 s.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.0, 0.048]}
  - {color: blue, at: [0.45, 0.0, 0.08]}
  - {color: pink, at: [0.6, 0.0]}
  - {color: pink, at: [0.6, 0.0, 0.048]}
  - {color: pink, at: [0.6, 0.0, 0.08]}
script:
  - {op: wait, seconds: 1.5}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, 0.001, 0], steps: 1}
  - {op: push, k: 5, delta: [0, -0.001, 0], steps: 1}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: blue3, block: null}
    - {t: 1.05, code: tower, block: null}
    - {t: 1.05, code: pink3, block: null}
    - {t: 1.05, code: tower, block: null}
    - {t: 1.05, code: success, block: null}
