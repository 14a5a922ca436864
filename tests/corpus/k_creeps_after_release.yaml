# creeps_after_release: a kinematic episode (format: tests/test_corpus.py)
description: 'Set down on the table, where it keeps creeping (2 cm/s) for 5 s: after 4 s the outcome is
  unresolved (not at rest).'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.0, 0.1, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.079], steps: 10}
  - {op: release}
  - {op: push, k: 0, delta: [0.1, 0, 0], steps: 100}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: release, block: blue_0}
    - {t: 6.4, code: unresolved, block: blue_0, reason: not at rest}
