"""Data-parallel training on several processes: torch.distributed, launched by ``torchrun``.

``torchrun --nproc-per-node N --no-python sahorizon train policy ...`` starts N copies of the
command; each reads torchrun's ``RANK``, ``WORLD_SIZE`` and ``MASTER_ADDR``/``MASTER_PORT`` and
joins one process group: gloo on the CPU, NCCL when the trainer trains on GPUs (``train policy |
consistency --device cuda``, :func:`use_device`: each process the GPU of its ``LOCAL_RANK``).
Outside torchrun (no ``WORLD_SIZE``, or 1) nothing changes: one process, rank 0 of 1. The GPU
path is written for torch's documented NCCL setup and **not tested here** (no GPU on the machines
this project is built on); the CPU path is.

What the training loop (:mod:`sahorizon.training.loop`) does with N > 1:

- **The global batch is split.** A trainer's loss draws ``local_batch(batch_size)`` =
  ``batch_size / N`` samples; each process draws them with its own generator, seeded for every
  step from the run's generator (the same on every process) and the rank, so N processes together
  draw a global batch of ``batch_size`` independent samples, as one process does (not the same
  samples: the loss curve matches one process's within noise, not bit for bit).
- **Gradients are averaged** by ``DistributedDataParallel`` around the loss (the losses are batch
  means, so the average is the gradient of the global batch's mean loss); every process then
  takes the same optimizer step and EMA update, so the weights stay identical, which
  :func:`check_replicas` verifies at every state save (exactly: the elementwise max and min of
  the weights over the processes must agree) and at the end.
- **Only rank 0 writes**: state, log, checkpoints, selection rollouts, the trained model. The run
  generator's state is the same on every process, so the state rank 0 saves resumes all N.

The others wait at the next collective while rank 0 evaluates; the group's timeout
(``TIMEOUT``) is long enough for selection rollouts.
"""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass
from datetime import timedelta

import torch
import torch.distributed as dist
from torch import nn

TIMEOUT = timedelta(hours=3)
_device = torch.device("cpu")  # this process's training device (use_device)


@dataclass(frozen=True)
class Ranks:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def parallel(self) -> bool:
        return self.world > 1


def ranks() -> Ranks:
    """This process's place: joins torchrun's process group on the first call when ``WORLD_SIZE`` > 1."""
    if dist.is_available() and dist.is_initialized():
        return Ranks(dist.get_rank(), dist.get_world_size())
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Ranks()
    missing = [k for k in ("RANK", "MASTER_ADDR", "MASTER_PORT") if k not in os.environ]
    if missing:
        raise RuntimeError(f"WORLD_SIZE={world} without {', '.join(missing)}: launch data-parallel training with "
                           f"torchrun --nproc-per-node N --no-python sahorizon train ...")
    dist.init_process_group("nccl" if _device.type == "cuda" else "gloo", timeout=TIMEOUT)
    # Leave the group before the interpreter tears down: a process that exits holding it can abort
    # in gloo's threads ("terminate called without an active exception"), seen once under load.
    atexit.register(_leave)
    return Ranks(dist.get_rank(), dist.get_world_size())


def _leave() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


def use_device(name: str) -> torch.device:
    """Train on ``name`` (``cpu``, ``cuda`` or ``cuda:N``) in this process; call it before anything
    else of this module. Under torchrun ``cuda`` is the GPU of the process's ``LOCAL_RANK`` and the
    process group is NCCL's. A one-line error where the device is not there."""
    global _device
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"--device {name}: torch sees no CUDA GPU (torch {torch.__version__}); train on the CPU "
                             f"with --device cpu")
        if device.index is None:
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    elif device.type != "cpu":
        raise ValueError(f"--device {name}: choose cpu or cuda[:N]")
    _device = device
    return device


def local_batch(batch_size: int) -> int:
    """This process's share of a global batch of ``batch_size`` (which N must divide)."""
    r = ranks()
    if batch_size % r.world:
        raise ValueError(f"batch size {batch_size} does not split over {r.world} processes; choose a multiple of {r.world}")
    return batch_size // r.world


def is_main() -> bool:
    return ranks().main


def barrier() -> None:
    """Wait for every process (nothing with one)."""
    if ranks().parallel:
        dist.barrier()


def step_generator(shared: torch.Generator) -> torch.Generator:
    """The generator this process draws one step's batch with: ``shared`` itself with one process;
    with N, a fresh one seeded from a draw of ``shared`` (the same draw everywhere) and the rank."""
    r = ranks()
    if not r.parallel:
        return shared
    seed = int(torch.randint(0, 2**62, (1,), generator=shared))
    return torch.Generator().manual_seed(seed + r.rank)


class LossModule(nn.Module):
    """A training loss as a module, for ``DistributedDataParallel``: ``forward(step, generator)``
    calls the loss, whose graph runs through ``model``'s parameters (registered here)."""

    def __init__(self, model: nn.Module, loss) -> None:  # loss: training.loop.LossFn
        super().__init__()
        self.model, self._loss = model, loss

    def forward(self, step: int, generator: torch.Generator) -> torch.Tensor:
        return self._loss(step, generator)


def data_parallel(model: nn.Module, loss):
    """The loss to call: ``loss`` with one process, else ``loss`` wrapped in ``DistributedDataParallel``
    (which broadcasts rank 0's weights now and averages gradients in every backward)."""
    if not ranks().parallel:
        return loss
    from torch.nn.parallel import DistributedDataParallel

    ids = [_device.index] if _device.type == "cuda" else None  # NCCL: this process's one GPU
    return DistributedDataParallel(LossModule(model, loss), device_ids=ids, find_unused_parameters=True)


def check_replicas(model: nn.Module) -> None:
    """Raise unless every process holds exactly the same weights as the others (nothing with one)."""
    if not ranks().parallel:
        return
    with torch.no_grad():
        flat = torch.cat([p.detach().flatten().double() for p in model.parameters()])
        high, low = flat.clone(), flat.clone()
        dist.all_reduce(high, op=dist.ReduceOp.MAX)
        dist.all_reduce(low, op=dist.ReduceOp.MIN)
        differ = int((high != low).sum())
    if differ:
        raise RuntimeError(f"data-parallel replicas diverged: {differ} of {flat.numel()} weights differ between "
                           f"processes (max spread {float((high - low).max()):.3g})")
