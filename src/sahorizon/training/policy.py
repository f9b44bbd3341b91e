"""Train a Diffusion Policy on robomimic-layout demonstrations (the run folder: training/run.py)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sahorizon.data.actions import require_absolute
from sahorizon.data.dataset import SequenceDataset, fit_normalizer
from sahorizon.data.hdf5 import DemoFile
from sahorizon.data.rotation import mean_quaternion, sign_flips, QuatRefs
from sahorizon.outputs import POLICY_RUN
from sahorizon.policies import DiffusionPolicy
from sahorizon.policies.diffusion import PREDICTION_TYPES, DiffusionPolicyConfig
from sahorizon.policies.unet import UNetConfig
from sahorizon.policies.vision import VisionEncoderConfig
from sahorizon.progress import Progress
from sahorizon.tasks import LOW_DIM_KEYS, PROPRIO_KEYS, get_task, quaternion_starts
from sahorizon.training.distributed import local_batch, use_device
from sahorizon.training.loop import LoopConfig, TrainLoop
from sahorizon.training.run import open_run, run_selected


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
    prediction_type: str = "epsilon"  # or "v_prediction" (a consistency student's v teacher) or "sample"
    obs_keys: tuple[str, ...] | None = None  # None: LOW_DIM_KEYS, or PROPRIO_KEYS for a vision policy
    canonical_quats: bool = False  # flipping quaternions on the demos' mean hemisphere (demo_quat_refs; README, K)
    cameras: tuple[str, ...] = ()  # a vision policy's cameras (the data's obs/<camera>_image; issue J)
    vision_width: int = 64  # the image encoder's first-stage channels (64: ResNet-18's, 32: half width)
    crop: int | None = None  # random-crop size while training (None: the frames' size - 8, DP's 76 of 84)
    filter_key: str | None = None  # train on mask/train within this mask (robomimic's; DemoFile.select)
    eval_every: int = 0  # steps between selection rollouts; 0 = none (best = final)
    eval_episodes: int = 10
    eval_workers: int = 1
    exec_horizon: int | None = None  # T_a for selection rollouts; None: preset
    keep_best: int = 5
    save_every: int = 500  # steps between resumable-state saves
    log_every: int = 50
    threads: int = 2
    device: str = "cpu"  # or "cuda" (training.distributed.use_device; untested here)

    def __post_init__(self) -> None:
        if self.obs_keys is None:  # a vision policy sees the object; only the robot's state is given to it
            object.__setattr__(self, "obs_keys", PROPRIO_KEYS if self.cameras else LOW_DIM_KEYS)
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
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"prediction_type must be one of {', '.join(PREDICTION_TYPES)}, got {self.prediction_type!r}")

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown TrainConfig keys {sorted(unknown)}")
        d = dict(d)
        for key in ("down_dims", "obs_keys", "cameras"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


def loop_config(cfg: Any, total: int) -> LoopConfig:
    """AdamW with DP's betas, warm-up + cosine schedule and DP's warm-up EMA (training/loop.py), from a
    run config's ``lr``, ``weight_decay``, ``warmup_steps``, ``save_every``, ``log_every`` and
    ``eval_every`` (``TrainConfig``, ``DistillConfig``)."""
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


def train_policy(cfg: TrainConfig, resume: bool = False,
                 progress: Progress | None = None, overwrite: bool = False) -> TrainResult:
    """Train (or continue with ``resume``) the run in ``cfg.out``; ``overwrite`` replaces a folder
    that holds something other than a policy training run (refused otherwise).

    ``progress`` gets a ``train`` event after every step. On KeyboardInterrupt the state
    is saved before re-raising, so ``resume`` continues exactly where it stopped.
    """
    torch.set_num_threads(cfg.threads)
    device = use_device(cfg.device)
    out = Path(cfg.out)
    open_run(out, POLICY_RUN, cfg, TrainConfig.from_dict, resume, overwrite, inputs=(cfg.data,))
    task = demo_task(cfg.data, cfg.obs_keys, cfg.filter_key)
    preset = get_task(task).preset  # T_H, selection T_a and steps live in the task table
    pred_horizon = cfg.pred_horizon or preset.pred_horizon
    total = cfg.steps or preset.steps
    vision = VisionEncoderConfig(cameras=cfg.cameras) if cfg.cameras else None  # checks the names
    dataset = SequenceDataset(cfg.data, task=task, obs_keys=cfg.obs_keys, obs_horizon=cfg.obs_horizon,
                              pred_horizon=pred_horizon, split="train", image_keys=vision.keys if vision else (),
                              filter_key=cfg.filter_key)
    if vision is not None:
        size = dataset.image_shape[0]  # type: ignore[index]
        vision = replace(vision, image_size=size, crop=cfg.crop or size - 8, width=cfg.vision_width)
    quat_refs = demo_quat_refs(dataset, task) if cfg.canonical_quats else ()
    normalizer = fit_normalizer(dataset, quat_refs=quat_refs)
    policy_cfg = DiffusionPolicyConfig(
        obs_keys=tuple(cfg.obs_keys), obs_dims=dataset.obs_dims, obs_horizon=cfg.obs_horizon,
        pred_horizon=pred_horizon, unet=UNetConfig(down_dims=tuple(cfg.down_dims)), sampler=cfg.sampler,
        prediction_type=cfg.prediction_type, vision=vision, quat_refs=quat_refs)
    torch.manual_seed(cfg.seed)  # weight init
    model = DiffusionPolicy(policy_cfg, normalizer).to(device)
    gen = torch.Generator().manual_seed(cfg.seed)
    batch = local_batch(cfg.batch_size)  # this process's share (all of it without torchrun)

    def loss(step: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(len(dataset), (batch,), generator=generator)
        return model.compute_loss(dataset.batch(idx), generator=generator)

    loop = TrainLoop(loop_config(cfg, total), model, loss, gen, state_dir=out / "state", log=out / "log.jsonl")
    result, best = run_selected(loop, cfg, out, task, cfg.exec_horizon or preset.exec_horizon, resume, progress)
    return TrainResult(out, result.steps, result.final_loss, result.seconds, best)


def demo_quat_refs(dataset: SequenceDataset, task: str) -> QuatRefs:
    """Each quaternion among the dataset's keys (``tasks.quaternion_starts``) whose sign flips between
    frames of a training demo (``rotation.sign_flips``), with the mean of its frames as the reference
    hemisphere; or a one-line error when the keys hold no quaternion.

    Why only those: one that never flips (robosuite integrates a body's own quaternion continuously)
    is better left as it is, since any hemisphere cuts the rotations 180° from its reference, which
    Square's nut, turned freely on the table, does reach (benchmarks/quat_flips.py: 20 flips made in
    its own quaternion, against 2299 removed from the nut-to-hand one).
    """
    places = quaternion_starts(dataset.obs_dims, task)
    if not places:
        raise ValueError(f"--canonical-quats: none of the observation keys {', '.join(dataset.obs_keys)} holds a "
                         f"quaternion ({task}'s are in 'object' and robot0_eef_quat)")
    frames = dataset.frames()
    firsts = np.cumsum(dataset.episode_lengths)[:-1]  # an episode's first frame follows another episode's last
    refs = []
    for key, start in places:
        q = frames[key][:, start:start + 4]
        if np.setdiff1d(sign_flips(q), firsts).size:
            refs.append((key, start, tuple(float(v) for v in mean_quaternion(q))))
    return tuple(refs)


def demo_task(data: str | Path, obs_keys: tuple[str, ...], filter_key: str | None = None) -> str:
    """The task of a demonstration file of absolute actions with a train split (and the filter key, if
    one is given), or a one-line error naming the file."""
    require_absolute(data)
    with DemoFile(data, obs_keys=obs_keys) as demos:
        task = demos.task
        if task is None:
            raise ValueError(f"{data}: env_name {demos.env_name!r} is not one of our tasks")
        if "train" not in demos.mask_names:
            raise ValueError(f"{data}: no mask/train split to train on (masks: {', '.join(demos.mask_names) or 'none'}; "
                             f"`sahorizon collect` writes mask/train and mask/valid)")
        demos.filtered(filter_key)  # a one-line error where mask/<filter_key> is missing
    return task
