# build_a_tower_of_three: a kinematic episode (format: tests/test_corpus.py)
description: 'Two places make a 3-high blue tower: blue2, blue3 and tower.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.4, 0.0]}
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 1}
  - {op: carry, k: 1, delta: [0, 0, 0.08]}
  - {op: carry, k: 1, delta: [0.1, 0, 0]}
  - {op: carry, k: 1, delta: [0, 0, -0.047], steps: 10}
  - {op: release}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.2, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.015], steps: 10}
  - {op: release}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_1}
    - {t: 2.4, code: release, block: blue_1}
    - {t: 3.4, code: place, block: blue_1}
    - {t: 3.4, code: blue2, block: null}
    - {t: 5.1, code: pickt, block: blue_0}
    - {t: 7.05, code: release, block: blue_0}
    - {t: 8.05, code: place, block: blue_0}
    - {t: 8.05, code: blue3, block: null}
    - {t: 8.05, code: tower, block: null}
