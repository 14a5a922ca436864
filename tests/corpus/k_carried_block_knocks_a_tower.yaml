# carried_block_knocks_a_tower: a kinematic episode (format: tests/test_corpus.py)
description: 'A carried grey block swept through the top of a standing blue tower knocks it off: erkno
  while the gripper holds another block.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.5, 0.0, 0.048]}
  - {color: grey, at: [0.4, 0.0]}
script:
  - {op: wait, seconds: 1.5}
  - {op: grasp, k: 2}
  - {op: carry, k: 2, delta: [0, 0, 0.032]}
  - {op: carry, k: 2, delta: [0.068, 0, 0], steps: 10}
  - {op: push, k: 1, delta: [0.05, 0, 0], steps: 3}
  - {op: fall, k: 1, to: [0.56, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: blue2, block: null}
    - {t: 2.1, code: picko, block: grey_0}
    - {t: 3.15, code: erkno, block: blue_1}
    - {t: 3.15, code: blue1, block: null}
