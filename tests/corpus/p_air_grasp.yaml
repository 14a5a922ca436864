# air_grasp: a physical episode (format: tests/test_corpus.py)
description: 'The gripper goes down over empty table and closes: the fingers shut on nothing, erair; opened again, nothing else.'
kind: physical
duration: 6.0
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.12]}
waypoints:
  - {start: 0.0, to: [0.45, -0.1, 0.04]}
  - {start: 3.5, closed: true}
  - {start: 5.0}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 3.9, code: erair, block: null}
    - {t: 6.0, code: timeout, block: null}
