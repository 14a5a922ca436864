# lost_block_lands_on_a_block: a kinematic episode (format: tests/test_corpus.py)
description: 'It slips out over another blue block and comes to rest on it: the tower is 2 high (blue2),
  but a lost block is no place.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.06]}
  - {op: carry, k: 0, delta: [0.1, 0, 0]}
  - {op: slip, k: 0, delta: [0, 0, -0.0275], steps: 3}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.5, code: pickt, block: blue_0}
    - {t: 2.0, code: erpop, block: blue_0}
    - {t: 3.05, code: blue2, block: null}
