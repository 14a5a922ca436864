"""Operator sources. Each is a LeafSystem with the same port contract (see `base.py`)."""

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import OperatorSource, sanitize_twist

__all__ = ["NUM_BUTTONS", "Button", "OperatorSource", "sanitize_twist"]
