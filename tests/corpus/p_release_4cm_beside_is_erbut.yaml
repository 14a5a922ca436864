# release_4cm_beside_is_erbut: a physical episode (format: tests/test_corpus.py)
description: 'A blue cube carried to 4 cm beside another (face to face), its bottom 1 cm above that one''s top, and let go: beyond one block width plus the margin it was meant for no tower, and 4.2 cm over the table it is a drop flagged erbut; it rests on the table, unresolved.'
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
  - {start: 9.0, to: [0.45, 0.048, 0.10], closed: true}
  - {start: 11.0, to: [0.45, 0.048, 0.060], closed: true}
  - {start: 13.5}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 6.7, code: pickt, block: blue_0}
    - {t: 13.55, code: drop, block: blue_0}
    - {t: 13.55, code: erbut, block: blue_0}
    - {t: 14.8, code: unresolved, block: blue_0, reason: dropped with no target}
    - {t: 17.0, code: timeout, block: null}
