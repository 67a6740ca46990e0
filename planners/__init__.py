"""Planners: CQDC contact model, Box-DDP, the CIMPC problem and costs, warm start, planner node."""
