"""Train the Spatial Attention score model on demonstrations (``sahorizon train scores``).

Rows: every step of every demo, ``x_t = (o_{t-1}, o_t)`` features and the action window at
``t`` (:mod:`sahorizon.attention.labels`). Held out: the file's ``mask/valid`` demos (whole
episodes, so the label noise level is chosen on trajectories the model never saw); the feature
map and the normaliser are fitted on the training demos only. More demonstrations help the
score model more than the policy (issue C's probe), so ``extra_data`` files of the same task
can add training demos; every result should say how many were used (``features.json``).

Run folder: the score model (``config.json``, ``model.safetensors``, ``features.json``) and
``state/`` for ``--resume``.

**Cross-fitting** (``folds=K > 1``): the main file's demos are split into K folds (demo index
mod K); the model in ``fold_<k>/`` trains on every other fold (plus ``extra_data``) and labels
fold k, so every demo's label comes from a model that never saw it. A single model labels its
own training demos with in-sample scores and the held-out ones out-of-sample, and the two
differ (Lift: held-out labels +1.6 sd), which the forecaster then cannot learn from the
training demos alone. All folds share one feature map and one normaliser (fitted on every demo:
scales only) and read SA at one σ (chosen on fold 0's held-out demos), so labels from different
folds are in the same units. ``crossfit.json`` maps each demo to its fold.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import json
from dataclasses import replace

import numpy as np

from sahorizon.attention.estimator import EstimatorConfig, SpatialAttentionEstimator
from sahorizon.attention.features import FeatureConfig, FeatureMap
from sahorizon.attention.labels import CROSSFIT_FILE, CrossFitScores, ScoreModel, episode_pairs
from sahorizon.data.hdf5 import DemoFile, Episode
from sahorizon.data.normalizer import MinMaxNormalizer


@dataclass(frozen=True)
class ScoreTrainConfig:
    data: str
    out: str
    extra_data: tuple[str, ...] = ()
    window: int = 1
    seed: int = 0
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    folds: int = 1  # > 1: cross-fitted models, one per fold

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra_data", tuple(str(p) for p in self.extra_data))
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")
        if self.folds < 1:
            raise ValueError(f"folds must be >= 1, got {self.folds}")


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


def _with_floors(cfg: EstimatorConfig, features: FeatureMap) -> EstimatorConfig:
    """The physical floors by kind; an explicit per-dimension tuple in the config wins."""
    if isinstance(cfg.obs_min_range, tuple):
        return cfg
    return EstimatorConfig.from_dict({**cfg.to_dict(), "obs_min_range": tuple(features.min_range())})


def train_scores(cfg: ScoreTrainConfig, resume: bool = False,
                 progress: Callable[[int, float], None] | None = None) -> ScoreModel | CrossFitScores:
    """Train one score model, or ``cfg.folds`` cross-fitted ones (then ``progress`` counts all folds' steps)."""
    if cfg.folds > 1:
        return _train_crossfit(cfg, resume, progress)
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
    est_cfg = _with_floors(cfg.estimator, features)
    out.mkdir(parents=True, exist_ok=True)
    estimator = SpatialAttentionEstimator.fit(x, c, config=est_cfg, seed=cfg.seed, valid=held,
                                              progress=progress, state_dir=state)
    info = {"data": str(cfg.data), "extra_data": list(cfg.extra_data), "task": task,
            "train_demos": len(train), "heldout_demos": len(valid), "seed": cfg.seed}
    model = ScoreModel(estimator, features, cfg.window, info)
    model.save(out)
    return model


def _train_crossfit(cfg: ScoreTrainConfig, resume: bool,
                    progress: Callable[[int, float], None] | None) -> CrossFitScores:
    out = Path(cfg.out)
    if (out / CROSSFIT_FILE).exists() and not resume:
        raise FileExistsError(f"{out} already holds cross-fitted score models; pass --resume or choose another --out")
    if any((out / f"fold_{k}" / "state").exists() for k in range(cfg.folds)) and not resume:
        raise FileExistsError(f"{out} already holds a training state; pass --resume to continue it or choose another --out")
    keys = cfg.features.keys
    with DemoFile(cfg.data, obs_keys=tuple(keys)) as f:
        task, names = f.task, list(f.demo_names)
        main = [f.load(n) for n in names]
    if len(main) < cfg.folds:
        raise ValueError(f"{cfg.data}: {len(main)} demos cannot be split into {cfg.folds} folds")
    _, extra, _ = load_demos(cfg.extra_data, keys) if cfg.extra_data else (task, [], [])
    everything = main + extra
    frames = {k: np.concatenate([ep.obs[k] for ep in everything]) for k in keys}
    features = FeatureMap.fit(frames, cfg.features, task=task)
    pairs = [episode_pairs(ep, features, cfg.window) for ep in everything]
    est_cfg = _with_floors(cfg.estimator, features)
    normalizer = MinMaxNormalizer.fit(
        {"obs": np.concatenate([p[0] for p in pairs]), "action": np.concatenate([p[1] for p in pairs])},
        min_range={"obs": np.asarray(est_cfg.obs_min_range), "action": np.asarray(est_cfg.action_min_range)})
    fold_of = {name: i % cfg.folds for i, name in enumerate(names)}
    x = np.concatenate([p[0] for p in pairs])
    c = np.concatenate([p[1] for p in pairs])
    owner = np.concatenate([np.full(len(p[0]), fold_of[names[i]] if i < len(main) else -1) for i, p in enumerate(pairs)])
    models, sigma = [], None
    for k in range(cfg.folds):
        fold_dir = out / f"fold_{k}"
        fold_cfg = est_cfg if sigma is None else replace(est_cfg, label_sigma=sigma)
        if (fold_dir / "model.safetensors").exists() and (fold_dir / "features.json").exists():
            model = ScoreModel.load(fold_dir)  # finished before an interruption
        else:
            fold_dir.mkdir(parents=True, exist_ok=True)
            offset = k * fold_cfg.steps
            step_progress = None if progress is None else (lambda step, loss, o=offset: progress(o + step, loss))
            estimator = SpatialAttentionEstimator.fit(x, c, config=fold_cfg, seed=cfg.seed + k, valid=owner == k,
                                                      progress=step_progress, state_dir=fold_dir / "state",
                                                      normalizer=normalizer)
            info = {"data": str(cfg.data), "extra_data": list(cfg.extra_data), "task": task, "fold": k,
                    "folds": cfg.folds, "train_demos": len(everything) - int(sum(v == k for v in fold_of.values())),
                    "heldout_demos": int(sum(v == k for v in fold_of.values())), "seed": cfg.seed + k}
            model = ScoreModel(estimator, features, cfg.window, info)
            model.save(fold_dir)
        sigma = model.estimator.label_sigma if sigma is None else sigma
        models.append(model)
    meta = {"folds": cfg.folds, "label_sigma": sigma, "fold_of": fold_of, "data": str(cfg.data),
            "extra_data": list(cfg.extra_data), "task": task, "demos": len(main), "extra_demos": len(extra)}
    (out / CROSSFIT_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    return CrossFitScores(models, fold_of, meta)
