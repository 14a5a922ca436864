# released_on_top_then_slides_off: a kinematic episode (format: tests/test_corpus.py)
description: 'Set down on a blue block (a release), then it slides off: erfal.'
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
  - {op: push, k: 0, delta: [0.03, 0, 0], steps: 6}
  - {op: fall, k: 0, to: [0.636, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: release, block: blue_0}
    - {t: 3.9, code: erfal, block: blue_0}
