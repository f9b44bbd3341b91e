"""Simulated tasks. Import :mod:`sahorizon.envs.robosuite_env` for the robosuite adapter; the task
table itself is :mod:`sahorizon.tasks` (below data and attention, which must not import envs)."""
