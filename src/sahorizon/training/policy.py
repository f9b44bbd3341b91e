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
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch

from sahorizon.data.dataset import SequenceDataset, fit_normalizer
from sahorizon.data.hdf5 import DemoFile
from sahorizon.envs.tasks import LOW_DIM_KEYS
from sahorizon.evaluation.evaluate import SELECTION_SEED_START, EvalConfig, evaluate
from sahorizon.policies import DiffusionPolicy, save_policy
from sahorizon.policies.diffusion import DiffusionPolicyConfig
from sahorizon.policies.unet import UNetConfig
from sahorizon.training.ema import EMA
from sahorizon.training.schedule import warmup_cosine
from sahorizon.training.state import load_train_state, save_train_state


@dataclass(frozen=True)
class TaskPreset:
    pred_horizon: int  # T_H
    exec_horizon: int  # fixed T_a used for selection rollouts (the paper's T_avg)
    steps: int


PRESETS: dict[str, TaskPreset] = {
    "lift": TaskPreset(32, 16, 3000),
    "can": TaskPreset(32, 16, 6000),
    "square": TaskPreset(64, 32, 10000),
    "tool_hang": TaskPreset(64, 32, 10000),
}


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


def lr_at(step: int, cfg: TrainConfig, total: int) -> float:
    """Linear warm-up then cosine decay to 0 (stateless, so a resume needs no scheduler state)."""
    return warmup_cosine(step, cfg.lr, cfg.warmup_steps, total)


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
                 progress: Callable[[int, int, float], None] | None = None) -> TrainResult:
    """Train (or continue with ``resume``) the run in ``cfg.out``.

    ``progress(step, total, loss)`` is called after every step. On KeyboardInterrupt the state
    is saved before re-raising, so ``resume`` continues exactly where it stopped.
    """
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    cfg_path = out / "config.json"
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
    preset = PRESETS[task]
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
    ema = EMA(model)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.95, 0.999))
    gen = torch.Generator().manual_seed(cfg.seed)

    out.mkdir(parents=True, exist_ok=True)
    step, history, best = 0, [], []
    if resume:
        info = load_train_state(out / "state", model, ema.model, opt, gen)
        step, best = info["step"], info["best"]
    else:
        cfg_path.write_text(json.dumps(cfg.to_dict(), indent=1))
    log = (out / "log.jsonl").open("a")

    def save_state() -> None:
        save_train_state(out / "state", model, ema.model, opt, gen, {"step": step, "best": best, "task": task})

    def select(at: int) -> None:
        ckpt = out / "checkpoints" / f"step_{at:06d}"
        save_policy(ema.model, ckpt)
        ecfg = EvalConfig(ckpt, task, cfg.exec_horizon or preset.exec_horizon, episodes=cfg.eval_episodes,
                          seed_start=SELECTION_SEED_START, workers=cfg.eval_workers, threads=1)
        summary, _ = evaluate(ecfg, out / "evals" / f"step_{at:06d}.jsonl")
        best.append({"step": at, "success_rate": summary.success_rate})
        best.sort(key=lambda r: (-r["success_rate"], -r["step"]))  # ties: the later, better-trained
        for dropped in best[cfg.keep_best:]:
            shutil.rmtree(out / "checkpoints" / f"step_{dropped['step']:06d}", ignore_errors=True)
        del best[cfg.keep_best:]
        _copy_checkpoint(out / "checkpoints" / f"step_{best[0]['step']:06d}", out / "best")
        log.write(json.dumps({"step": at, "selection_success": summary.success_rate,
                              "episodes": summary.episodes}) + "\n")
        log.flush()

    start_time, last_loss, window_start = time.perf_counter(), float("nan"), time.perf_counter()
    model.train()
    try:
        while step < total:
            for group in opt.param_groups:
                group["lr"] = lr_at(step, cfg, total)
            idx = torch.randint(len(dataset), (cfg.batch_size,), generator=gen)
            loss = model.compute_loss(dataset.batch(idx), generator=gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            ema.update(model, step)
            last_loss = float(loss.detach())
            history.append(last_loss)
            if progress:
                progress(step, total, last_loss)
            if step % cfg.log_every == 0:
                now = time.perf_counter()
                recent = history[-cfg.log_every:]
                log.write(json.dumps({"step": step, "loss": sum(recent) / len(recent), "lr": lr_at(step - 1, cfg, total),
                                      "steps_per_s": cfg.log_every / (now - window_start)}) + "\n")
                log.flush()
                window_start = now
            if cfg.eval_every and step % cfg.eval_every == 0:
                select(step)
                model.train()
            if step % cfg.save_every == 0 or step == total:
                save_state()
    except KeyboardInterrupt:
        save_state()
        log.close()
        raise
    log.close()
    save_policy(ema.model, out / "final")
    if not best:
        _copy_checkpoint(out / "final", out / "best")
    return TrainResult(out, step, last_loss, time.perf_counter() - start_time, best)
