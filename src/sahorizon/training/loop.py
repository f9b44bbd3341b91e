"""The one training loop of the policy, the score model and the forecaster.

A model hands the loop its network and its loss, ``loss(step, generator) -> scalar tensor`` (the
generator draws the batch and the noise, so a resumed run draws what an uninterrupted one
would); the loop owns the rest: AdamW, the learning-rate schedule, the weight average (EMA),
resumable state (:mod:`sahorizon.training.state`: safetensors + JSON, the layout existing
``state/`` folders have), log rows, the progress callback, periodic evaluation and Ctrl-C.

Step numbers: ``step`` counts finished optimizer steps. The update from ``step`` to ``step + 1``
uses the learning rate at ``s = step`` and is EMA update ``k = step + 1``. A Ctrl-C during an
update is held until the update is done (a second one interrupts at once); on a Ctrl-C, or a
``KeyboardInterrupt`` raised by a hook, the state of the last finished step is saved and the
interrupt re-raised, so ``resume`` continues bit for bit.

Under ``torchrun`` (N processes) the loop trains data-parallel (:mod:`sahorizon.training.distributed`):
each process draws its share of the batch, DDP averages the gradients, the replicas are checked
identical at every save, and only rank 0 saves, logs, reports progress and evaluates.

Learning-rate schedules (``LoopConfig.schedule``), each a factor ``f(s)`` applied by torch's
``LambdaLR`` as ``lr · f(s)`` (``W`` warm-up steps, ``S`` steps in all):

- ``"warmup-cosine"`` (policy, score model): ``(s+1)/W`` for ``s < W``, then
  ``½(1 + cos(π · min(1, (s−W)/max(1, S−W))))``. diffusers' ``get_cosine_schedule_with_warmup``
  has the same cosine branch, but its warm-up is ``s/W`` (the first step at learning rate 0,
  every warm-up step one behind ours), so it is not used.
- ``"forecaster-legacy"`` (the forecaster's default, so its numbers stay as they were):
  ``min(1, (s+1)/max(1, W)) · ½(1 + cos(π · min(1, s/S)))``, a cosine over the whole run
  multiplied by the warm-up ramp.

The former trainers wrote ``(lr · (s+1)) / W`` and ``(lr · min(…)) · ½(…)``; ``lr · f(s)``
differs from that in the last bit of the double at about a third of the warm-up steps (the
cosine branch is identical), far below the float32 the optimizer updates weights in: trained
weights were identical before and after this loop for the policy (20 steps, 10 warm-up), the
score model (300 steps, 200 warm-up) and the forecaster (40 steps, 10 warm-up). ``log.jsonl``'s
``lr`` may differ in its last printed digit.

Weight averages (``LoopConfig.ema``):

- ``"dp-warmup"`` (policy): diffusers' ``EMAModel`` with ``use_ema_warmup``, ``inv_gamma = 1``,
  ``power = ema_power`` (0.75), capped at ``ema_decay`` (0.9999): update ``k`` uses
  ``d_k = min(ema_decay, 1 − (1 + k)^−power)`` (its ``get_decay`` counts
  ``k − update_after_step − 1``, hence ``update_after_step = −1``). It updates
  ``ē ← ē − (1 − d)(ē − θ)``; the EMA this replaced wrote ``ē ← d·ē + (1 − d)·θ``: the same
  decay, rounded differently in float32, so the EMA weights of a policy run agree with the
  former code's to a few float32 ulps, not bit for bit (tiny Lift runs: max abs difference
  1.2e-7 after 3 steps, 3.6e-7 after 20, weights up to 1.0); the training weights, optimizer
  state and generator are identical. Buffers are copied from the model, as before.
- ``"score"`` (score model; changing it would change its weights): ``d_k = min(ema_decay,
  k / (9 + k))``, i.e. ``(1+s)/(10+s)`` with 0-based ``s``, as ``ē ← d·ē + (1 − d)·θ``.
  diffusers' non-warm-up decay ``(1+j)/(10+j)``, ``j = k − update_after_step − 1``, equals it for
  ``update_after_step = 0`` except at ``k = 1`` (diffusers: 0, a copy; ours 0.1), so it is ours.
- ``"none"`` (forecaster): the model's own weights stand for the average (and fill ``ema.*`` in
  the state, as before).
"""

