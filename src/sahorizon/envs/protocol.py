"""The small environment protocol that rollouts and the executor's callers talk to."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

Obs = dict[str, np.ndarray]


@dataclass
class StepResult:
    obs: Obs
    reward: float
    done: bool  # success or step limit reached
    success: bool
    info: dict[str, Any] = field(default_factory=dict)


class Env(Protocol):
    """What evaluation needs of a simulator: seeded resets, steps, a step limit, state access."""

    @property
    def max_steps(self) -> int: ...

    def reset(self, seed: int) -> Obs: ...

    def step(self, action: np.ndarray) -> StepResult: ...

    def get_state(self) -> np.ndarray: ...

    def set_state(self, state: np.ndarray) -> Obs: ...
