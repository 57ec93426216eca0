"""Training algorithms (need the `train` extra: torch). One readable file per algorithm."""