from __future__ import annotations

import copy
import json
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Protocol, Self

import torch
from diffusers.training_utils import EMAModel
from torch import nn
from torch.optim.lr_scheduler import LambdaLR

from sahorizon.config import did_you_mean
from sahorizon.progress import Progress, emit
from sahorizon.training.distributed import check_replicas, data_parallel, ranks, step_generator
from sahorizon.training.state import load_train_state, save_train_state


def warmup_cosine(step: int, warmup_steps: int, total: int) -> float:
    """Factor of ``"warmup-cosine"``: linear warm-up, then cosine decay to 0 (module docstring)."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = (step - warmup_steps) / max(1, total - warmup_steps)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def forecaster_legacy(step: int, warmup_steps: int, total: int) -> float:
    """Factor of ``"forecaster-legacy"``: warm-up ramp times a cosine over the whole run."""
    return min(1.0, (step + 1) / max(1, warmup_steps)) * (0.5 * (1 + math.cos(math.pi * min(1.0, step / total))))


SCHEDULES: dict[str, Callable[[int, int, int], float]] = {
    "warmup-cosine": warmup_cosine,
    "forecaster-legacy": forecaster_legacy,
}


class WeightAverage(Protocol):
    """The averaged weights of a run: ``module()`` (up to date) fills ``ema.*`` of the state."""

    def update(self, model: nn.Module, k: int) -> None: ...

    def module(self) -> nn.Module: ...

    def restored(self, k: int) -> None:
        """``module()``'s weights were just loaded from a state saved after ``k`` updates."""


class WarmupEMA:
    """``"dp-warmup"``: diffusers' ``EMAModel`` with the warm-up of the decay (module docstring)."""

    def __init__(self, model: nn.Module, decay: float, power: float):
        self._model = model
        self._average = copy.deepcopy(model).eval().requires_grad_(False)
        self.ema = EMAModel(model.parameters(), decay=decay, min_decay=0.0, update_after_step=-1,
                            use_ema_warmup=True, inv_gamma=1.0, power=power)

    def update(self, model: nn.Module, k: int) -> None:
        self.ema.step(model.parameters())
        if self.ema.optimization_step != k:
            raise RuntimeError(f"EMA update {self.ema.optimization_step} at step {k}")

    def module(self) -> nn.Module:
        self.ema.copy_to(self._average.parameters())
        with torch.no_grad():
            for mine, theirs in zip(self._average.buffers(), self._model.buffers()):
                mine.copy_(theirs)
        return self._average

    def restored(self, k: int) -> None:
        self.ema.shadow_params = [p.detach().clone() for p in self._average.parameters()]
        self.ema.optimization_step = k


class ScoreEMA:
    """``"score"``: ``d_k = min(decay, k / (9 + k))``, the score model's own average (module docstring)."""

    def __init__(self, model: nn.Module, decay: float):
        self.decay = decay
        self._average = copy.deepcopy(model).eval().requires_grad_(False)

    def decay_at(self, k: int) -> float:
        return min(self.decay, k / (9 + k))

    @torch.no_grad()
    def update(self, model: nn.Module, k: int) -> None:
        d = self.decay_at(k)
        for pe, p in zip(self._average.parameters(), model.parameters()):
            pe.mul_(d).add_(p, alpha=1 - d)

    def module(self) -> nn.Module:
        return self._average

    def restored(self, k: int) -> None:
        pass


class NoAverage:
    """``"none"``: the model itself."""

    def __init__(self, model: nn.Module):
        self._model = model

    def update(self, model: nn.Module, k: int) -> None:
        pass

    def module(self) -> nn.Module:
        return self._model

    def restored(self, k: int) -> None:
        pass


AVERAGES = ("dp-warmup", "score", "none")


