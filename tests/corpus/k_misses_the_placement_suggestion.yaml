# misses_the_placement_suggestion: a kinematic episode (format: tests/test_corpus.py)
description: 'A placement on a grey block is on offer; the block is let go 2 cm beside where it would
  go and lands on the table: meant for the offer''s target, erpmi.'
kind: kinematic
dt: 0.05
blocks:
  - {color: grey, at: [0.4, 0.0]}
  - {color: grey, at: [0.6, 0.0]}
script:
  - {op: set_offer, valid: true, kind: place, target: 1, p_WO: [0.6, 0, 0.048]}
  - {op: grasp, k: 0}
  - {op: carry, k: 0, delta: [0, 0, 0.08]}
  - {op: carry, k: 0, delta: [0.148, 0, 0]}
  - {op: carry, k: 0, delta: [0, 0, -0.038], steps: 10}
  - {op: release}
  - {op: set_offer}
  - {op: fall, k: 0, to: [0.548, 0, 0.016], steps: 3}
  - {op: wait, seconds: 1.5}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.05, code: suggestion, block: grey_1}
    - {t: 0.45, code: picko, block: grey_0}
    - {t: 2.4, code: drop, block: grey_0}
    - {t: 3.6, code: erpmi, block: grey_0}
