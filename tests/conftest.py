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
def lift_delta_demos(tmp_path_factory):
    """Two real scripted Lift demonstrations (seeds 0-1) recorded under robosuite's delta OSC, in
    robomimic's layout: the convention of its published files."""
    from sahorizon.experts.collect import CollectConfig, collect

    path = tmp_path_factory.mktemp("delta") / "lift_delta.hdf5"
    collect(CollectConfig("lift", 2, path, seed=0, valid_fraction=0.5, actions="delta"))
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


# ---------------------------------------------------------------------------- image copies (issue J)

IMAGE_SIZE = 48  # the default crop (size - 8) leaves the encoder's trunk a 2 x 2 map
IMAGE_KEYS = ("agentview_image", "robot0_eye_in_hand_image")


@pytest.fixture(scope="session")
def short_source(lift_demos, tmp_path_factory):
    """Two real Lift demos cut to 5 and 3 steps, named demo_0 and demo_2 (a gap), with a split."""
    from sahorizon.data.hdf5 import DemoFile, DemoWriter, Episode
    from sahorizon.tasks import LOW_DIM_KEYS

    path = tmp_path_factory.mktemp("images") / "short.hdf5"
    with DemoFile(lift_demos, obs_keys=LOW_DIM_KEYS) as f:
        cut = {name: (f.load(name), steps) for name, steps in zip(f.demo_names[:2], (5, 3))}
        env_args = f.env_args
    with DemoWriter(path, env_args, valid_fraction=0.5) as w:
        for (ep, steps), name in zip(cut.values(), ("demo_0", "demo_2")):
            w.append(Episode({k: v[:steps] for k, v in ep.obs.items()}, ep.actions[:steps], ep.states[:steps],
                             ep.rewards[:steps], ep.dones[:steps], attrs=ep.attrs), name=name)
    return path


@pytest.fixture(scope="session")
def rendered(short_source, tmp_path_factory):
    """``short_source`` with both cameras' frames (IMAGE_SIZE pixels), rendered from its states."""
    from sahorizon.envs.render import render_demos

    out = tmp_path_factory.mktemp("images") / "short_image.hdf5"
    summary = render_demos(short_source, out, image_size=IMAGE_SIZE)
    assert (summary.demos, summary.rendered, summary.frames) == (2, 2, 2 * 8)
    return out
