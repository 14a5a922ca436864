"""The study's data: one crash-safe Arrow append log under the trial logs, per-trial metrics,
replay and its coding page, the labels (ELAN exchange, agreement), and the `metrics`/`replay`
commands (review.py)."""
