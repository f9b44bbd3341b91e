"""One closed-loop episode of a chunking policy under a horizon rule."""

from __future__ import annotations

import time

import numpy as np
import torch

from sahorizon.coherence import CoherenceConfig, gripper_changes
from sahorizon.envs.protocol import Env
from sahorizon.evaluation.results import EpisodeResult
from sahorizon.execution import ChunkExecutor
from sahorizon.policies.base import ChunkPolicy
from sahorizon.rules.base import HorizonRule


def episode_generator(seed: int) -> torch.Generator:
    """The sampling generator of the episode with env seed ``seed`` (reproducible per episode)."""
    return torch.Generator().manual_seed(int(seed) * 7919 + 17)


def rollout(env: Env, policy: ChunkPolicy, rule: HorizonRule, seed: int,
            max_steps: int | None = None, coherence: CoherenceConfig | None = None) -> EpisodeResult:
    """Run ``reset(seed)`` to success or the step limit; sampling is seeded from ``seed`` too.

    ``meta["gripper_changes"]``: how often the executed gripper command switched (coherence.py).
    """
    limit = env.max_steps if max_steps is None else min(max_steps, env.max_steps)
    executor = ChunkExecutor(policy, rule, episode_generator(seed), coherence)
    started = time.perf_counter()
    obs = env.reset(seed)
    success, steps = False, 0
    while steps < limit:
        result = env.step(executor.act(obs))
        steps += 1
        obs = result.obs
        if result.success:
            success = True
            break
        if result.done:
            break
    records = executor.records
    meta: dict = {"gripper_changes": gripper_changes(np.array(executor.executed))} if executor.executed else {}
    if hasattr(env, "episode_record"):  # a disturbed env says what it did (envs/disturbance.py)
        meta["disturbance"] = env.episode_record()
    return EpisodeResult(
        seed=seed,
        success=success,
        length=steps,
        num_samplings=len(records),
        mean_exec_horizon=float(np.mean([r.exec_horizon for r in records])) if records else 0.0,
        mean_sample_seconds=float(np.mean([r.sample_seconds for r in records])) if records else 0.0,
        chunks=records,
        meta=meta,
        episode_seconds=round(time.perf_counter() - started, 3),
    )
