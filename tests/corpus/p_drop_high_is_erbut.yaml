# drop_high_is_erbut: a physical episode (format: tests/test_corpus.py)
description: 'A blue cube lifted 8 cm and let go over empty table, far from the other blue cube: a drop flagged erbut; it lands and rests off any tower, so its outcome is unresolved (dropped with no target).'
kind: physical
duration: 15.0
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.12]}
waypoints:
  - {start: 0.0, to: [0.45, 0.0, 0.10]}
  - {start: 2.5, to: [0.45, 0.0, 0.018]}
  - {start: 5.5, closed: true}
  - {start: 6.5, to: [0.45, -0.1, 0.10], closed: true}
  - {start: 10.0}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 6.7, code: pickt, block: blue_0}
    - {t: 10.05, code: drop, block: blue_0}
    - {t: 10.05, code: erbut, block: blue_0}
    - {t: 11.35, code: unresolved, block: blue_0, reason: dropped with no target}
    - {t: 15.0, code: timeout, block: null}
