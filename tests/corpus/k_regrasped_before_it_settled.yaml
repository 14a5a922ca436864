# regrasped_before_it_settled: a kinematic episode (format: tests/test_corpus.py)
description: 'Set down and grasped again at once: unresolved (grasped again); set down again and left:
  place.'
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
  - {op: step, n: 4}
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.02]}
  - {op: carry, k: 0, delta: [0, 0, -0.019], steps: 5}
  - {op: release}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: release, block: blue_0}
    - {t: 2.95, code: unresolved, block: blue_0, reason: grasped again}
    - {t: 3.35, code: pickt, block: blue_0}
    - {t: 4.0, code: release, block: blue_0}
    - {t: 5.0, code: place, block: blue_0}
