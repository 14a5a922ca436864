# knocked_rebuilt_knocked: a kinematic episode (format: tests/test_corpus.py)
description: 'Knocked, put back (place, blue2), knocked again: a second erkno, once the block stood again.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
  - {color: blue, at: [0.5, 0.0, 0.048]}
script:
  - {op: wait, seconds: 1.5}
  - {op: push, k: 1, delta: [0.05, 0, 0], steps: 3}
  - {op: fall, k: 1, to: [0.6, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.0}
  - {op: grasp, k: 1}
  - {op: carry, k: 1, delta: [0, 0, 0.08]}
  - {op: carry, k: 1, delta: [-0.1, 0, 0]}
  - {op: carry, k: 1, delta: [0, 0, -0.047], steps: 10}
  - {op: release}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
  - {op: push, k: 1, delta: [0.05, 0, 0], steps: 3}
  - {op: fall, k: 1, to: [0.6, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 1.05, code: blue2, block: null}
    - {t: 1.55, code: erkno, block: blue_1}
    - {t: 1.55, code: blue1, block: null}
    - {t: 3.25, code: pickt, block: blue_1}
    - {t: 5.2, code: release, block: blue_1}
    - {t: 6.2, code: place, block: blue_1}
    - {t: 6.2, code: blue2, block: null}
    - {t: 7.5, code: erkno, block: blue_1}
    - {t: 7.5, code: blue1, block: null}
