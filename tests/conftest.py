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


@pytest.fixture(scope="session")
def tiny_sa_run(lift_demos, tmp_path_factory):
    """A real (barely trained) Lift policy with T_H 8 and a real untrained forecaster for it:
    ``(checkpoint dir, forecaster dir)``. Small enough for closed-loop tests of the benchmark."""
    import numpy as np
    import torch

    from sahorizon.attention.features import FeatureMap
    from sahorizon.attention.forecaster import Forecaster, ForecasterConfig
    from sahorizon.data.hdf5 import DemoFile
    from sahorizon.data.normalizer import MinMaxNormalizer
    from sahorizon.training.policy import TrainConfig, train_policy

    root = tmp_path_factory.mktemp("tiny_sa")
    train_policy(TrainConfig(str(lift_demos), str(root / "policy"), steps=3, batch_size=8, warmup_steps=1,
                             pred_horizon=8, down_dims=(16, 32), threads=1))
    with DemoFile(lift_demos) as f:
        episodes = [f.load(n) for n in f.demo_names]
    features = FeatureMap.fit({k: np.concatenate([ep.obs[k] for ep in episodes]) for k in episodes[0].obs}, task="lift")
    x = np.concatenate([features.episode(ep.obs) for ep in episodes])
    rng = np.random.default_rng(0)
    norm = MinMaxNormalizer.fit({"obs": x, "action": rng.normal(size=(50, 10))})
    torch.manual_seed(0)
    cfg = ForecasterConfig(obs_dim=features.dim, pred_horizon=8, d_model=16, n_layers=1, n_heads=2)
    Forecaster(cfg, features, norm, torch.tensor([0.0, 1.0, 1e-3])).eval().save(root / "forecaster")
    return root / "policy" / "best", root / "forecaster"
