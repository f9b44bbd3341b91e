"""The chunk executor.

The executor is per episode and owns the observation history and the action queue; policies
return whole chunks and horizon rules (:mod:`sahorizon.rules`) are stateless. Timeline (see
:mod:`sahorizon.timeline`): at step ``t`` with an empty queue the executor samples
``A_t = [a_t .. a_{t+T_H-1}]`` from the history ``o_{t-To+1..t}``, asks the rule for ``T_a``
(with the sampling trace when the rule needs it), queues ``a_t .. a_{t+T_a-1}`` and samples
again at ``t + T_a``. It keeps the unexecuted remainder ``A_t[T_a:]`` for the coherence options
(:mod:`sahorizon.coherence`) and records how far each new chunk starts from it.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from sahorizon.coherence import CoherenceConfig, disagreement, distance
from sahorizon.policies.base import ChunkPolicy, SamplingTrace, TracedChunk
from sahorizon.rules.base import HorizonRule


@dataclass(frozen=True)
class ChunkRecord:
    step: int  # control step t at which the chunk was sampled
    exec_horizon: int  # T_a chosen for it
    # None only in a finished calibration's stored rows, whose timings no report reads
    # (benchmarks/compact_results.py --drop-info)
    sample_seconds: float | None  # wall time of predict_chunk
    rule_seconds: float | None  # wall time of the horizon rule
    info: Mapping[str, Any] = field(default_factory=dict)
    # vs the previous chunk's remainder (coherence.disagreement); None for the first chunk
    jump: float | None = None  # m, first position
    gripper_flip: bool | None = None  # open/closed command differs at the first step


def timed(seconds: float) -> float:
    """A wall time kept to 4 significant digits: what a timer resolves here, and a row stays small."""
    return float(f"{seconds:.4g}")


class ChunkExecutor:
    """Turns a chunking policy and a horizon rule into one action per control step."""

    def __init__(self, policy: ChunkPolicy, rule: HorizonRule, generator: torch.Generator | None = None,
                 coherence: CoherenceConfig | None = None):
        self.policy = policy
        self.rule = rule
        self.generator = generator
        self.coherence = coherence or CoherenceConfig()
        self.spec = policy.spec
        self._history: deque[dict[str, np.ndarray]] = deque(maxlen=self.spec.obs_horizon)
        self._queue: deque[np.ndarray] = deque()
        self._remainder: np.ndarray | None = None  # (T_H - T_a, 7): what the last chunk planned next
        self.records: list[ChunkRecord] = []
        self.executed: list[np.ndarray] = []  # every action returned, (7,) each
        self.step = 0

    def obs_history(self) -> dict[str, np.ndarray]:
        """``{key: (To, D)}`` (frames ``(To, H, W, 3)``), oldest first; before To frames exist the first
        one is repeated."""
        frames = list(self._history)
        frames = [frames[0]] * (self.spec.obs_horizon - len(frames)) + frames
        return {k: np.stack([f[k] for f in frames]) for k in self.spec.input_keys}

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Record ``o_t``, sample a new chunk if the queue is empty, and return ``a_t`` ``(7,)``."""
        missing = [k for k in self.spec.input_keys if k not in obs]
        if missing:
            raise KeyError(f"observation lacks keys {missing} that the policy reads")
        frame = {k: np.asarray(obs[k], dtype=np.float32) for k in self.spec.obs_keys}
        frame.update({k: np.asarray(obs[k]) for k in self.spec.image_keys})  # frames stay uint8
        self._history.append(frame)
        if not self._queue:
            self._sample()
        self.step += 1
        action = self._queue.popleft()
        self.executed.append(action)
        return action

    def _sample(self) -> None:
        history = self.obs_history()
        start = time.perf_counter()
        chunk, trace = self._draw(history)
        sampled = time.perf_counter()
        decision = self.rule.decide(chunk, history, trace)
        decided = time.perf_counter()
        t_a = decision.checked(len(chunk))
        self._queue.extend(chunk[:t_a])
        gap = disagreement(self._remainder, chunk)
        self._remainder = chunk[t_a:]
        self.records.append(ChunkRecord(self.step, t_a, timed(sampled - start), timed(decided - sampled),
                                        dict(decision.info), gap.get("jump"), gap.get("gripper_flip")))

    def _draw(self, history: dict[str, np.ndarray]) -> tuple[np.ndarray, SamplingTrace | None]:
        """One chunk ``(T_H, 7)`` (float64, env space) under the coherence mode, and its trace if the rule reads one.

        A rule with ``trace_samples`` n > 1 reads an ensemble: n chunks sampled for the same
        observation in one batch, the executed one among them, as a trace of n estimates
        (``info["ensemble"]``) instead of the sampler's own; ``select`` then picks among them all."""
        mode = self.coherence.mode if self._remainder is not None and len(self._remainder) else "none"
        ensemble = int(getattr(self.rule, "trace_samples", 1))
        count = max(self.coherence.samples if mode == "select" else 1, ensemble)
        batch = {k: np.repeat(v[None], count, axis=0) for k, v in history.items()}  # (N, To, D)
        kwargs: dict[str, Any] = {}
        if mode == "inpaint":
            tied = self._remainder[:self.coherence.steps]  # (P, 7)
            kwargs = {"prefix": np.repeat(tied[None], count, axis=0), "prefix_until": self.coherence.until}
        needs_trace = bool(getattr(self.rule, "needs_trace", False)) and ensemble <= 1
        out = self.policy.predict_chunk(batch, generator=self.generator, trace=needs_trace, **kwargs)
        trace = None
        if needs_trace:
            if not isinstance(out, TracedChunk):
                raise TypeError(f"the horizon rule needs a sampling trace, which {type(self.policy).__name__} does not give")
            out, trace = out.actions, out.trace
        chunks = out.detach().cpu().numpy().astype(np.float64) if isinstance(out, torch.Tensor) else np.asarray(out)
        pick = int(np.argmin(distance(chunks, self._remainder, self.coherence.steps))) if mode == "select" else 0
        if ensemble > 1:
            trace = SamplingTrace(chunks[:, None], {"ensemble": count, "executed": pick})  # (N, 1, T_H, 7)
        elif trace is not None and count > 1:
            trace = SamplingTrace(np.asarray(trace.denoised)[:, pick:pick + 1], trace.info)
        return chunks[pick], trace  # (T_H, 7)
