# knock_a_standing_tower: a physical episode (format: tests/test_corpus.py)
description: 'A 2-high blue tower stands (blue2); the open gripper sweeps through its top block and pushes it off: erkno, blue1.'
kind: physical
duration: 10.0
blocks:
  - {color: blue, at: [0.45, 0.12]}
  - {color: blue, at: [0.45, 0.12, 0.0482]}
waypoints:
  - {start: 0.0, to: [0.45, 0.02, 0.06]}
  - {start: 4.0, to: [0.45, 0.30, 0.06]}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 1.1, code: blue2, block: null}
    - {t: 4.2, code: erkno, block: blue_1}
    - {t: 4.2, code: blue1, block: null}
    - {t: 10.0, code: timeout, block: null}
