# air_grasp_twice: a kinematic episode (format: tests/test_corpus.py)
description: Two closings on nothing are two attempts, two erair.
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: close_on_air}
  - {op: wait, seconds: 0.5}
  - {op: release}
  - {op: close_on_air}
  - {op: wait, seconds: 0.5}
  - {op: release}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.4, code: erair, block: null}
    - {t: 1.35, code: erair, block: null}
