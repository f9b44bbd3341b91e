"""A tiny real forecaster for the rule tests."""

from __future__ import annotations

import numpy as np
import torch

from sahorizon.data.normalizer import MinMaxNormalizer

DIMS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}
T_H = 8


def make_forecaster(path):
    """A real (untrained) SA forecaster over the four low-dim keys, T_H = 8, saved to ``path``."""
    from sahorizon.attention.features import FeatureMap
    from sahorizon.attention.forecaster import Forecaster, ForecasterConfig

    rng = np.random.default_rng(1)
    frames = {k: rng.normal(size=(40, d)) for k, d in DIMS.items()}
    features = FeatureMap.fit(frames, task="lift")
    norm = MinMaxNormalizer.fit({"obs": rng.normal(size=(40, features.dim)), "action": rng.normal(size=(40, 10))})
    torch.manual_seed(0)
    cfg = ForecasterConfig(obs_dim=features.dim, pred_horizon=T_H, d_model=16, n_layers=1, n_heads=2)
    model = Forecaster(cfg, features, norm, torch.tensor([0.0, 1.0, 1e-3])).eval()
    model.save(path)
    return path
