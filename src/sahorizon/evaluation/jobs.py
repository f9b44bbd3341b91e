"""Seeded episodes as plain specs, run on local worker processes.

An :class:`EpisodeSpec` names everything one closed-loop episode depends on (task, disturbance,
policy checkpoint, horizon rule and its parameters, seed), so a result line carries its full
identity and a re-run can skip what is done. Workers load each checkpoint, forecaster and env
once and reuse them across episodes.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sahorizon.envs.disturbance import DisturbanceConfig

RULE_NAMES = ("fixed", "sa", "random")


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode. ``rule``: "fixed" (``exec_horizon``), "sa" (``forecaster``, ``c_att``, ``gamma``,
    ``t_min``) or "random" (``random_values``: the horizons it draws from)."""

    task: str
    checkpoint: str
    rule: str
    seed: int = 0
    exec_horizon: int | None = None
    forecaster: str | None = None
    c_att: float | None = None
    gamma: float = 0.5
    t_min: int = 1
    random_values: tuple[int, ...] = ()
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    sampler: str | None = None  # None: the checkpoint's own
    num_inference_steps: int | None = None
    max_steps: int | None = None  # None: the task's limit (shorter only for smoke runs)

    def __post_init__(self) -> None:
        object.__setattr__(self, "random_values", tuple(int(v) for v in self.random_values))
        if self.rule not in RULE_NAMES:
            raise ValueError(f"rule must be one of {', '.join(RULE_NAMES)}, got {self.rule!r}")
        if self.rule == "fixed" and (self.exec_horizon is None or self.exec_horizon < 1):
            raise ValueError(f"the fixed rule needs exec_horizon >= 1, got {self.exec_horizon}")
        if self.rule == "sa" and (self.forecaster is None or self.c_att is None):
            raise ValueError("the sa rule needs a forecaster and c_att")
        if self.rule == "random" and not self.random_values:
            raise ValueError("the random rule needs random_values")

    def with_seed(self, seed: int) -> EpisodeSpec:
        return replace(self, seed=int(seed))

    def identity(self) -> dict[str, Any]:
        """Everything but the seed: what must match for two episodes to be in one cell."""
        out = asdict(self)
        out.pop("seed")
        out["checkpoint"] = str(Path(self.checkpoint).resolve())
        if self.forecaster is not None:
            out["forecaster"] = str(Path(self.forecaster).resolve())
        out["random_values"] = list(self.random_values)
        return out


# ------------------------------------------------------------------ workers
_cache: dict[str, Any] = {}


def _init_worker(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)
    _cache.clear()


def _cached(key: tuple, make) -> Any:
    if key not in _cache:
        _cache[key] = make()
    return _cache[key]


def _policy(spec: EpisodeSpec) -> Any:
    from sahorizon.evaluation.evaluate import SamplerOverride
    from sahorizon.policies import load_policy

    def make() -> Any:
        policy = load_policy(spec.checkpoint)
        if spec.sampler is not None or spec.num_inference_steps is not None:
            policy = SamplerOverride(policy, spec.sampler, spec.num_inference_steps)
        return policy

    return _cached(("policy", spec.checkpoint, spec.sampler, spec.num_inference_steps), make)


def make_rule(spec: EpisodeSpec, forecaster: Any = None) -> Any:
    """The horizon rule ``spec`` names (``forecaster``: a loaded one for "sa", else it is loaded)."""
    from sahorizon.execution import FixedHorizon, RandomHorizon

    if spec.rule == "fixed":
        return FixedHorizon(int(spec.exec_horizon))
    if spec.rule == "random":
        return RandomHorizon(spec.random_values, seed=spec.seed)
    from sahorizon.attention.forecaster import Forecaster
    from sahorizon.horizon import SAHorizon

    if forecaster is None:
        forecaster = _cached(("forecaster", spec.forecaster), lambda: Forecaster.load(spec.forecaster))
    return SAHorizon(forecaster, c_att=float(spec.c_att), gamma=spec.gamma, t_min=spec.t_min)


def run_episode(spec: EpisodeSpec) -> dict[str, Any]:
    """Run one episode in this process; the result row (chunks included) with ``spec``'s identity."""
    from sahorizon.envs.disturbance import make_env
    from sahorizon.evaluation.rollout import rollout

    env = _cached(("env", spec.task, spec.disturbance), lambda: make_env(spec.task, spec.disturbance))
    result = rollout(env, _policy(spec), make_rule(spec), spec.seed, spec.max_steps)
    row = result.to_dict()
    row["spec"] = spec.identity()
    return row


def run_specs(specs: Iterable[EpisodeSpec], workers: int = 1, threads: int = 1) -> Iterator[dict[str, Any]]:
    """Result rows of ``specs`` as they finish (in any order with ``workers > 1``)."""
    specs = list(specs)
    if workers <= 1 or len(specs) <= 1:
        _init_worker(threads)
        for spec in specs:
            yield run_episode(spec)
        return
    pool = mp.get_context("spawn").Pool(min(workers, len(specs)), initializer=_init_worker, initargs=(threads,))
    try:
        yield from pool.imap_unordered(run_episode, specs)
    finally:
        pool.terminate()
        pool.join()


def json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"cannot write {type(x).__name__} to JSON")


def iter_jsonl(path: Path) -> Iterator[tuple[int, dict[str, Any]]]:
    """(line number, row) of every whole JSON line of ``path`` (none if it does not exist).

    A line an interrupt cut off is skipped: its work is redone by whoever resumes.
    """
    if not path.exists():
        return
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            yield lineno, json.loads(line)
        except json.JSONDecodeError:
            continue


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The whole JSON lines of ``path`` (see ``iter_jsonl``)."""
    return [row for _, row in iter_jsonl(path)]


def append_jsonl(path: Path, row: dict[str, Any]) -> None:
    """Append one JSON line; a last line an interrupt cut off is closed first, so it stays alone."""
    with path.open("a+b") as fh:
        cut = fh.tell() > 0 and (fh.seek(-1, 2), fh.read(1))[1] != b"\n"
        fh.write((("\n" if cut else "") + json.dumps(row, default=json_default) + "\n").encode())
