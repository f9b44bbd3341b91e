"""Train the Spatial Attention score model on demonstrations (``sahorizon train scores``).

Rows: every step of every demo, ``x_t = (o_{t-1}, o_t)`` features and the action window at
``t`` (:mod:`sahorizon.attention.labels`). Held out: the file's ``mask/valid`` demos (whole
episodes, so the label noise level is chosen on trajectories the model never saw); the feature
map and the normaliser are fitted on the training demos only. More demonstrations help the
score model more than the policy (issue C's probe), so ``extra_data`` files of the same task
can add training demos; every result should say how many were used (``features.json``).

Run folder: the score model (``config.json``, ``model.safetensors``, ``features.json``) and
``state/`` for ``--resume``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sahorizon.attention.estimator import EstimatorConfig, SpatialAttentionEstimator
from sahorizon.attention.features import FeatureConfig, FeatureMap
from sahorizon.attention.labels import ScoreModel, episode_pairs
from sahorizon.data.hdf5 import DemoFile, Episode


@dataclass(frozen=True)
class ScoreTrainConfig:
    data: str
    out: str
    extra_data: tuple[str, ...] = ()
    window: int = 1
    seed: int = 0
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra_data", tuple(str(p) for p in self.extra_data))
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")


def load_demos(paths: Sequence[str | Path], keys: Sequence[str]) -> tuple[str | None, list[Episode], list[Episode]]:
    """``(task, train episodes, held-out episodes)``; extra files contribute all their demos to training."""
    task, train, valid = None, [], []
    for i, path in enumerate(paths):
        with DemoFile(path, obs_keys=tuple(keys)) as f:
            if task is not None and f.task != task:
                raise ValueError(f"{path}: task {f.task!r} differs from {paths[0]}'s {task!r}")
            task = f.task
            held = set(f.split("valid")) if i == 0 and "valid" in f.mask_names else set()
            if i == 0 and not held:
                raise ValueError(f"{path}: no mask/valid demos to choose the label noise level on")
            for name in f.demo_names:
                (valid if name in held else train).append(f.load(name))
    return task, train, valid


def train_scores(cfg: ScoreTrainConfig, resume: bool = False,
                 progress: Callable[[int, float], None] | None = None) -> ScoreModel:
    out = Path(cfg.out)
    state = out / "state"
    if state.exists() and not resume:
        raise FileExistsError(f"{out} already holds a training state; pass --resume to continue it or choose another --out")
    task, train, valid = load_demos([cfg.data, *cfg.extra_data], cfg.features.keys)
    frames = {k: np.concatenate([ep.obs[k] for ep in train]) for k in cfg.features.keys}
    features = FeatureMap.fit(frames, cfg.features, task=task)
    pairs = [episode_pairs(ep, features, cfg.window) for ep in train + valid]
    x = np.concatenate([p[0] for p in pairs])
    c = np.concatenate([p[1] for p in pairs])
    held = np.concatenate([np.full(len(p[0]), i >= len(train)) for i, p in enumerate(pairs)])
    est_cfg = cfg.estimator
    if not isinstance(est_cfg.obs_min_range, tuple):
        # the physical floors by kind; an explicit per-dimension tuple in the config wins
        est_cfg = EstimatorConfig.from_dict({**est_cfg.to_dict(), "obs_min_range": tuple(features.min_range())})
    out.mkdir(parents=True, exist_ok=True)
    estimator = SpatialAttentionEstimator.fit(x, c, config=est_cfg, seed=cfg.seed, valid=held,
                                              progress=progress, state_dir=state)
    info = {"data": str(cfg.data), "extra_data": list(cfg.extra_data), "task": task,
            "train_demos": len(train), "heldout_demos": len(valid), "seed": cfg.seed}
    model = ScoreModel(estimator, features, cfg.window, info)
    model.save(out)
    return model
