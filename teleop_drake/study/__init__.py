"""User-study support: per-trial logs (Arrow IPC stream) and per-trial metrics computed from their events."""
