"""CLI verbs: each module defines `register(app)` and holds argument parsing only."""
