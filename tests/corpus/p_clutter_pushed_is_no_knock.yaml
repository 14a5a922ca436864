# clutter_pushed_is_no_knock: a physical episode (format: tests/test_corpus.py)
description: 'The same sweep through a grey cube resting on a grey cube: clutter pushed apart is no knock; nothing is labelled.'
kind: physical
duration: 10.0
blocks:
  - {color: grey, at: [0.45, 0.12]}
  - {color: grey, at: [0.45, 0.12, 0.0482]}
  - {color: blue, at: [0.6, -0.1]}
waypoints:
  - {start: 0.0, to: [0.45, 0.02, 0.06]}
  - {start: 4.0, to: [0.45, 0.30, 0.06]}
expected:
  time_tolerance: 0.3  # s
  events:
    - {t: 10.0, code: timeout, block: null}
