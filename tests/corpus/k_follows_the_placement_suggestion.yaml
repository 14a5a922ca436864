# follows_the_placement_suggestion: a kinematic episode (format: tests/test_corpus.py)
description: 'Assisted: a placement on a grey block is offered (snapped), the block is set down there:
  picko, release, place; the assistance''s events around it.'
kind: kinematic
dt: 0.05
blocks:
  - {color: grey, at: [0.4, 0.0]}
  - {color: grey, at: [0.6, 0.0]}
script:
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: set_offer, valid: true, kind: place, target: 1, snapped: true, p_WO: [0.6, 0, 0.048]}
  - {op: set_assist, 'on': true}
  - {op: carry, k: 0, delta: [0.2, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.047], steps: 10}
  - {op: set_assist, 'on': false}
  - {op: release}
  - {op: set_offer}
  - {op: move, delta: [0, 0, 0.05]}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.45, code: picko, block: grey_0}
    - {t: 1.15, code: assist_on, block: null}
    - {t: 1.15, code: suggestion, block: grey_1}
    - {t: 1.15, code: snap, block: grey_1}
    - {t: 2.45, code: assist_off, block: null}
    - {t: 2.5, code: release, block: grey_0}
    - {t: 3.5, code: place, block: grey_0}
