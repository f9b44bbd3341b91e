"""Train the Spatial Attention score model on demonstrations (``sahorizon train scores``).

:func:`fit_estimator` trains one score model on ``(obs, action)`` pairs with the one training
loop (:mod:`sahorizon.training.loop`) and returns a
:class:`~sahorizon.attention.estimator.SpatialAttentionEstimator`; :func:`train_scores` builds
the pairs from demonstration files and writes the run folder.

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

import json
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from sahorizon.attention.estimator import (
    EstimatorConfig,
    FitReport,
    SpatialAttentionEstimator,
    check_pairs,
    torch_threads,
)
from sahorizon.attention.features import FeatureConfig, FeatureMap
from sahorizon.attention.labels import CROSSFIT_FILE, CrossFitScores, ScoreModel, episode_pairs
from sahorizon.attention.score import ScoreNet, ScoreNetConfig
from sahorizon.data.actions import require_absolute
from sahorizon.data.hdf5 import DemoFile, Episode
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.outputs import CROSSFIT, SCORES, TRAINING, guard_output, kind_of
from sahorizon.progress import Progress
from sahorizon.training.distributed import barrier, is_main, local_batch
from sahorizon.training.loop import LoopConfig, TrainLoop
from sahorizon.training.state import recover_train_state


def fit_estimator(
    obs: np.ndarray,
    actions: np.ndarray,
    config: EstimatorConfig | None = None,
    seed: int = 0,
    valid: np.ndarray | None = None,
    progress: Progress | None = None,
    state_dir: str | Path | None = None,
    save_every: int = 500,
    normalizer: MinMaxNormalizer | None = None,
    progress_span: tuple[int, int] | None = None,
) -> SpatialAttentionEstimator:
    """Train a score model on pairs ``obs`` ``(N, D_o)``, ``actions`` ``(N, D_a)`` (raw units).

    ``valid`` ``(N,)`` bool marks the held-out rows used to choose ``label_sigma`` (pass the
    rows of held-out *episodes*; by default a random ``valid_fraction`` of rows). The final
    estimator keeps the EMA weights (the loop's ``ema="score"``, the score model's own average,
    and ``schedule="warmup-cosine"``: the numbers of the former ``SpatialAttentionEstimator.fit``).
    ``progress`` gets a ``train`` event after step 1, every 50 steps and after the last;
    ``progress_span`` ``(offset, total)`` places this fit's steps in a longer run (cross-fitted folds).
    With ``state_dir``, the training state is saved there every ``save_every`` steps (and on
    Ctrl-C) and a later call with the same arguments resumes from it exactly. ``normalizer``
    (fitted elsewhere, with ``obs`` and ``action`` parts) replaces the one fitted on the
    training rows, so that several fits share one normalised space (cross-fitting).
    """
    config = config or EstimatorConfig()
    obs, actions = check_pairs(obs, actions)
    n = len(obs)
    rng = np.random.default_rng(seed)
    if valid is None:
        valid = np.zeros(n, dtype=bool)
        valid[rng.permutation(n)[: max(1, int(round(config.valid_fraction * n)))]] = True
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != (n,) or valid.all() or not valid.any():
        raise ValueError(f"valid must be a (N={n},) bool mask with both training and held-out rows")

    if normalizer is None:
        normalizer = MinMaxNormalizer.fit(
            {"obs": obs[~valid], "action": actions[~valid]},
            min_range={"obs": np.asarray(config.obs_min_range), "action": np.asarray(config.action_min_range)},
        )
    elif normalizer.dims != {"obs": obs.shape[1], "action": actions.shape[1]}:
        raise ValueError(f"normalizer widths {normalizer.dims} do not fit obs {obs.shape[1]} / actions {actions.shape[1]}")
    train = torch.from_numpy(~valid)
    x_train = normalizer.normalize("obs", torch.from_numpy(obs).float())[train]  # (N_train, D_o)
    c_train = normalizer.normalize("action", torch.from_numpy(actions).float())[train]  # (N_train, D_a)

    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    net_cfg = ScoreNetConfig(obs_dim=obs.shape[1], cond_dim=actions.shape[1], hidden=config.hidden,
                             depth=config.depth, sigma_min=config.sigma_min, sigma_max=config.sigma_max,
                             sigma_data=float(x_train.std().clamp(min=0.05)))
    net = ScoreNet(net_cfg)

    batch = local_batch(config.batch_size)  # this process's share (all of it without torchrun)

    def loss(step: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(0, len(x_train), (batch,), generator=generator)
        sigma = net.sample_sigma(batch, generator)
        noise = torch.randn(batch, net_cfg.obs_dim, generator=generator)
        use_cond = torch.rand(batch, generator=generator) >= config.null_prob
        loss = net.dsm_loss(x_train[idx], sigma, noise, c_train[idx], use_cond)
        if config.jacobian_penalty > 0:
            k = min(config.jacobian_rows, batch)
            noisy = x_train[idx[:k]] + sigma[:k, None] * noise[:k]
            loss = loss + config.jacobian_penalty * net.jacobian_penalty(noisy, sigma[:k], c_train[idx[:k]],
                                                                         use_cond[:k], generator)
        return loss

    loop_cfg = LoopConfig(steps=config.steps, lr=config.lr, weight_decay=config.weight_decay,
                          warmup_steps=config.warmup_steps, schedule="warmup-cosine", ema="score",
                          ema_decay=config.ema_decay, save_every=save_every)
    loop = TrainLoop(loop_cfg, net, loss, gen, state_dir=state_dir)
    identity = {"config": config.to_dict(), "seed": seed, "rows": n}
    if state_dir is not None and is_main():
        recover_train_state(Path(state_dir))  # a kill's half-done swap, finished by rank 0 alone
    barrier()
    if state_dir is not None and recover_train_state(Path(state_dir)):  # only a check now
        info = loop.resume()
        if any(info.get(k) != v for k, v in identity.items()):
            raise ValueError(f"{state_dir}: saved training state is of another fit (config, seed or data differ)")

    with torch_threads(config.threads):
        offset, total = progress_span or (0, None)
        loop.run(progress, state_info=lambda: identity, every=50, offset=offset, total=total)
    report = FitReport(train_rows=int((~valid).sum()), valid_rows=int(valid.sum()), final_loss=loop.last_loss)
    return SpatialAttentionEstimator.from_training(loop.averaged, normalizer, config, report,
                                                   obs[valid], actions[valid], seed)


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
    filter_key: str | None = None  # only the demos of DATA's mask/<filter_key> (held out: DemoFile.select's valid)

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra_data", tuple(str(p) for p in self.extra_data))
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")
        if self.folds < 1:
            raise ValueError(f"folds must be >= 1, got {self.folds}")


def load_demos(paths: Sequence[str | Path], keys: Sequence[str],
               filter_key: str | None = None) -> tuple[str | None, list[Episode], list[Episode]]:
    """``(task, train episodes, held-out episodes)``; extra files contribute all their demos to training.
    With ``filter_key`` the first file contributes only its ``mask/<filter_key>`` demos, holding out
    ``select("valid", filter_key)``."""
    task, train, valid = None, [], []
    for i, path in enumerate(paths):
        require_absolute(path)
        with DemoFile(path, obs_keys=tuple(keys)) as f:
            if task is not None and f.task != task:
                raise ValueError(f"{path}: task {f.task!r} differs from {paths[0]}'s {task!r}")
            task = f.task
            names = f.filtered(filter_key) if i == 0 else f.demo_names
            held = set(f.select("valid", filter_key)) if i == 0 and "valid" in f.mask_names else set()
            if i == 0 and not held:
                which = "" if filter_key is None else f" within filter key {filter_key!r}"
                raise ValueError(f"{path}: no mask/valid demos{which} to choose the label noise level on")
            for name in names:
                (valid if name in held else train).append(f.load(name))
    return task, train, valid


def _with_floors(cfg: EstimatorConfig, features: FeatureMap) -> EstimatorConfig:
    """The physical floors by kind; an explicit per-dimension tuple in the config wins."""
    if isinstance(cfg.obs_min_range, tuple):
        return cfg
    return EstimatorConfig.from_dict({**cfg.to_dict(), "obs_min_range": tuple(features.min_range())})


def train_scores(cfg: ScoreTrainConfig, resume: bool = False, progress: Progress | None = None,
                 overwrite: bool = False) -> ScoreModel | CrossFitScores:
    """Train one score model, or ``cfg.folds`` cross-fitted ones (then ``progress`` counts all folds' steps).

    ``overwrite`` replaces a folder that holds something other than score models (refused otherwise).
    """
    out = Path(cfg.out)
    if is_main():  # under torchrun, rank 0 checks (and may tidy) the folder while the others wait
        recover_train_state(out / "state")
        if resume and kind_of(out) not in (TRAINING, SCORES, CROSSFIT):
            raise FileNotFoundError(f"{out}: nothing to resume (no score-model training state); drop --resume to start")
        guard_output(out, CROSSFIT if cfg.folds > 1 else SCORES, overwrite=overwrite, also=(TRAINING,),
                     inputs=(cfg.data, *cfg.extra_data))
    barrier()
    if cfg.folds > 1:
        return _train_crossfit(cfg, resume, progress)
    state = out / "state"
    if state.exists() and not resume:
        raise FileExistsError(f"{out} already holds a training state; pass --resume to continue it or choose another --out")
    task, train, valid = load_demos([cfg.data, *cfg.extra_data], cfg.features.keys, cfg.filter_key)
    frames = {k: np.concatenate([ep.obs[k] for ep in train]) for k in cfg.features.keys}
    features = FeatureMap.fit(frames, cfg.features, task=task)
    pairs = [episode_pairs(ep, features, cfg.window) for ep in train + valid]
    x = np.concatenate([p[0] for p in pairs])
    c = np.concatenate([p[1] for p in pairs])
    held = np.concatenate([np.full(len(p[0]), i >= len(train)) for i, p in enumerate(pairs)])
    est_cfg = _with_floors(cfg.estimator, features)
    out.mkdir(parents=True, exist_ok=True)
    estimator = fit_estimator(x, c, config=est_cfg, seed=cfg.seed, valid=held, progress=progress, state_dir=state)
    info = {"data": str(cfg.data), "extra_data": list(cfg.extra_data), "task": task,
            "train_demos": len(train), "heldout_demos": len(valid), "seed": cfg.seed}
    model = ScoreModel(estimator, features, cfg.window, info)
    if is_main():
        model.save(out)
    barrier()
    return model


def _train_crossfit(cfg: ScoreTrainConfig, resume: bool,
                    progress: Progress | None) -> CrossFitScores:
    out = Path(cfg.out)
    if (out / CROSSFIT_FILE).exists() and not resume:
        raise FileExistsError(f"{out} already holds cross-fitted score models; pass --resume or choose another --out")
    if any((out / f"fold_{k}" / "state").exists() for k in range(cfg.folds)) and not resume:
        raise FileExistsError(f"{out} already holds a training state; pass --resume to continue it or choose another --out")
    keys = cfg.features.keys
    require_absolute(cfg.data)
    with DemoFile(cfg.data, obs_keys=tuple(keys)) as f:
        task, names = f.task, f.filtered(cfg.filter_key)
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
            estimator = fit_estimator(x, c, config=fold_cfg, seed=cfg.seed + k, valid=owner == k, progress=progress,
                                      state_dir=fold_dir / "state", normalizer=normalizer,
                                      progress_span=(offset, cfg.folds * fold_cfg.steps))
            info = {"data": str(cfg.data), "extra_data": list(cfg.extra_data), "task": task, "fold": k,
                    "folds": cfg.folds, "train_demos": len(everything) - int(sum(v == k for v in fold_of.values())),
                    "heldout_demos": int(sum(v == k for v in fold_of.values())), "seed": cfg.seed + k}
            model = ScoreModel(estimator, features, cfg.window, info)
            if is_main():
                model.save(fold_dir)
            barrier()  # every process sees this fold as done from here on
        sigma = model.estimator.label_sigma if sigma is None else sigma
        models.append(model)
    meta = {"folds": cfg.folds, "label_sigma": sigma, "fold_of": fold_of, "data": str(cfg.data),
            "extra_data": list(cfg.extra_data), "task": task, "demos": len(main), "extra_demos": len(extra)}
    if is_main():
        (out / CROSSFIT_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    barrier()
    return CrossFitScores(models, fold_of, meta)
