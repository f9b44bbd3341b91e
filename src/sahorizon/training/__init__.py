"""Training: one loop (``loop.py``) for the base policy, the score model and the SA forecaster."""
