"""The chunk executor.

The executor is per episode and owns the observation history and the action queue; policies
return whole chunks and horizon rules (:mod:`sahorizon.rules`) are stateless. Timeline (see
:mod:`sahorizon.timeline`): at step ``t`` with an empty queue the executor samples
``A_t = [a_t .. a_{t+T_H-1}]`` from the history ``o_{t-To+1..t}``, asks the rule for ``T_a``
(with the sampling trace when the rule needs it), queues ``a_t .. a_{t+T_a-1}`` and samples
again at ``t + T_a``.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from sahorizon.policies.base import ChunkPolicy, TracedChunk
from sahorizon.rules.base import HorizonRule


@dataclass(frozen=True)
class ChunkRecord:
    step: int  # control step t at which the chunk was sampled
    exec_horizon: int  # T_a chosen for it
    sample_seconds: float  # wall time of predict_chunk
    rule_seconds: float  # wall time of the horizon rule
    info: Mapping[str, Any] = field(default_factory=dict)


class ChunkExecutor:
    """Turns a chunking policy and a horizon rule into one action per control step."""

    def __init__(self, policy: ChunkPolicy, rule: HorizonRule, generator: torch.Generator | None = None):
        self.policy = policy
        self.rule = rule
        self.generator = generator
        self.spec = policy.spec
        self._history: deque[dict[str, np.ndarray]] = deque(maxlen=self.spec.obs_horizon)
        self._queue: deque[np.ndarray] = deque()
        self.records: list[ChunkRecord] = []
        self.step = 0

    def obs_history(self) -> dict[str, np.ndarray]:
        """``{key: (To, D)}``, oldest first; before To frames exist the first one is repeated."""
        frames = list(self._history)
        frames = [frames[0]] * (self.spec.obs_horizon - len(frames)) + frames
        return {k: np.stack([f[k] for f in frames]) for k in self.spec.obs_keys}

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Record ``o_t``, sample a new chunk if the queue is empty, and return ``a_t`` ``(7,)``."""
        missing = [k for k in self.spec.obs_keys if k not in obs]
        if missing:
            raise KeyError(f"observation lacks keys {missing} that the policy reads")
        self._history.append({k: np.asarray(obs[k], dtype=np.float32) for k in self.spec.obs_keys})
        if not self._queue:
            self._sample()
        self.step += 1
        return self._queue.popleft()

    def _sample(self) -> None:
        history = self.obs_history()
        batch = {k: v[None] for k, v in history.items()}  # (1, To, D)
        start = time.perf_counter()
        trace = None
        if getattr(self.rule, "needs_trace", False):
            traced = self.policy.predict_chunk(batch, generator=self.generator, trace=True)
            if not isinstance(traced, TracedChunk):
                raise TypeError(f"the horizon rule needs a sampling trace, which {type(self.policy).__name__} does not give")
            chunk, trace = traced.actions[0], traced.trace  # (T_H, 7)
        else:
            chunk = self.policy.predict_chunk(batch, generator=self.generator)[0]  # (T_H, 7)
        sampled = time.perf_counter()
        chunk = chunk.detach().cpu().numpy().astype(np.float64) if isinstance(chunk, torch.Tensor) else np.asarray(chunk)
        decision = self.rule.decide(chunk, history, trace)
        decided = time.perf_counter()
        t_a = int(decision.exec_horizon)
        if not 1 <= t_a <= len(chunk):
            raise ValueError(f"horizon rule returned T_a={t_a}, outside [1, {len(chunk)}]")
        self._queue.extend(chunk[:t_a])
        self.records.append(ChunkRecord(self.step, t_a, sampled - start, decided - sampled, dict(decision.info)))
