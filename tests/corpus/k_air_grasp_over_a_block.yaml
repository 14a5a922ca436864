# air_grasp_over_a_block: a kinematic episode (format: tests/test_corpus.py)
description: 'The fingers close 4.5 cm above a block (its centre within the pad region, below the pads)
  and shut: an air grasp, not a pick or a slip.'
kind: kinematic
dt: 0.05
blocks:
  - {color: blue, at: [0.5, 0.0]}
script:
  - {op: hover_over, k: 0}
  - {op: move, delta: [0, 0, 0.04], steps: 2}
  - {op: close_on_air}
  - {op: wait, seconds: 1.0}
expected:
  time_tolerance: 0.1  # s
  events:
    - {t: 0.5, code: erair, block: null}
