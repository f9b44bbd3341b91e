"""Train the Spatial Attention forecaster on labelled demonstrations (``sahorizon train forecaster``).

Samples: every step ``t`` of every demo, with ``x_t``, the *dataset* chunk
``A_t = [a_t .. a_{t+T_H-1}]`` and the labels ``[Att_t .. Att_{t+T_H-1}]`` (both padded with the
last frame at the episode's end, timeline.py). Validation: the data file's ``mask/valid`` demos;
the figure reported is the Spearman correlation between forecast and label over every
(window, offset) of the held-out demos. The checkpoint with the lowest held-out loss is kept.

Run folder: the forecaster (``config.json``, ``model.safetensors``), ``log.jsonl`` and
``state/`` for ``--resume``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.stats import spearmanr

from sahorizon.attention.features import FeatureConfig, FeatureMap
from sahorizon.attention.forecaster import Forecaster, ForecasterConfig
from sahorizon.attention.labels import default_label_path, expert_label_path, read_labels
from sahorizon.data.hdf5 import DemoFile, Episode
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.data.rotation import actions_to_rot6d
from sahorizon.outputs import FORECASTER
from sahorizon.progress import Progress
from sahorizon.tasks import get_task
from sahorizon.timeline import chunk_index_matrix
from sahorizon.training.distributed import barrier, local_batch
from sahorizon.training.loop import LoopConfig, TrainLoop
from sahorizon.training.state import STATE_JSON, open_model_state


@dataclass(frozen=True)
class ForecasterTrainConfig:
    data: str
    out: str
    labels: str | None = None  # None: the sidecar beside the data; "expert": its ground-truth sibling
    pred_horizon: int | None = None  # None: the task preset's (the policy's T_H)
    seed: int = 0
    steps: int = 3000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    d_model: int = 64
    n_layers: int = 2
    n_heads: int = 4
    eval_every: int = 250
    threads: int = 2
    obs_keys: tuple[str, ...] = ()  # the features' observation keys (empty: FeatureConfig's low-dim state keys)

    def __post_init__(self) -> None:
        object.__setattr__(self, "obs_keys", tuple(self.obs_keys))
        for name in ("steps", "batch_size", "d_model", "n_layers", "n_heads", "eval_every", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.pred_horizon is not None and self.pred_horizon < 1:
            raise ValueError(f"pred_horizon must be >= 1, got {self.pred_horizon}")

    def to_dict(self) -> dict[str, Any]:
        d = json.loads(json.dumps(asdict(self)))
        if not self.obs_keys:  # as saved before the option existed, so those runs still resume
            d.pop("obs_keys")
        return d


@dataclass
class Windows:
    x: np.ndarray  # (N, D_x) features
    actions: np.ndarray  # (N, T_H, 10) rot6d dataset chunks
    labels: np.ndarray  # (N, T_H)


def make_windows(episodes: list[Episode], labels: list[np.ndarray], features: FeatureMap, horizon: int) -> Windows:
    xs, acts, ys = [], [], []
    for ep, lab in zip(episodes, labels):
        if len(lab) != ep.length:
            raise ValueError(f"labels have {len(lab)} steps for a demo of {ep.length}")
        idx = chunk_index_matrix(ep.length, horizon)  # (T, T_H)
        xs.append(features.episode(ep.obs))
        acts.append(actions_to_rot6d(ep.actions)[idx])
        ys.append(lab[idx])
    return Windows(np.concatenate(xs), np.concatenate(acts), np.concatenate(ys))


def forecast_spearman(model: Forecaster, w: Windows) -> float:
    with torch.no_grad():
        xn, an = model.inputs(w.x, w.actions)
        pred = model(xn, an).numpy()
    return float(spearmanr(pred.ravel(), w.labels.ravel()).statistic)


def loop_config(cfg: ForecasterTrainConfig) -> LoopConfig:
    """AdamW, the forecaster's own schedule (``"forecaster-legacy"``, kept so that its numbers do not
    change), no weight average; validation (and a state save) every ``eval_every`` steps and at the end."""
    return LoopConfig(steps=cfg.steps, lr=cfg.lr, weight_decay=cfg.weight_decay, warmup_steps=cfg.warmup_steps,
                      schedule="forecaster-legacy", ema="none", save_every=cfg.eval_every,
                      eval_every=cfg.eval_every, eval_last=True)


def train_forecaster(cfg: ForecasterTrainConfig, resume: bool = False, progress: Progress | None = None,
                     overwrite: bool = False) -> tuple[Forecaster, dict[str, float]]:
    """Train (or continue with ``resume``) the forecaster in ``cfg.out``; ``overwrite`` replaces a
    folder that holds something other than a forecaster (refused otherwise)."""
    out = Path(cfg.out)
    state = open_model_state(out, FORECASTER, cfg.data, resume, overwrite)
    label_path = Path(cfg.labels) if cfg.labels else default_label_path(cfg.data)
    if cfg.labels == "expert":  # written by `sahorizon attention label --source expert`
        label_path = expert_label_path(cfg.data)
    feat_cfg = FeatureConfig(keys=cfg.obs_keys) if cfg.obs_keys else FeatureConfig()
    with DemoFile(cfg.data, obs_keys=feat_cfg.keys) as f:
        task = f.task
        train_names, valid_names = f.split("train"), f.split("valid")
        if not train_names or not valid_names:
            raise ValueError(f"{cfg.data}: needs mask/train and mask/valid demos")
        train_eps = [f.load(n) for n in train_names]
        valid_eps = [f.load(n) for n in valid_names]
    labels = read_labels(label_path, train_names + valid_names)
    horizon = cfg.pred_horizon or (get_task(task).preset.pred_horizon if task is not None else 16)
    features = FeatureMap.fit({k: np.concatenate([e.obs[k] for e in train_eps]) for k in feat_cfg.keys}, feat_cfg, task)
    train = make_windows(train_eps, [labels[n] for n in train_names], features, horizon)
    valid = make_windows(valid_eps, [labels[n] for n in valid_names], features, horizon)

    frame_labels = np.concatenate([labels[n] for n in train_names])
    eps = 0.01 * float(np.median(frame_labels)) + 1e-12
    logs = np.log(frame_labels + eps)
    stats = torch.tensor([logs.mean(), max(logs.std(), 1e-6), eps])
    normalizer = MinMaxNormalizer.fit({"obs": train.x, "action": train.actions.reshape(-1, 10)},
                                      min_range={"obs": features.min_range(), "action": 0.02})
    torch.manual_seed(cfg.seed)
    model = Forecaster(ForecasterConfig(features.dim, horizon, 10, cfg.d_model, cfg.n_layers, cfg.n_heads),
                       features, normalizer, stats)
    gen = torch.Generator().manual_seed(cfg.seed)

    xt, at = model.inputs(train.x, train.actions)
    yt = model.encode_targets(torch.as_tensor(train.labels, dtype=torch.float32))
    xv, av = model.inputs(valid.x, valid.actions)
    yv = model.encode_targets(torch.as_tensor(valid.labels, dtype=torch.float32))

    batch = local_batch(cfg.batch_size)  # this process's share (all of it without torchrun)

    def loss(step: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(0, len(xt), (batch,), generator=generator)
        return torch.mean((model(xt[idx], at[idx]) - yt[idx]) ** 2)

    out.mkdir(parents=True, exist_ok=True)
    loop = TrainLoop(loop_config(cfg), model, loss, gen, state_dir=state, log=out / "log.jsonl")
    best: dict[str, Any] = {"valid_loss": math.inf}
    if resume and (state / STATE_JSON).exists():
        info = loop.resume()
        if info["config"] != cfg.to_dict():
            raise ValueError(f"{state}: saved state is of another configuration; use a new --out")
        best = info["best"]

    def validate(step: int, train_loss: float, averaged: torch.nn.Module) -> dict[str, Any]:
        model.eval()
        with torch.no_grad():
            valid_loss = float(torch.mean((model(xv, av) - yv) ** 2))
        row = {"step": step, "train_loss": train_loss, "valid_loss": valid_loss}
        if valid_loss < best["valid_loss"]:  # keep the checkpoint with the lowest held-out loss
            row["valid_spearman"] = forecast_spearman(model, valid)
            best.clear()
            best.update(row)
            model.save(out)
        return row

    torch.set_num_threads(cfg.threads)
    loop.run(progress, evaluate=validate, every=25, state_info=lambda: {"best": best, "config": cfg.to_dict()})
    summary = {"valid_spearman": best.get("valid_spearman", float("nan")), "valid_loss": best["valid_loss"],
               "best_step": best.get("step", 0), "train_windows": len(train.x), "valid_windows": len(valid.x),
               "pred_horizon": horizon}
    if loop.main:  # the validation hook (and so every save of the model) runs on rank 0 alone
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    barrier()
    return Forecaster.load(out), summary if loop.main else json.loads((out / "summary.json").read_text())
