# grasp_without_lift: a physical episode (format: tests/test_corpus.py)
description: 'Near miss of a pick: the fingers close on a blue cube and open again without lifting it: no pick, no failure, no release.'
kind: physical
duration: 9.0
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.12]}
waypoints:
  - {start: 0.0, to: [0.45, 0.0, 0.10]}
  - {start: 2.5, to: [0.45, 0.0, 0.018]}
  - {start: 5.5, closed: true}
  - {start: 7.0}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 9.0, code: timeout, block: null}
