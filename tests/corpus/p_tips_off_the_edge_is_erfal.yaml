# tips_off_the_edge_is_erfal: a physical episode (format: tests/test_corpus.py)
description: 'A blue cube let go 5 mm above another, overlapping its top by 1 cm only (its centre 6 mm beyond the edge): it lands on the edge and tips off onto the table, erfal.'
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
  - {start: 9.0, to: [0.45, 0.098, 0.10], closed: true}
  - {start: 11.0, to: [0.45, 0.098, 0.055], closed: true}
  - {start: 13.5}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 6.7, code: pickt, block: blue_0}
    - {t: 13.55, code: drop, block: blue_0}
    - {t: 15.0, code: erfal, block: blue_0}
    - {t: 17.0, code: timeout, block: null}
