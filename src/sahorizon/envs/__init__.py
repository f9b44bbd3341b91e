"""Simulated tasks. Import :mod:`sahorizon.envs.robosuite_env` for the robosuite adapter."""

from sahorizon.envs.tasks import LOW_DIM_KEYS, TASKS, TaskSpec, get_task

__all__ = ["LOW_DIM_KEYS", "TASKS", "TaskSpec", "get_task"]