@dataclass(frozen=True)
class LoopConfig:
    """Settings of :class:`TrainLoop`; ``schedule`` and ``ema`` are described in the module docstring.

    ``save_every``: steps between state saves (the last step is always saved); ``log_every``:
    steps between loss rows in the log (0: none); ``eval_every``: steps between ``evaluate``
    calls (0: none), ``eval_last``: evaluate after the last step too.
    """

    steps: int
    lr: float
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_steps: int = 0
    schedule: str = "warmup-cosine"
    ema: str = "dp-warmup"
    ema_decay: float = 0.9999
    ema_power: float = 0.75
    save_every: int = 500
    log_every: int = 0
    eval_every: int = 0
    eval_last: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        if self.steps < 1 or self.save_every < 1:
            raise ValueError(f"steps and save_every must be >= 1, got {self.steps} and {self.save_every}")
        for name in ("warmup_steps", "log_every", "eval_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError(f"need lr > 0 and weight_decay >= 0, got {self.lr} and {self.weight_decay}")
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"betas must be two values in [0, 1), got {self.betas}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"unknown schedule {self.schedule!r}{did_you_mean(self.schedule, SCHEDULES)}; "
                             f"choose from {', '.join(SCHEDULES)}")
        if self.ema not in AVERAGES:
            raise ValueError(f"unknown ema {self.ema!r}{did_you_mean(self.ema, AVERAGES)}; "
                             f"choose from {', '.join(AVERAGES)}")
        if not 0.0 <= self.ema_decay < 1.0 or self.ema_power <= 0:
            raise ValueError(f"need ema_decay in [0, 1) and ema_power > 0, got {self.ema_decay} and {self.ema_power}")

    def lr_at(self, step: int) -> float:
        """The learning rate of the update from ``step`` to ``step + 1``."""
        return self.lr * SCHEDULES[self.schedule](step, self.warmup_steps, self.steps)


LossFn = Callable[[int, torch.Generator], torch.Tensor]
"""``loss(step, generator)``: the scalar training loss of one batch drawn with ``generator``."""

EvalFn = Callable[[int, float, nn.Module], dict[str, Any] | None]
"""``evaluate(step, loss, averaged)``: an evaluation after ``step`` steps; the row it returns goes to the log."""


@dataclass
class LoopResult:
    steps: int
    final_loss: float
    seconds: float


