"""The Panda, once: its model files and names (panda.py) and the hand's dimensions (geometry.py)."""
