"""Seeded episodes as plain specs, run on local worker processes.

An :class:`EpisodeSpec` names everything one closed-loop episode depends on (task, disturbance,
policy checkpoint, horizon rule spec, seed), so a result row carries its full identity and a
re-run can skip what is done. Workers (local processes or Ray actors: :mod:`.backends`) load each
checkpoint, forecaster and env once and reuse them across episodes.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

from sahorizon.coherence import CoherenceConfig
from sahorizon.envs.disturbance import DisturbanceConfig
from sahorizon.evaluation.backends import LOCAL, Backend
from sahorizon.evaluation.results import EpisodeRow
from sahorizon.model_dir import model_id
from sahorizon.paths import project_path
from sahorizon.rules import RuleSpec


def check_max_steps(max_steps: int | None) -> None:
    """An episode cut (None: the task's limit) must leave at least one step."""
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: the horizon rule is a typed spec from :data:`sahorizon.rules.RULES`."""

    task: str
    checkpoint: str
    rule: RuleSpec
    seed: int = 0
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    sampler: str | None = None  # None: the checkpoint's own
    num_inference_steps: int | None = None
    max_steps: int | None = None  # None: the task's limit (shorter only for smoke runs)
    coherence: CoherenceConfig = field(default_factory=CoherenceConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.rule, RuleSpec):
            raise TypeError(f"rule must be a RuleSpec (sahorizon.rules), got {type(self.rule).__name__}")
        check_max_steps(self.max_steps)
        object.__setattr__(self, "checkpoint", project_path(self.checkpoint))

    def with_seed(self, seed: int) -> EpisodeSpec:
        return replace(self, seed=int(seed))

    def with_rule(self, rule: RuleSpec) -> EpisodeSpec:
        return replace(self, rule=rule)

    def identity(self) -> dict[str, Any]:
        """Everything but the seed: what must match for two episodes to be in one cell, including
        the content identities of the models (``model_ids``: policy and the rule's models)."""
        return {"task": self.task, "checkpoint": self.checkpoint, "rule": self.rule.to_dict(),
                "disturbance": self.disturbance.to_dict(), "sampler": self.sampler,
                "num_inference_steps": self.num_inference_steps, "max_steps": self.max_steps,
                "model_ids": self.model_ids(),
                # only when on, so rows made before coherence options existed keep their identity
                **({"coherence": self.coherence.to_dict()} if self.coherence.active else {})}

    def model_ids(self) -> dict[str, str | None]:
        """Content identities (:func:`sahorizon.model_dir.model_id`) of the policy and the rule's models."""
        paths = {"checkpoint": self.checkpoint, **self.rule.model_paths()}
        return {role: model_id(path) for role, path in paths.items()}


class SamplerOverride:
    """Evaluate a diffusion checkpoint with another sampler (one net: DDPM-100 and DDIM-16)."""

    def __init__(self, policy: Any, sampler: str | None, num_inference_steps: int | None):
        self.policy, self.sampler, self.num_inference_steps = policy, sampler, num_inference_steps
        self.spec = policy.spec

    def predict_chunk(self, obs: Any, generator: Any = None, trace: bool = False, **coherence: Any) -> Any:
        return self.policy.predict_chunk(obs, generator=generator, trace=trace, sampler=self.sampler,
                                         num_inference_steps=self.num_inference_steps, **coherence)


# ------------------------------------------------------------------ workers
_cache: dict[str, Any] = {}


def _init_worker(threads: int) -> None:
    import torch

    from sahorizon.rules.sa import load_forecaster

    torch.set_num_threads(threads)
    _cache.clear()
    load_forecaster.cache_clear()


def _cached(key: tuple, make) -> Any:
    if key not in _cache:
        _cache[key] = make()
    return _cache[key]


def _policy(spec: EpisodeSpec) -> Any:
    from sahorizon.policies import load_policy

    def make() -> Any:
        policy = load_policy(spec.checkpoint)
        if spec.sampler is not None or spec.num_inference_steps is not None:
            policy = SamplerOverride(policy, spec.sampler, spec.num_inference_steps)
        return policy

    return _cached(("policy", spec.checkpoint, spec.sampler, spec.num_inference_steps), make)


def run_episode(spec: EpisodeSpec) -> EpisodeRow:
    """Run one episode in this process; its row (chunks included) with ``spec``'s identity."""
    from sahorizon.envs.disturbance import make_env
    from sahorizon.evaluation.rollout import rollout

    policy = _policy(spec)
    sees = (policy.spec.cameras, policy.spec.image_size)  # a vision policy's env renders its cameras
    env = _cached(("env", spec.task, spec.disturbance, sees), lambda: make_env(spec.task, spec.disturbance, *sees))
    result = rollout(env, policy, spec.rule.build(spec.seed), spec.seed, spec.max_steps, spec.coherence)
    return EpisodeRow.of(result, spec=spec.identity())


def run_specs(specs: Iterable[EpisodeSpec], workers: int = 1, threads: int = 1,
              backend: Backend = LOCAL) -> Iterator[EpisodeRow]:
    """Rows of ``specs`` as they finish (in any order with ``workers > 1`` or on Ray), on ``backend``."""
    yield from backend.map(run_episode, specs, workers, threads, init=_init_worker, init_args=(threads,))
