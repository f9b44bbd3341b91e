"""Train the frame VAE on an image demonstration file (``sahorizon train vae``, issue J).

Frames: every step of the ``mask/train`` demos, each camera's (``obs/<camera>_image``); validation:
the ``mask/valid`` demos' frames, whose negative ELBO (posterior-mean reconstruction error and KL,
per frame) picks the checkpoint kept. Run folder: the VAE (``config.json``, ``model.safetensors``),
``log.jsonl``, ``summary.json`` and ``state/`` for ``--resume``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sahorizon.attention.vae import FrameVAE, FrameVAEConfig
from sahorizon.data.hdf5 import DemoFile
from sahorizon.outputs import VAE
from sahorizon.progress import Progress
from sahorizon.training.distributed import barrier, local_batch
from sahorizon.training.loop import LoopConfig, TrainLoop
from sahorizon.training.state import open_model_state


@dataclass(frozen=True)
class VAETrainConfig:
    data: str
    out: str
    cameras: tuple[str, ...] = ("agentview", "robot0_eye_in_hand")
    latent_dim: int = 16
    beta: float = 1.0
    seed: int = 0
    steps: int = 3000
    batch_size: int = 64
    lr: float = 1e-3
    warmup_steps: int = 100
    eval_every: int = 250
    valid_frames: int = 512  # held-out frames per camera the validation reads (seeded), for speed
    threads: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        for name in ("latent_dim", "steps", "batch_size", "eval_every", "valid_frames", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0 or self.warmup_steps < 0 or self.beta < 0:
            raise ValueError(f"need lr > 0, warmup_steps >= 0 and beta >= 0, got {self.lr}, {self.warmup_steps}, "
                             f"{self.beta}")

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))


def _frames(f: DemoFile, names: list[str], keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    episodes = [f.load(n) for n in names]
    return {k: np.concatenate([ep.obs[k] for ep in episodes]) for k in keys}  # (N, H, W, 3) uint8


def train_vae(cfg: VAETrainConfig, resume: bool = False, progress: Progress | None = None,
              overwrite: bool = False) -> tuple[FrameVAE, dict[str, Any]]:
    """Train (or continue with ``resume``) the VAE in ``cfg.out``; ``overwrite`` replaces a folder that
    holds something other than a VAE (refused otherwise)."""
    out = Path(cfg.out)
    state = open_model_state(out, VAE, cfg.data, resume, overwrite)
    keys = tuple(f"{c}_image" for c in cfg.cameras)
    with DemoFile(cfg.data, obs_keys=keys) as f:
        train_names, valid_names = f.split("train"), f.split("valid")
        if not train_names or not valid_names:
            raise ValueError(f"{cfg.data}: needs mask/train and mask/valid demos")
        train = _frames(f, train_names, keys)
        valid = _frames(f, valid_names, keys)
    size = train[keys[0]].shape[1]
    picked = np.random.default_rng(cfg.seed).permutation(len(valid[keys[0]]))[:cfg.valid_frames]
    valid = {k: v[np.sort(picked)] for k, v in valid.items()}
    torch.manual_seed(cfg.seed)
    model = FrameVAE(FrameVAEConfig(cfg.cameras, size, cfg.latent_dim, beta=cfg.beta))
    gen = torch.Generator().manual_seed(cfg.seed)
    frames = len(train[keys[0]])

    batch = local_batch(cfg.batch_size)  # this process's share (all of it without torchrun)

    def loss(step: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(frames, (batch,), generator=generator).numpy()
        return model.loss({k: v[idx] for k, v in train.items()}, generator)[0]

    out.mkdir(parents=True, exist_ok=True)
    loop = TrainLoop(LoopConfig(steps=cfg.steps, lr=cfg.lr, warmup_steps=cfg.warmup_steps, ema="none",
                                save_every=cfg.eval_every, eval_every=cfg.eval_every, eval_last=True),
                     model, loss, gen, state_dir=state, log=out / "log.jsonl")
    best: dict[str, Any] = {"valid_loss": math.inf}
    if resume:
        info = loop.resume()
        if info["config"] != cfg.to_dict():
            raise ValueError(f"{state}: saved state is of another configuration; use a new --out")
        best = info["best"]

    def validate(step: int, train_loss: float, averaged: torch.nn.Module) -> dict[str, Any]:
        model.eval()
        with torch.no_grad():  # the same seeded latent draws at every validation
            valid_loss, parts = model.loss(valid, torch.Generator().manual_seed(0))
        row = {"step": step, "train_loss": train_loss, "valid_loss": float(valid_loss), **parts}
        if row["valid_loss"] < best["valid_loss"]:
            best.clear()
            best.update(row)
            model.save(out)
        return row

    torch.set_num_threads(cfg.threads)
    loop.run(progress, evaluate=validate, every=25, state_info=lambda: {"best": best, "config": cfg.to_dict()})
    summary = {**best, "train_frames": frames, "valid_frames": len(valid[keys[0]]), "image_size": size}
    if loop.main:  # the validation hook (and so every save of the model) runs on rank 0 alone
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    barrier()
    return FrameVAE.load(out), summary if loop.main else json.loads((out / "summary.json").read_text())
