"""Exponential moving average of weights, with Diffusion Policy's warm-up of the decay."""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    """``ema ← d·ema + (1 − d)·θ`` with ``d = 1 − (1 + step / inv_gamma)^(−power)``, capped.

    The warm-up keeps early, poor weights from dominating the average (Diffusion Policy's
    EMAModel uses power 0.75 and cap 0.9999). Evaluation and checkpoints use :attr:`model`.
    """

    def __init__(self, model: nn.Module, power: float = 0.75, inv_gamma: float = 1.0, max_decay: float = 0.9999):
        if not 0.0 <= max_decay < 1.0:
            raise ValueError(f"max_decay must be in [0, 1), got {max_decay}")
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.power, self.inv_gamma, self.max_decay = power, inv_gamma, max_decay

    def decay(self, step: int) -> float:
        value = 1.0 - (1.0 + step / self.inv_gamma) ** (-self.power)
        return float(min(max(value, 0.0), self.max_decay))

    @torch.no_grad()
    def update(self, model: nn.Module, step: int) -> None:
        d = self.decay(step)
        for ema_p, p in zip(self.model.parameters(), model.parameters()):
            ema_p.mul_(d).add_(p.detach(), alpha=1.0 - d)
        for ema_b, b in zip(self.model.buffers(), model.buffers()):
            ema_b.copy_(b)
