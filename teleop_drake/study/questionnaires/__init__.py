"""The paper's questionnaires: the items, crash-safe answers, and the local page that asks them."""
