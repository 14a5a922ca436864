# both_towers_stand: a physical episode (format: tests/test_corpus.py)
description: 'A blue and a pink tower of three, stacked at the start, settle and stand still for 1 s: blue3, tower, pink3, tower, success; the trial ends on success.'
kind: physical
duration: 5.0
blocks:
  - {color: blue, at: [0.45, 0.12]}
  - {color: blue, at: [0.45, 0.12, 0.0486]}
  - {color: blue, at: [0.45, 0.12, 0.081]}
  - {color: pink, at: [0.55, -0.1]}
  - {color: pink, at: [0.55, -0.1, 0.0486]}
  - {color: pink, at: [0.55, -0.1, 0.081]}
waypoints:
  - {start: 0.0}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 1.0, code: blue3, block: null}
    - {t: 1.0, code: tower, block: null}
    - {t: 1.0, code: pink3, block: null}
    - {t: 1.0, code: tower, block: null}
    - {t: 1.0, code: success, block: null}
