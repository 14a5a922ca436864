# pink_set_on_blue: a kinematic episode (format: tests/test_corpus.py)
description: 'A pink block set down on a blue block: a place, but no tower (mixed colours)'
kind: kinematic
dt: 0.05
blocks:
  - {color: pink, at: [0.5, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.1, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.047], steps: 10}
  - {op: release}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: pink_0}
    - {t: 2.4, code: release, block: pink_0}
    - {t: 3.4, code: place, block: pink_0}
