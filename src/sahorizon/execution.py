"""The chunk executor and horizon rules.

The executor is per episode and owns the observation history and the action queue; policies
return whole chunks and horizon rules are stateless. Timeline (see :mod:`sahorizon.timeline`):
at step ``t`` with an empty queue the executor samples ``A_t = [a_t .. a_{t+T_H-1}]`` from the
history ``o_{t-To+1..t}``, asks the rule for ``T_a``, queues ``a_t .. a_{t+T_a-1}`` and samples
again at ``t + T_a``.
"""

from __future__ import annotations

import hashlib
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from sahorizon.policies.base import ChunkPolicy


@dataclass(frozen=True)
class HorizonDecision:
    exec_horizon: int  # T_a: how many actions of the chunk to execute
    info: Mapping[str, Any] = field(default_factory=dict)  # e.g. the SA forecast, for logging


class HorizonRule(Protocol):
    """Chooses T_a for a freshly sampled chunk. Holds no per-episode state."""

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray]) -> HorizonDecision:
        """``chunk`` ``(T_H, 7)`` in env space; ``obs_history`` ``{key: (To, D)}``."""
        ...


@dataclass(frozen=True)
class FixedHorizon:
    """The baseline: execute the first ``exec_horizon`` actions of every chunk."""

    exec_horizon: int

    def __post_init__(self) -> None:
        if self.exec_horizon < 1:
            raise ValueError(f"exec_horizon must be >= 1, got {self.exec_horizon}")

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray]) -> HorizonDecision:
        if self.exec_horizon > len(chunk):
            raise ValueError(f"exec_horizon {self.exec_horizon} exceeds the chunk length {len(chunk)}")
        return HorizonDecision(self.exec_horizon)


@dataclass(frozen=True)
class RandomHorizon:
    """The control for *where* SA shortens chunks: T_a drawn independently per chunk from
    ``values`` (e.g. the T_a an SA run chose, so mean and spread match), uniformly.

    Stateless: the draw is seeded by ``seed`` and the chunk's bytes, so a seeded episode (whose
    chunks are sampled from its own generator) gets the same horizons every time.
    """

    values: tuple[int, ...]
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", tuple(int(v) for v in self.values))
        if not self.values or min(self.values) < 1:
            raise ValueError(f"values must be a non-empty sequence of horizons >= 1, got {self.values}")

    @property
    def mean(self) -> float:
        return float(np.mean(self.values))

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray]) -> HorizonDecision:
        if max(self.values) > len(chunk):
            raise ValueError(f"horizon {max(self.values)} exceeds the chunk length {len(chunk)}")
        digest = hashlib.blake2b(np.ascontiguousarray(chunk, dtype=np.float64).tobytes(), digest_size=8).digest()
        rng = np.random.default_rng([self.seed, int.from_bytes(digest, "little")])
        return HorizonDecision(self.values[int(rng.integers(len(self.values)))])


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
        chunk = self.policy.predict_chunk(batch, generator=self.generator)[0]  # (T_H, 7)
        sampled = time.perf_counter()
        chunk = chunk.detach().cpu().numpy().astype(np.float64) if isinstance(chunk, torch.Tensor) else np.asarray(chunk)
        decision = self.rule.decide(chunk, history)
        decided = time.perf_counter()
        t_a = int(decision.exec_horizon)
        if not 1 <= t_a <= len(chunk):
            raise ValueError(f"horizon rule returned T_a={t_a}, outside [1, {len(chunk)}]")
        self._queue.extend(chunk[:t_a])
        self.records.append(ChunkRecord(self.step, t_a, sampled - start, decided - sampled, dict(decision.info)))
