"""Grasp and placement assistance: pure algorithms (no Drake systems) and the Assistance system."""
