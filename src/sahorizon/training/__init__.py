"""Training loops: the base policy now; score networks and the SA forecaster in later issues."""
