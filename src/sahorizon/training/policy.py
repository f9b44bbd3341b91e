"""Train a Diffusion Policy on robomimic-layout demonstrations.

Run folder layout (``out/``)::

    config.json          the TrainConfig of the run (a resume must match it)
    log.jsonl            loss, learning rate and steps/s every ``log_every`` steps; eval results
    state/               resumable training state (weights, EMA, optimizer, generator), atomic
    checkpoints/step_N/  EMA policy checkpoints kept by selection success (best ``keep_best``)
    evals/step_N.jsonl   per-episode results of the selection rollouts
    best/                the best checkpoint so far (a copy; loadable on its own)
    final/               the EMA policy at the last step

Checkpoint selection uses rollouts on seeds from ``SELECTION_SEED_START``, apart from test
seeds (``TEST_SEED_START``) and demonstration seeds, so picking the best checkpoints does not
peek at the test episodes. (The paper selects on its evaluation episodes; we do not.)
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch

from sahorizon.data.dataset import SequenceDataset, fit_normalizer
from sahorizon.data.hdf5 import DemoFile
from sahorizon.evaluation.evaluate import SELECTION_SEED_START, EvalConfig, evaluate
from sahorizon.outputs import POLICY_RUN, TRAINING, guard_output
from sahorizon.policies import DiffusionPolicy, save_policy
from sahorizon.policies.diffusion import DiffusionPolicyConfig
from sahorizon.policies.unet import UNetConfig
from sahorizon.progress import Progress
from sahorizon.tasks import LOW_DIM_KEYS, get_task
from sahorizon.training.loop import LoopConfig, TrainLoop
from sahorizon.training.state import recover_train_state


@dataclass(frozen=True)
class TrainConfig:
    data: str
    out: str
    seed: int = 0
    steps: int | None = None  # None: the task preset's
    batch_size: int = 256
    lr: float = 5e-4  # DP uses 1e-4 over thousands of epochs; 5e-4 converges in the CPU budget (README)
    weight_decay: float = 1e-6
    warmup_steps: int = 200
    pred_horizon: int | None = None  # None: the task preset's
    obs_horizon: int = 2
    down_dims: tuple[int, ...] = (64, 128, 256)  # CPU default; the paper's is (256, 512, 1024)
    sampler: str = "ddim"
    obs_keys: tuple[str, ...] = LOW_DIM_KEYS
    eval_every: int = 0  # steps between selection rollouts; 0 = none (best = final)
    eval_episodes: int = 10
    eval_workers: int = 1
    exec_horizon: int | None = None  # T_a for selection rollouts; None: preset
    keep_best: int = 5
    save_every: int = 500  # steps between resumable-state saves
    log_every: int = 50
    threads: int = 2

    def __post_init__(self) -> None:
        for name in ("batch_size", "obs_horizon", "eval_episodes", "eval_workers", "keep_best",
                     "save_every", "log_every", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("steps", "pred_horizon", "exec_horizon"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if self.eval_every < 0 or self.warmup_steps < 0 or self.seed < 0:
            raise ValueError("eval_every, warmup_steps and seed must be non-negative")
        if self.lr <= 0:
            raise ValueError(f"lr must be positive, got {self.lr}")

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown TrainConfig keys {sorted(unknown)}")
        d = dict(d)
        for key in ("down_dims", "obs_keys"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


def loop_config(cfg: TrainConfig, total: int) -> LoopConfig:
    """AdamW with DP's betas, warm-up + cosine schedule and DP's warm-up EMA (training/loop.py)."""
    return LoopConfig(steps=total, lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.95, 0.999),
                      warmup_steps=cfg.warmup_steps, schedule="warmup-cosine", ema="dp-warmup",
                      save_every=cfg.save_every, log_every=cfg.log_every, eval_every=cfg.eval_every)


@dataclass
class TrainResult:
    out: Path
    steps: int
    final_loss: float
    seconds: float
    best: list[dict[str, Any]] = field(default_factory=list)  # [{"step", "success_rate"}], best first


def _copy_checkpoint(src: Path, dst: Path) -> None:
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    shutil.rmtree(dst, ignore_errors=True)
    tmp.rename(dst)


def train_policy(cfg: TrainConfig, resume: bool = False,
                 progress: Progress | None = None, overwrite: bool = False) -> TrainResult:
    """Train (or continue with ``resume``) the run in ``cfg.out``; ``overwrite`` replaces a folder
    that holds something other than a policy training run (refused otherwise).

    ``progress`` gets a ``train`` event after every step. On KeyboardInterrupt the state
    is saved before re-raising, so ``resume`` continues exactly where it stopped.
    """
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    cfg_path = out / "config.json"
    guard_output(out, POLICY_RUN, overwrite=overwrite, also=(TRAINING,), inputs=(cfg.data,))
    recover_train_state(out / "state")
    if resume:
        if not cfg_path.exists():
            raise FileNotFoundError(f"{cfg_path}: nothing to resume (no run in {out})")
        saved = TrainConfig.from_dict(json.loads(cfg_path.read_text()))
        if saved != cfg:
            diff = {k: (getattr(saved, k), getattr(cfg, k)) for k in saved.to_dict() if getattr(saved, k) != getattr(cfg, k)}
            raise ValueError(f"{cfg_path}: --resume with different settings {diff} (saved, given)")
    elif (out / "state").exists():
        raise FileExistsError(f"{out} already holds a run; pass --resume to continue it or choose a new --out")

    with DemoFile(cfg.data, obs_keys=cfg.obs_keys) as demos:
        task = demos.task
        if task is None:
            raise ValueError(f"{cfg.data}: env_name {demos.env_name!r} is not one of our tasks")
        if "train" not in demos.mask_names:
            raise ValueError(f"{cfg.data}: no mask/train split to train on (masks: {', '.join(demos.mask_names) or 'none'}; "
                             f"`sahorizon collect` writes mask/train and mask/valid)")
    preset = get_task(task).preset  # T_H, selection T_a and steps live in the task table
    pred_horizon = cfg.pred_horizon or preset.pred_horizon
    total = cfg.steps or preset.steps
    dataset = SequenceDataset(cfg.data, task=task, obs_keys=cfg.obs_keys, obs_horizon=cfg.obs_horizon,
                              pred_horizon=pred_horizon, split="train")
    normalizer = fit_normalizer(dataset)
    policy_cfg = DiffusionPolicyConfig(
        obs_keys=tuple(cfg.obs_keys), obs_dims=dataset.obs_dims, obs_horizon=cfg.obs_horizon,
        pred_horizon=pred_horizon, unet=UNetConfig(down_dims=tuple(cfg.down_dims)), sampler=cfg.sampler)
    torch.manual_seed(cfg.seed)  # weight init
    model = DiffusionPolicy(policy_cfg, normalizer)
    gen = torch.Generator().manual_seed(cfg.seed)

    def loss(step: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(len(dataset), (cfg.batch_size,), generator=generator)
        return model.compute_loss(dataset.batch(idx), generator=generator)

    out.mkdir(parents=True, exist_ok=True)
    loop = TrainLoop(loop_config(cfg, total), model, loss, gen, state_dir=out / "state", log=out / "log.jsonl")
    best: list[dict[str, Any]] = []
    if resume:
        best = loop.resume()["best"]
    else:
        cfg_path.write_text(json.dumps(cfg.to_dict(), indent=1))

    def select(at: int, train_loss: float, averaged: torch.nn.Module) -> dict[str, Any]:
        ckpt = out / "checkpoints" / f"step_{at:06d}"
        save_policy(averaged, ckpt)
        ecfg = EvalConfig(ckpt, task, cfg.exec_horizon or preset.exec_horizon, episodes=cfg.eval_episodes,
                          seed_start=SELECTION_SEED_START, workers=cfg.eval_workers, threads=1)
        summary, _ = evaluate(ecfg, out / "evals" / f"step_{at:06d}.jsonl", progress)
        best.append({"step": at, "success_rate": summary.success_rate})
        best.sort(key=lambda r: (-r["success_rate"], -r["step"]))  # ties: the later, better-trained
        for dropped in best[cfg.keep_best:]:
            shutil.rmtree(out / "checkpoints" / f"step_{dropped['step']:06d}", ignore_errors=True)
        del best[cfg.keep_best:]
        _copy_checkpoint(out / "checkpoints" / f"step_{best[0]['step']:06d}", out / "best")
        return {"step": at, "selection_success": summary.success_rate, "episodes": summary.episodes}

    result = loop.run(progress, evaluate=select, state_info=lambda: {"best": best, "task": task})
    save_policy(loop.averaged, out / "final")
    if not best:
        _copy_checkpoint(out / "final", out / "best")
    return TrainResult(out, result.steps, result.final_loss, result.seconds, best)
