"""A served policy as a local one: :class:`RemotePolicy` (a ChunkPolicy over a PolicyClient) and
:class:`ServerHorizon` (the T_a the server's rule chose), so the executor runs unchanged on the
robot's side and owns the queue: ``ChunkExecutor(RemotePolicy(client), ServerHorizon())``.

Seeding: the executor's generator travels as its state with each request and comes back advanced,
so a remote episode draws exactly the chunks the in-process one with the same seed draws (same
weights, threads and torch build). A reply that arrives late delays only the step that waits for it:
the executor samples when its queue is empty, so no queued action is repeated or skipped.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from sahorizon.policies.base import PolicySpec, SamplingTrace, TracedChunk
from sahorizon.rules.base import HorizonDecision
from sahorizon.serving.client import PolicyClient


class RemotePolicy:
    """A ChunkPolicy whose chunks (and T_a) come from ``sahorizon serve``; one chunk per request."""

    def __init__(self, client: PolicyClient):
        meta = client.metadata
        self.client = client
        cameras = tuple(meta.get("cameras", ()))
        frames = {k: s for k, s in meta["obs_shapes"].items() if len(s) == 4}  # (To, H, W, 3)
        self.spec = PolicySpec(tuple(meta["obs_keys"]),
                               {k: int(s[1]) for k, s in meta["obs_shapes"].items() if k not in frames},
                               int(meta["obs_horizon"]), int(meta["pred_horizon"]), int(meta["action_dim"]),
                               cameras=cameras, image_size=int(next(iter(frames.values()))[2]) if frames else 84)

    def predict_chunk(self, obs: Mapping[str, np.ndarray | torch.Tensor], generator: torch.Generator | None = None,
                      trace: bool = False, *, prefix: np.ndarray | torch.Tensor | None = None,
                      prefix_until: float = 1.0) -> torch.Tensor | TracedChunk:
        """``{key: (1, To, D)}`` -> ``(1, T_H, 7)``; with ``trace`` the server's T_a, rule info and timing
        in the trace's ``info`` (no denoising estimates travel)."""
        rows = {len(np.asarray(v)) for v in obs.values()}
        if rows != {1}:
            raise TypeError(f"a remote policy samples one chunk per request, got a batch of {sorted(rows)} "
                            f"(the coherence option 'select' and ensemble rules need an in-process policy)")
        extra: dict[str, Any] = {}
        if generator is not None:
            extra["generator"] = generator.get_state().numpy()
        if prefix is not None:
            extra["prefix"] = np.asarray(prefix, dtype=np.float32)[0]
            extra["prefix_until"] = float(prefix_until)
        reply = self.client.infer({k: np.asarray(obs[k])[0] for k in self.spec.input_keys}, **extra)
        if generator is not None:
            generator.set_state(torch.from_numpy(np.array(reply["generator"], dtype=np.uint8)))
        chunk = torch.from_numpy(np.array(reply["chunk"], dtype=np.float32))[None]  # (1, T_H, 7)
        if not trace:
            return chunk
        server = {**reply.get("timing", {}), "round_trip_ms": reply["round_trip_ms"]}  # ms
        info = {"exec_horizon": reply["exec_horizon"], "rule_info": reply.get("info", {}),
                "server": {k: round(float(v), 3) for k, v in server.items()}}
        empty = np.zeros((0, 1, *chunk.shape[1:]))  # (0, 1, T_H, 7): the estimates stay on the server
        return TracedChunk(chunk, SamplingTrace(empty, info))


class ServerHorizon:
    """The horizon rule of a remote episode: the T_a the server chose for this chunk (stateless)."""

    needs_trace = True

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray],
               trace: SamplingTrace | None = None) -> HorizonDecision:
        if trace is None or "exec_horizon" not in trace.info:
            raise TypeError("ServerHorizon reads the T_a a RemotePolicy's reply carries; use it with a RemotePolicy")
        info = {**trace.info.get("rule_info", {}), "server": trace.info.get("server", {})}
        return HorizonDecision(int(trace.info["exec_horizon"]), info)
