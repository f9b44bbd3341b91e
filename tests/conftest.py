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


@pytest.fixture(scope="session")
def lift_demos(tmp_path_factory):
    """Three real scripted Lift demonstrations (seeds 0-2) in robomimic's layout."""
    from sahorizon.experts.collect import CollectConfig, collect

    path = tmp_path_factory.mktemp("demos") / "lift.hdf5"
    collect(CollectConfig("lift", 3, path, seed=0, valid_fraction=0.34))
    return path
