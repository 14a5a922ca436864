"""The study's data: crash-safe Arrow trial logs, per-trial metrics, and replay."""
