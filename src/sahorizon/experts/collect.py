"""Collect scripted-expert demonstrations into a robomimic-layout HDF5 file, in parallel, resumably.

Attempt ``i`` uses env seed ``seed + i``; only successful episodes are written, in seed order,
so the file's content does not depend on the number of workers. Re-running the same command on
an existing file continues after the last seed it holds (an interrupted run loses at most the
episodes in flight).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from sahorizon.data.hdf5 import DemoWriter
from sahorizon.data.actions import declared
from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv, task_env_args
from sahorizon.experts import get_expert
from sahorizon.experts.rollout import ExpertResult, run_expert
from sahorizon.outputs import DEMOS, guard_output
from sahorizon.progress import Progress, emit


@dataclass(frozen=True)
class CollectConfig:
    task: str
    episodes: int  # successful demonstrations wanted in the file (including ones already there)
    out: Path
    seed: int = 0
    workers: int = 1
    max_attempts: int | None = None  # default: 3x episodes (+10) before giving up
    valid_fraction: float = 0.1
    actions: str = "absolute"  # or "delta": record under robosuite's delta OSC (data.actions)

    def __post_init__(self) -> None:
        EnvConfig(self.task, actions=self.actions)  # validates the task name and the convention
        if self.episodes <= 0:
            raise ValueError(f"episodes must be positive, got {self.episodes}")
        if self.workers <= 0:
            raise ValueError(f"workers must be positive, got {self.workers}")
        if self.seed < 0:
            raise ValueError(f"seed must be non-negative, got {self.seed}")
        if self.max_attempts is not None and self.max_attempts <= 0:
            raise ValueError(f"max_attempts must be positive, got {self.max_attempts}")

    @property
    def attempt_budget(self) -> int:
        return self.max_attempts if self.max_attempts is not None else 3 * self.episodes + 10


@dataclass
class CollectSummary:
    path: Path
    demos: int  # in the file at the end
    written: int  # by this run
    attempts: int  # by this run
    failed_seeds: list[int] = field(default_factory=list)
    resumed_from_seed: int | None = None

    @property
    def success_rate(self) -> float:
        return self.written / self.attempts if self.attempts else float("nan")


# ------------------------------------------------------------------ worker side
_worker: tuple[RobosuiteEnv, object] | None = None


def _init_worker(task: str, actions: str = "absolute") -> None:
    global _worker
    _worker = (RobosuiteEnv(EnvConfig(task, actions=actions)), get_expert(task))


def _attempt(seed: int) -> ExpertResult:
    assert _worker is not None, "worker not initialised"
    env, expert = _worker
    return run_expert(env, expert, seed)


def _results(cfg: CollectConfig, seeds: range) -> Iterator[ExpertResult]:
    """Results in seed order; one process in-line, else a pool (terminated when we stop early)."""
    if cfg.workers == 1:
        _init_worker(cfg.task, cfg.actions)
        for s in seeds:
            yield _attempt(s)
        return
    ctx = mp.get_context("spawn")  # MuJoCo/OpenGL state does not survive fork well
    pool = ctx.Pool(cfg.workers, initializer=_init_worker, initargs=(cfg.task, cfg.actions))
    try:
        yield from pool.imap(_attempt, seeds, chunksize=1)
    finally:
        pool.terminate()
        pool.join()


def collect(cfg: CollectConfig, progress: Progress | None = None) -> CollectSummary:
    """Fill ``cfg.out`` up to ``cfg.episodes`` successful demonstrations.

    ``progress`` gets a ``collect <task>`` event (demos in the file) after every attempt. An
    output that holds something other than demonstrations is refused (``outputs.guard_output``).
    """
    guard_output(cfg.out, DEMOS)
    env_args = task_env_args(EnvConfig(cfg.task, actions=cfg.actions))
    with DemoWriter(cfg.out, env_args, valid_fraction=cfg.valid_fraction, mask_seed=cfg.seed,
                    keep_split=True) as writer:
        have, want = declared(writer.env_args).kind, declared(env_args).kind
        if have != want:
            raise ValueError(f"{cfg.out}: holds demos with {have} actions; adding {want} ones would mix the "
                             f"conventions (another --out, or --actions {have})")
        seeds_done = writer.demo_seeds()
        start = max(seeds_done) + 1 if seeds_done else cfg.seed
        summary = CollectSummary(cfg.out, writer.num_demos, 0, 0,
                                 resumed_from_seed=start if seeds_done else None)
        emit(progress, f"collect {cfg.task}", writer.num_demos, cfg.episodes, unit="demo")
        need = cfg.episodes - writer.num_demos
        if need <= 0:
            return summary
        for result in _results(cfg, range(start, start + cfg.attempt_budget)):
            summary.attempts += 1
            if result.success:
                writer.append(result.episode)
                summary.written += 1
            else:
                summary.failed_seeds.append(result.seed)
            summary.demos = writer.num_demos
            emit(progress, f"collect {cfg.task}", summary.demos, cfg.episodes,
                 f"attempts {summary.attempts}, failed {len(summary.failed_seeds)}", unit="demo")
            if summary.written >= need:
                break
    return summary
