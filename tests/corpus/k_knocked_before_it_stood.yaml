# knocked_before_it_stood: a kinematic episode (format: tests/test_corpus.py)
description: 'Set on a block and knocked off within half a second, before it stood (1 s at rest): not
  a knock of a standing tower, but the place failed: erfal.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.1, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.047], steps: 10}
  - {op: release}
  - {op: step, n: 6}
  - {op: push, k: 0, delta: [0.05, 0, 0], steps: 3}
  - {op: fall, k: 0, to: [0.67, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: release, block: blue_0}
    - {t: 4.05, code: erfal, block: blue_0}
