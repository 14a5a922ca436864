# set_down_on_the_table_beside_a_tower: a kinematic episode (format: tests/test_corpus.py)
description: 'Near miss of erpmi: lowered all the way to the table 1 cm beside a blue block and let go
  there (supported): a place on the table.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.4, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.158, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.079], steps: 10}
  - {op: release}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: pickt, block: blue_0}
    - {t: 2.4, code: release, block: blue_0}
    - {t: 3.4, code: place, block: blue_0}