class TrainLoop:
    """Train ``model`` with ``loss``: build, optionally :meth:`resume`, then :meth:`run` once.

    ``state_dir`` (None: no state is saved) receives the resumable state, ``log`` (None: no log)
    the JSON rows. ``averaged`` is the module that evaluation and checkpoints use.
    """

    def __init__(self, config: LoopConfig, model: nn.Module, loss: LossFn, generator: torch.Generator,
                 state_dir: str | Path | None = None, log: str | Path | None = None):
        self.config = config
        self.model = model
        self.loss = loss
        self.generator = generator
        self.state_dir = None if state_dir is None else Path(state_dir)
        self.log_path = None if log is None else Path(log)
        self.optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay,
                                           betas=config.betas)
        if config.ema == "dp-warmup":
            self._average: WeightAverage = WarmupEMA(model, config.ema_decay, config.ema_power)
        elif config.ema == "score":
            self._average = ScoreEMA(model, config.ema_decay)
        else:
            self._average = NoAverage(model)
        self.step = 0
        self.last_loss = float("nan")
        self.main = ranks().main
        self._forward = data_parallel(model, loss)  # ``loss`` itself with one process

    @property
    def averaged(self) -> nn.Module:
        return self._average.module()

    def resume(self) -> dict[str, Any]:
        """Load ``state_dir``; returns the ``info`` saved with it (``step``, ``loss`` and the trainer's)."""
        if self.state_dir is None:
            raise ValueError("this loop has no state_dir to resume from")
        info = load_train_state(self.state_dir, self.model, self._average.module(), self.optimizer, self.generator)
        self.step = int(info["step"])
        self.last_loss = float(info.get("loss", float("nan")))  # states of the former policy trainer have none
        self._average.restored(self.step)
        return info

    def save(self, info: dict[str, Any] | None = None, check: bool = True) -> None:
        """Save the state (rank 0; with ``check``, after checking that every process holds the same
        weights, a collective: every process must call it)."""
        if check:
            check_replicas(self.model)
        if self.state_dir is not None and self.main:
            save_train_state(self.state_dir, self.model, self._average.module(), self.optimizer, self.generator,
                             {"step": self.step, "loss": self.last_loss, **(info or {})})

    def run(self, progress: Progress | None = None, evaluate: EvalFn | None = None,
            state_info: Callable[[], dict[str, Any]] | None = None, every: int = 1, offset: int = 0,
            total: int | None = None) -> LoopResult:
        """Train up to ``config.steps``. ``progress`` gets a ``train`` event (steps done, loss) after the
        first step, every ``every`` steps and after the last; ``offset``/``total`` place this run in a
        longer one (cross-fitted folds). ``state_info()`` adds the trainer's entries (JSON) to every
        state saved."""
        cfg, opt = self.config, self.optimizer
        for group in opt.param_groups:
            group["initial_lr"] = cfg.lr  # LambdaLR's base; a resumed state may not name it
        scheduler = LambdaLR(opt, partial(SCHEDULES[cfg.schedule], warmup_steps=cfg.warmup_steps, total=cfg.steps),
                             last_epoch=self.step - 1)
        log = None if self.log_path is None or not self.main else self.log_path.open("a")
        if not self.main:
            progress, evaluate = None, None
        start = window_start = time.perf_counter()
        window: list[float] = []
        mid_step = False

        def write(row: dict[str, Any] | None) -> None:
            if log is not None and row is not None:
                log.write(json.dumps(row) + "\n")
                log.flush()

        try:
            while self.step < cfg.steps:
                mid_step = True
                with _HeldInterrupt():
                    lr = opt.param_groups[0]["lr"]
                    self.model.train()
                    loss = self._forward(self.step, step_generator(self.generator))
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    scheduler.step()
                    self.step += 1
                    self._average.update(self.model, self.step)
                    self.last_loss = float(loss.detach())
                    mid_step = False  # a Ctrl-C held until here leaves a finished step to save
                window.append(self.last_loss)
                if (self.step - 1) % every == 0 or self.step == cfg.steps:
                    emit(progress, "train", offset + self.step, total or cfg.steps, f"loss {self.last_loss:.4g}", "step")
                if cfg.log_every and self.step % cfg.log_every == 0:
                    now = time.perf_counter()  # the mean loss since the last row (fewer steps after a resume)
                    write({"step": self.step, "loss": sum(window) / len(window), "lr": lr,
                           "steps_per_s": cfg.log_every / (now - window_start)})
                    window, window_start = [], now
                if evaluate is not None and ((cfg.eval_every and self.step % cfg.eval_every == 0)
                                             or (cfg.eval_last and self.step == cfg.steps)):
                    write(evaluate(self.step, self.last_loss, self._average.module()))
                if self.step % cfg.save_every == 0 or self.step == cfg.steps:
                    self.save(state_info() if state_info else None)
        except KeyboardInterrupt:
            if not mid_step:  # raised inside an update (not by Ctrl-C, which waits): the last save stands
                self.save(state_info() if state_info else None, check=False)  # the others may be gone
            raise
        else:
            check_replicas(self.model)
        finally:
            if log is not None:
                log.close()
        return LoopResult(self.step, self.last_loss, time.perf_counter() - start)


class _HeldInterrupt:
    """Hold a Ctrl-C (SIGINT) until the block is done, then raise it; a second one raises at once.

    Only in the main thread, and only where Python's default handler is installed.
    """

    def __enter__(self) -> Self:
        self.pending, self.previous = False, None
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.previous = signal.signal(signal.SIGINT, self._hold)
        return self

    def _hold(self, signum: int, frame: object) -> None:
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True

    def __exit__(self, exc_type: type[BaseException] | None, *rest: object) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        if self.pending and exc_type is None:
            raise KeyboardInterrupt
