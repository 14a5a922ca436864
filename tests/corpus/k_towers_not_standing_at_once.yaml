# towers_not_standing_at_once: a kinematic episode (format: tests/test_corpus.py)
description: 'The blue tower stood, lost its top, then the pink one was finished (pink2 then pink3): each
  was complete at some time, never both at once: no success.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.0, 0.048]}
  - {color: blue, at: [0.45, 0.0, 0.08]}
  - {color: pink, at: [0.6, 0.0]}
  - {color: pink, at: [0.6, 0.0, 0.048]}
  - {color: pink, at: [0.7, 0.0]}
script:
  - {op: wait, seconds: 1.5}
  - {op: fall, k: 2, to: [0.45, 0.1, 0.016], steps: 5}
  - {op: wait, seconds: 1.5}
  - {op: fall, k: 5, to: [0.6, 0, 0.08], steps: 5}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: blue3, block: null}
    - {t: 1.05, code: tower, block: null}
    - {t: 1.05, code: pink2, block: null}
    - {t: 1.55, code: erkno, block: blue_2}
    - {t: 1.55, code: blue2, block: null}
    - {t: 4.55, code: pink3, block: null}
    - {t: 4.55, code: tower, block: null}
