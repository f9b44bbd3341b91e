"""The baseline: execute the first ``exec_horizon`` actions of every chunk."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sahorizon.policies.base import SamplingTrace
from sahorizon.rules.base import HorizonDecision, RuleSpec


@dataclass(frozen=True)
class FixedHorizon:
    exec_horizon: int
    needs_trace = False

    def __post_init__(self) -> None:
        if self.exec_horizon < 1:
            raise ValueError(f"exec_horizon must be >= 1, got {self.exec_horizon}")

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray],
               trace: SamplingTrace | None = None) -> HorizonDecision:
        if self.exec_horizon > len(chunk):
            raise ValueError(f"exec_horizon {self.exec_horizon} exceeds the chunk length {len(chunk)}")
        return HorizonDecision(self.exec_horizon)


@dataclass(frozen=True)
class FixedSpec(RuleSpec):
    name = "fixed"
    exec_horizon: int = 16

    def __post_init__(self) -> None:
        if isinstance(self.exec_horizon, bool) or not isinstance(self.exec_horizon, int) or self.exec_horizon < 1:
            raise ValueError(f"the fixed rule needs exec_horizon >= 1, got {self.exec_horizon!r}")

    def build(self, seed: int = 0) -> FixedHorizon:
        return FixedHorizon(self.exec_horizon)

    @classmethod
    def for_cell(cls, horizon: int, options: Mapping[str, Any]) -> FixedSpec:
        return cls(int(horizon))
