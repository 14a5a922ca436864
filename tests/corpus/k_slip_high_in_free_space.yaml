# slip_high_in_free_space: a kinematic episode (format: tests/test_corpus.py)
description: 'Carried 10 cm up, it falls out to the table: pickt, erpop; lying still on the table afterwards
  it is no place (a lost block is never a place).'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.1]}
  - {op: slip, k: 0, delta: [0, 0, -0.1], steps: 6}
  - {op: wait, seconds: 3.0}
  - {op: release}
  - {op: wait, seconds: 3.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 1.25, code: erpop, block: blue_0}
