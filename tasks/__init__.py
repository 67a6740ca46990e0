"""Tasks of the paper: task nodes (goals, run summaries), target generation and task metrics."""
