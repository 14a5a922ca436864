# slip_after_the_lift: a physical episode (format: tests/test_corpus.py)
description: 'Grasped by its top few millimetres (the gripper frame 2 cm above the cube''s centre) and lifted: it rises 1.3 cm (pickt), then slips out and falls back to the table (erpop). The fingers then shut on nothing (no erair: the same attempt), and the cube lying still on the table is no place (a lost block is never a place).'
kind: physical
duration: 10.0
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.12]}
waypoints:
  - {start: 0.0, to: [0.45, 0.0, 0.10]}
  - {start: 2.5, to: [0.45, 0.0, 0.036]}
  - {start: 5.5, closed: true}
  - {start: 6.5, to: [0.45, 0.0, 0.10], closed: true}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 6.75, code: pickt, block: blue_0}
    - {t: 6.95, code: erpop, block: blue_0}
    - {t: 10.0, code: timeout, block: null}
