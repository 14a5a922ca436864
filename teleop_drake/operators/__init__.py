"""Operator sources. Each is a LeafSystem with the same port contract (see `base.py`); the model of
a person that the synthetic operator runs (`person.py`) imports without Drake."""
