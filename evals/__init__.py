"""Evaluations of the paper (``inhand eval <experiment>``): trial runners, tables and plots."""
