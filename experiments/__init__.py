"""Experiments of the paper: evaluation harnesses, trial runners and their metrics (Table II)."""
