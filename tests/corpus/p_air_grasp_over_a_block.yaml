# air_grasp_over_a_block: a physical episode (format: tests/test_corpus.py)
description: 'The fingers close 3 cm over a blue cube''s top, the cube within the pad region below the pads: they shut on nothing, an air grasp (not a pick attempt on the cube).'
kind: physical
duration: 8.0
blocks:
  - {color: blue, at: [0.45, 0.0]}
  - {color: blue, at: [0.45, 0.12]}
waypoints:
  - {start: 0.0, to: [0.45, 0.0, 0.10]}
  - {start: 2.5, to: [0.45, 0.0, 0.062]}
  - {start: 5.5, closed: true}
  - {start: 7.0}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 5.9, code: erair, block: null}
    - {t: 8.0, code: timeout, block: null}
