# stack_two: a physical episode (format: tests/test_corpus.py)
description: 'A blue cube picked from above, carried over another and set on it (its bottom 3 mm over the top as the fingers open): pickt, release, place on blue_1, blue2.'
kind: physical
duration: 17.0
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.12]}
waypoints:
  - {start: 0.0, to: [0.45, 0.0, 0.10]}
  - {start: 2.5, to: [0.45, 0.0, 0.018]}
  - {start: 5.5, closed: true}
  - {start: 6.5, to: [0.45, 0.0, 0.10], closed: true}
  - {start: 9.0, to: [0.45, 0.12, 0.10], closed: true}
  - {start: 11.5, to: [0.45, 0.12, 0.053], closed: true}
  - {start: 14.5}
  - {start: 15.0, to: [0.45, 0.12, 0.12]}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 6.7, code: pickt, block: blue_0}
    - {t: 14.55, code: release, block: blue_0}
    - {t: 15.85, code: place, block: blue_0}
    - {t: 15.85, code: blue2, block: null}
    - {t: 17.0, code: timeout, block: null}
