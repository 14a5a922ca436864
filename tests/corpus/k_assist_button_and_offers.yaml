# assist_button_and_offers: a kinematic episode (format: tests/test_corpus.py)
description: 'The assist button pressed and let go, a grasp offered, snapped, then another block offered:
  edges only.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.6, 0.0]}
script:
  - {op: step, n: 2}
  - {op: set_offer, valid: true, kind: grasp, target: 0}
  - {op: step, n: 3}
  - {op: set_offer, valid: true, kind: grasp, target: 0, snapped: true}
  - {op: step, n: 3}
  - {op: set_assist, 'on': true}
  - {op: step, n: 3}
  - {op: set_assist, 'on': false}
  - {op: set_offer, valid: true, kind: grasp, target: 1}
  - {op: step, n: 3}
  - {op: set_offer}
  - {op: step, n: 2}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.15, code: suggestion, block: blue_0}
    - {t: 0.3, code: snap, block: blue_0}
    - {t: 0.45, code: assist_on, block: null}
    - {t: 0.65, code: assist_off, block: null}
    - {t: 0.7, code: suggestion, block: blue_1}
