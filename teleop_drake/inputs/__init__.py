"""Operator sources. Each is a LeafSystem with the same port contract (see `base.py`)."""

from teleop_drake.inputs.base import NUM_BUTTONS, Button, OperatorSource, sanitize_twist

__all__ = ["NUM_BUTTONS", "Button", "OperatorSource", "sanitize_twist"]
