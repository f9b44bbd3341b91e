"""Shared fixtures: one real robosuite env per task per session (creation costs seconds)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def make_env():
    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv

    cache: dict[str, RobosuiteEnv] = {}

    def get(task: str) -> RobosuiteEnv:
        if task not in cache:
            cache[task] = RobosuiteEnv(EnvConfig(task))
        return cache[task]

    yield get
    for env in cache.values():
        env.close()
