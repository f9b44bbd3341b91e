"""The learning-rate schedule every trainer here uses: linear warm-up, then cosine decay to 0."""

from __future__ import annotations

import math


def warmup_cosine(step: int, lr: float, warmup_steps: int, total: int) -> float:
    """Learning rate at ``step`` (stateless, so a resume needs no scheduler state)."""
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    progress = (step - warmup_steps) / max(1, total - warmup_steps)
    return lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))
