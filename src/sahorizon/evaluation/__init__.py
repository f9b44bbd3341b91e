"""Closed-loop evaluation: rollouts of policy + horizon rule in simulation, and their summaries."""
