# pick_grey_and_set_down: a physical episode (format: tests/test_corpus.py)
description: 'A grey cube (clutter) picked and set down on the table 10 cm away: picko, release, place on the table.'
kind: physical
duration: 14.0
blocks:
  - {color: grey, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.15]}
waypoints:
  - {start: 0.0, to: [0.45, 0.0, 0.10]}
  - {start: 2.5, to: [0.45, 0.0, 0.018]}
  - {start: 5.5, closed: true}
  - {start: 6.5, to: [0.45, -0.1, 0.06], closed: true}
  - {start: 9.0, to: [0.45, -0.1, 0.021], closed: true}
  - {start: 11.5}
  - {start: 12.0, to: [0.45, -0.1, 0.10]}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 6.8, code: picko, block: grey_0}
    - {t: 11.55, code: release, block: grey_0}
    - {t: 12.7, code: place, block: grey_0}
    - {t: 14.0, code: timeout, block: null}
