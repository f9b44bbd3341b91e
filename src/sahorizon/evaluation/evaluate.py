"""Evaluate a policy checkpoint under a horizon rule over many seeded episodes, in parallel.

Results are appended to a JSON-lines file, one line per finished episode, so an interrupted
evaluation keeps what it finished and a re-run skips those seeds. Test seeds default to
``100000 +``, disjoint from demonstration seeds (collection starts at 0) and from the
checkpoint-selection seeds that training uses (``SELECTION_SEED_START``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sahorizon.evaluation.backends import LOCAL, Backend
from sahorizon.evaluation.jobs import EpisodeSpec, check_max_steps, run_specs
from sahorizon.evaluation.results import EpisodeRow, episode_log, unique
from sahorizon.model_dir import model_id
from sahorizon.outputs import ROWS, guard_output
from sahorizon.paths import project_path
from sahorizon.progress import Progress, emit
from sahorizon.rules import FixedSpec

TEST_SEED_START = 100_000
SELECTION_SEED_START = 200_000


@dataclass(frozen=True)
class EvalConfig:
    checkpoint: Path
    task: str
    exec_horizon: int
    episodes: int = 50
    seed_start: int = TEST_SEED_START
    workers: int = 1
    threads: int = 1  # torch threads per worker
    sampler: str | None = None  # None: the checkpoint's own (e.g. "ddim")
    num_inference_steps: int | None = None
    max_steps: int | None = None  # None: the task's episode limit (shorter only for smoke runs)
    backend: Backend = LOCAL  # where the episodes run (not part of the identity: rows are the same)

    def __post_init__(self) -> None:
        from sahorizon.tasks import get_task

        get_task(self.task)
        for name in ("exec_horizon", "episodes", "workers", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        check_max_steps(self.max_steps)
        if self.seed_start < 0:
            raise ValueError(f"seed_start must be non-negative, got {self.seed_start}")

    @property
    def seeds(self) -> range:
        return range(self.seed_start, self.seed_start + self.episodes)

    def identity(self) -> dict[str, Any]:
        """What must match for two result rows to belong to the same evaluation."""
        return {"checkpoint": project_path(self.checkpoint), "checkpoint_id": model_id(self.checkpoint),
                "task": self.task, "exec_horizon": self.exec_horizon, "sampler": self.sampler,
                "num_inference_steps": self.num_inference_steps,
                # only when set, so rows made before the option existed keep their identity
                **({"max_steps": self.max_steps} if self.max_steps is not None else {})}


@dataclass
class EvalSummary:
    episodes: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    mean_length: float
    samplings_per_episode: float
    mean_exec_horizon: float
    sample_ms_mean: float
    sample_ms_p95: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval for a success rate (sane at 0 % and 100 %, unlike Wald)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(results: list[EpisodeRow]) -> EvalSummary:
    n = len(results)
    succ = sum(bool(r.success) for r in results)
    sample_ms = [c.sample_seconds * 1e3 for r in results for c in r.chunks]
    horizons = [c.exec_horizon for r in results for c in r.chunks]
    return EvalSummary(
        episodes=n,
        successes=succ,
        success_rate=succ / n if n else float("nan"),
        ci95=wilson_interval(succ, n),
        mean_length=float(np.mean([r.length for r in results])) if n else float("nan"),
        samplings_per_episode=float(np.mean([r.num_samplings for r in results])) if n else float("nan"),
        mean_exec_horizon=float(np.mean(horizons)) if horizons else float("nan"),
        sample_ms_mean=float(np.mean(sample_ms)) if sample_ms else float("nan"),
        sample_ms_p95=float(np.percentile(sample_ms, 95)) if sample_ms else float("nan"),
    )


def read_results(path: Path, identity: dict[str, Any] | None = None) -> list[EpisodeRow]:
    """Result rows of ``path``; rows of another evaluation (different identity) are refused."""
    out = []
    for where, row in episode_log(path.parent, path.name).iter():
        if identity is not None and row.eval != identity:
            same_path = {k: v for k, v in (row.eval or {}).items() if k != "checkpoint_id"} == \
                {k: v for k, v in identity.items() if k != "checkpoint_id"}
            if same_path:
                raise ValueError(f"{where}: holds results of other weights in {identity['checkpoint']} (id "
                                 f"{(row.eval or {}).get('checkpoint_id')}, now {identity['checkpoint_id']}: retrained?); "
                                 f"use a new --out, or --overwrite to start over")
            raise ValueError(f"{where}: holds results of another evaluation ({row.eval}); use a new --out, "
                             f"or --overwrite to start over")
        out.append(row)
    return unique(out, str(path))


def eval_specs(cfg: EvalConfig, seeds: list[int]) -> list[EpisodeSpec]:
    base = EpisodeSpec(cfg.task, str(cfg.checkpoint), FixedSpec(cfg.exec_horizon),
                       sampler=cfg.sampler, num_inference_steps=cfg.num_inference_steps, max_steps=cfg.max_steps)
    return [base.with_seed(s) for s in seeds]


def evaluate(cfg: EvalConfig, out: Path, progress: Progress | None = None,
             overwrite: bool = False) -> tuple[EvalSummary, list[EpisodeRow]]:
    """Run the missing seeds of ``cfg`` and append them to ``out``; returns the summary of all.

    ``out`` holds this evaluation's rows only: rows of another evaluation (or of other weights at
    the same path) are refused, or with ``overwrite`` removed first. A second process writing the
    same ``out`` at once is refused. ``progress`` gets an ``eval`` event per finished episode.
    """
    rows = resume_rows(out, cfg.identity(), list(cfg.seeds),
                       lambda todo: run_specs(eval_specs(cfg, todo), cfg.workers, cfg.threads, cfg.backend), progress, overwrite)
    return summarize(rows), rows


def resume_rows(out: Path, identity: dict[str, Any], seeds: list[int],
                run: Callable[[list[int]], Iterable[EpisodeRow]], progress: Progress | None = None,
                overwrite: bool = False) -> list[EpisodeRow]:
    """The rows of ``seeds`` in ``out`` (sorted by seed), after ``run(missing seeds)`` made and appended
    the missing ones as they finished, under ``out``'s lock (``evaluate``'s rules for ``out``)."""
    guard_output(out, ROWS, overwrite=overwrite)
    log = episode_log(out.parent, out.name)
    with log.exclusive():
        try:
            done = read_results(out, identity)
        except ValueError:
            if not overwrite:
                raise
            log.remove()
            done = []
        wanted = set(seeds)
        rows = [r for r in done if r.seed in wanted]
        done_seeds = {r.seed for r in rows}
        todo = [s for s in seeds if s not in done_seeds]
        for row in run(todo) if todo else iter(()):
            row.eval = identity
            log.append(row)
            rows.append(row)
            wins = sum(r.success for r in rows)
            emit(progress, "eval", len(rows), len(wanted), f"success {wins}/{len(rows)}", unit="ep")
    rows.sort(key=lambda r: r.seed)
    return rows
