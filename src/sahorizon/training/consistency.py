"""Distil a Consistency Policy student from a trained Diffusion Policy teacher (policies/consistency.py
has the method; the run folder is training/run.py's, with the teacher and data named in its config).

The student takes everything but its weights from the teacher: observations, horizons, UNet
widths, noise schedule and the normaliser (the teacher's statistics, not refit), so it is
judged against the very policy it came from. The batches are windows of the teacher's kind
(``SequenceDataset`` with the teacher's ``T_o``, ``T_H`` and action representation) from
``data``; a teacher that is not a diffusion policy, predicts other than ε, or reads another
observation layout than ``data`` holds (a policy of another task) is refused, naming it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import torch

from sahorizon.data.dataset import SequenceDataset
from sahorizon.outputs import DISTILL_RUN
from sahorizon.policies import ConsistencyPolicy, DiffusionPolicy, load_policy
from sahorizon.policies.chunk_module import check_choice
from sahorizon.policies.consistency import DSM_LEVELS, OUTPUT_TEACHER, OUTPUTS, TARGETS, TEACHER_PREDICTIONS
from sahorizon.progress import Progress
from sahorizon.tasks import get_task
from sahorizon.training.distributed import local_batch, use_device
from sahorizon.training.loop import TrainLoop
from sahorizon.training.policy import demo_task, loop_config
from sahorizon.training.run import open_run, run_selected


@dataclass(frozen=True)
class DistillConfig:
    teacher: str
    data: str
    out: str
    seed: int = 0
    steps: int | None = None  # None: the task preset's (the teacher's training length)
    batch_size: int = 64  # CP's; a step costs about 4 teacher passes of the batch
    lr: float = 1e-4  # CP's
    weight_decay: float = 1e-6
    warmup_steps: int = 200
    ode_steps: int = 1  # teacher DDIM steps per target (CP: one solver step)
    skip: int | None = None  # levels per teacher step (None: DDIM-16's spacing, K // 16)
    target: str = "ctm"  # where the distilled jumps land: any lower level (CP's CTM) or "cm", clean
    dsm_weight: float = 1.0  # CP's weight of the denoising term
    dsm_level: str = "clean"  # the denoising term's jumps: to clean (CP's code) or "same" level (CTM's g(x_t, t, t))
    chain_steps: int = 0  # n > 0: jumps start only from an n-step sampling's levels (0: any level, CP's)
    output: str = "epsilon"  # the student's output: the teacher's ε (its warm start), "edm" (CP's preconditioning),
    # "hybrid", or "v" (a v_prediction teacher's velocity: its warm start, without ε's error amplification)
    init: str | None = None  # a student of the same teacher to start from (None: the teacher's warm start)
    num_inference_steps: int = 1  # the checkpoint's default jumps, used by the selection rollouts
    eval_every: int = 0
    eval_episodes: int = 10
    eval_workers: int = 1
    exec_horizon: int | None = None  # None: preset
    keep_best: int = 5
    save_every: int = 500
    log_every: int = 50
    threads: int = 2
    device: str = "cpu"  # or "cuda" (training.distributed.use_device; untested here)

    def __post_init__(self) -> None:
        for name in ("batch_size", "ode_steps", "num_inference_steps", "eval_episodes", "eval_workers", "keep_best",
                     "save_every", "log_every", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("steps", "exec_horizon", "skip"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if self.eval_every < 0 or self.warmup_steps < 0 or self.seed < 0 or self.chain_steps < 0:
            raise ValueError("eval_every, warmup_steps, seed and chain_steps must be non-negative")
        check_choice("target", self.target, TARGETS)
        check_choice("dsm_level", self.dsm_level, DSM_LEVELS)
        check_choice("output", self.output, OUTPUTS)
        if self.lr <= 0 or self.dsm_weight < 0:
            raise ValueError(f"need lr > 0 and dsm_weight >= 0, got {self.lr} and {self.dsm_weight}")

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DistillConfig:
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown DistillConfig keys {sorted(unknown)}")
        return cls(**d)


@dataclass
class DistillResult:
    out: Path
    steps: int
    final_loss: float
    seconds: float
    best: list[dict[str, Any]] = field(default_factory=list)  # [{"step", "success_rate"}], best first


def load_teacher(path: str | Path, output: str | None = None) -> DiffusionPolicy:
    """The teacher checkpoint, frozen, or a one-line error naming it and what it is (or, given the
    student's ``output``, what that output needs the teacher to predict)."""
    teacher = load_policy(path)
    if not isinstance(teacher, DiffusionPolicy):
        raise ValueError(f"{path}: a {type(teacher).name!r} policy checkpoint; a consistency student is distilled "
                         f"from a diffusion policy teacher")
    if teacher.config.vision is not None:
        raise ValueError(f"{path}: a vision policy (cameras {', '.join(teacher.config.vision.cameras)}); consistency "
                         f"students are distilled from low-dim teachers only so far")
    if teacher.config.prediction_type not in TEACHER_PREDICTIONS:
        raise ValueError(f"{path}: the teacher predicts {teacher.config.prediction_type!r}; the student follows its ODE "
                         f"through its ε or v (train the teacher with --prediction-type epsilon or v_prediction)")
    wanted = OUTPUT_TEACHER.get(output or "", teacher.config.prediction_type)
    if wanted != teacher.config.prediction_type:
        fit = "--output v" if teacher.config.prediction_type == "v_prediction" else "--output epsilon, edm or hybrid"
        raise ValueError(f"{path}: the teacher predicts {teacher.config.prediction_type!r}; --output {output} reads its "
                         f"weights as {wanted!r} (use {fit}, or a teacher trained with --prediction-type {wanted})")
    return teacher.requires_grad_(False).eval()


def load_student(path: str | Path, teacher: DiffusionPolicy, teacher_path: str | Path,
                 num_inference_steps: int, output: str = "epsilon") -> ConsistencyPolicy:
    """A consistency checkpoint of ``teacher`` to continue from (float32, trainable), or a one-line
    error naming it: another kind of policy, a student of other teacher settings or of another output."""
    student = load_policy(path)
    if not isinstance(student, ConsistencyPolicy):
        raise ValueError(f"{path}: a {type(student).name!r} policy checkpoint; --init takes a consistency student")
    if student.config.teacher != teacher.config:
        raise ValueError(f"{path}: a student of another teacher than {teacher_path} (its settings differ)")
    if student.config.output != output:
        raise ValueError(f"{path}: a student with output {student.config.output!r}, this run's is {output!r} "
                         f"(--output must match the student it starts from)")
    fresh = ConsistencyPolicy(replace(student.config, num_inference_steps=num_inference_steps), student.normalizer)
    fresh.load_state_dict(student.state_dict())
    return fresh.float().train()


def check_layout(teacher: DiffusionPolicy, teacher_path: str | Path, dataset: SequenceDataset, data: str | Path) -> None:
    """The teacher reads what ``data`` holds, key by key and width by width."""
    have = dict(dataset.obs_dims)
    for key, dim in teacher.config.obs_dims:
        if have.get(key) != dim:
            raise ValueError(f"{teacher_path}: the teacher reads {key!r} as {dim}-D, {data} has it "
                             f"{'missing' if key not in have else f'{have[key]}-D'} (a policy of another task?)")


def distill_consistency(cfg: DistillConfig, resume: bool = False, progress: Progress | None = None,
                        overwrite: bool = False) -> DistillResult:
    """Distil (or continue with ``resume``) the run in ``cfg.out``, as ``train_policy`` trains one:
    resumable, EMA weights, selection rollouts every ``eval_every`` steps; ``best/`` and ``final/``
    are consistency checkpoints that ``load_policy`` reads on their own."""
    torch.set_num_threads(cfg.threads)
    device = use_device(cfg.device)
    out = Path(cfg.out)
    open_run(out, DISTILL_RUN, cfg, DistillConfig.from_dict, resume, overwrite,
             inputs=(cfg.data, cfg.teacher) + ((cfg.init,) if cfg.init else ()))
    teacher = load_teacher(cfg.teacher, cfg.output).to(device)
    t = teacher.config
    task = demo_task(cfg.data, t.obs_keys)
    preset = get_task(task).preset
    dataset = SequenceDataset(cfg.data, task=task, obs_keys=t.obs_keys, obs_horizon=t.obs_horizon,
                              pred_horizon=t.pred_horizon, split="train", rot6d=t.rot6d)
    check_layout(teacher, cfg.teacher, dataset, cfg.data)
    student = ConsistencyPolicy.from_teacher(teacher, cfg.num_inference_steps, cfg.output) if cfg.init is None \
        else load_student(cfg.init, teacher, cfg.teacher, cfg.num_inference_steps, cfg.output)
    student = student.to(device)
    gen = torch.Generator().manual_seed(cfg.seed)

    batch = local_batch(cfg.batch_size)  # this process's share (all of it without torchrun)

    def loss(step: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(len(dataset), (batch,), generator=generator)
        value, _ = student.distillation_loss(dataset.batch(idx), teacher, generator, cfg.ode_steps, cfg.dsm_weight,
                                             cfg.target, cfg.skip, cfg.dsm_level, cfg.chain_steps)
        return value

    loop = TrainLoop(loop_config(cfg, cfg.steps or preset.steps), student, loss, gen, state_dir=out / "state",
                     log=out / "log.jsonl")
    result, best = run_selected(loop, cfg, out, task, cfg.exec_horizon or preset.exec_horizon, resume, progress)
    return DistillResult(out, result.steps, result.final_loss, result.seconds, best)

