"""The closed-loop comparison of horizon rules (paper §V, Tables I–II), from one YAML config.

Sweep: {task} × {disturbance} × {rule} × {checkpoint} × {episodes}, where ``checkpoints`` of a
task are the best checkpoints of its training seeds. Rules, all through the chunk executor:

- ``fixed``: T_a = ``target_avg_horizon``;
- ``sa``: the paper's rule with a C_att calibrated per (task, disturbance, checkpoint, T_avg) on
  calibration seeds (:mod:`sahorizon.evaluation.calibrate`);
- ``random``: T_a drawn per chunk from the horizons the SA rule chose on the calibration episodes
  (same mean and spread; only *where* the short chunks fall differs).

``pareto`` adds fixed cells at other T_a and SA cells at other T_avg (success vs samplings).

Files in ``out``: ``calibration.jsonl`` (one line per calibrated cell), ``results.jsonl`` (one
line per episode, with its cell and full spec), then ``table.md``, ``table.csv`` and ``plots/``.
Both JSON-lines files are appended as work finishes, so an interrupted run resumes where it
stopped and never repeats an episode.

Example config (``benchmarks/lift_can.yaml`` is the README's)::

    out: runs/bench/lift_can
    target_avg_horizon: 16
    episodes: 50
    rules: [fixed, sa, random]
    disturbances: {none: {kind: none}, moving: {kind: moving, speed: 0.05}}
    tasks:
      lift: {forecaster: runs/lift_forecaster, checkpoints: [runs/lift_ddim_s0/best, runs/lift_ddim_s1/best]}
"""

from __future__ import annotations

import json
import multiprocessing as mp
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from sahorizon.envs.disturbance import DisturbanceConfig
from sahorizon.evaluation.calibrate import (PROTOCOLS, Calibration, CalibrationConfig, calibrate,
                                            calibrate_per_episode)
from sahorizon.evaluation.evaluate import TEST_SEED_START
from sahorizon.evaluation.jobs import RULE_NAMES, EpisodeSpec, append_jsonl, read_jsonl, run_specs


@dataclass(frozen=True)
class TaskEntry:
    checkpoints: tuple[str, ...]
    forecaster: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "checkpoints", tuple(str(c) for c in self.checkpoints))
        if not self.checkpoints:
            raise ValueError("a task needs at least one checkpoint")


@dataclass(frozen=True)
class BenchmarkConfig:
    out: str
    tasks: dict[str, TaskEntry]
    disturbances: dict[str, DisturbanceConfig] = field(default_factory=lambda: {"none": DisturbanceConfig()})
    rules: tuple[str, ...] = RULE_NAMES
    target_avg_horizon: int = 16
    episodes: int = 50
    seed_start: int = TEST_SEED_START
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    protocol: str = "global"
    pareto_exec_horizons: tuple[int, ...] = ()
    pareto_target_avg_horizons: tuple[int, ...] = ()
    gamma: float = 0.5
    t_min: int = 1
    workers: int = 1
    threads: int = 1
    max_steps: int | None = None  # None: each task's episode limit (shorter only for smoke runs)

    def __post_init__(self) -> None:
        from sahorizon.envs.tasks import get_task

        for task, entry in self.tasks.items():
            get_task(task)
            if ("sa" in self.rules or "random" in self.rules or self.pareto_target_avg_horizons) and not entry.forecaster:
                raise ValueError(f"task {task!r}: the sa and random rules need a forecaster")
        bad = [r for r in self.rules if r not in RULE_NAMES]
        if bad:
            raise ValueError(f"unknown rules {bad}; known: {', '.join(RULE_NAMES)}")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}")
        if self.episodes < 1 or self.workers < 1 or self.threads < 1 or self.target_avg_horizon < 1:
            raise ValueError("episodes, workers, threads and target_avg_horizon must be >= 1")
        overlap = set(self.seeds) & set(self.calibration.seeds)
        if overlap:
            raise ValueError(f"test and calibration seeds overlap (e.g. {min(overlap)}); keep them apart")

    @property
    def seeds(self) -> range:
        return range(self.seed_start, self.seed_start + self.episodes)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BenchmarkConfig:
        data = dict(data)
        known = set(cls.__dataclass_fields__) | {"pareto", "name"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown benchmark settings {sorted(unknown)}; known: {sorted(known)}")
        data.pop("name", None)
        tasks = {}
        for task, entry in (data.pop("tasks", None) or {}).items():
            if not isinstance(entry, dict) or "checkpoints" not in entry:
                raise ValueError(f"tasks.{task} must map to {{checkpoints: [...], forecaster: ...}}")
            tasks[task] = TaskEntry(tuple(entry["checkpoints"]), entry.get("forecaster"))
        if not tasks:
            raise ValueError("the config lists no tasks")
        data["tasks"] = tasks
        if "disturbances" in data:
            data["disturbances"] = {name: DisturbanceConfig.from_dict(d or {}) for name, d in data["disturbances"].items()}
        if "calibration" in data:
            data["calibration"] = CalibrationConfig(**{"target_avg_horizon": data.get("target_avg_horizon", 16),
                                                       **data["calibration"]})
        else:
            data["calibration"] = CalibrationConfig(target_avg_horizon=data.get("target_avg_horizon", 16))
        pareto = data.pop("pareto", None) or {}
        data["pareto_exec_horizons"] = tuple(pareto.get("exec_horizons", ()))
        data["pareto_target_avg_horizons"] = tuple(pareto.get("target_avg_horizons", ()))
        if "rules" in data:
            data["rules"] = tuple(data["rules"])
        return cls(**data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> BenchmarkConfig:
        import yaml

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"benchmark config {path} does not exist")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as err:
            raise ValueError(f"{path}: not valid YAML ({err})") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping at the top level")
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError, KeyError) as err:
            raise ValueError(f"{path}: {err}") from None

    def only(self, tasks: list[str] | None = None, checkpoints: list[str] | None = None) -> BenchmarkConfig:
        """The same sweep restricted to some of its tasks and/or checkpoints (e.g. to add a training seed
        without touching the others); every name must be in the config."""
        missing = [t for t in tasks or () if t not in self.tasks]
        if missing:
            raise ValueError(f"tasks {missing} are not in the config ({', '.join(self.tasks)})")
        known = {c for entry in self.tasks.values() for c in entry.checkpoints}
        missing = [c for c in checkpoints or () if c not in known]
        if missing:
            raise ValueError(f"checkpoints {missing} are not in the config ({', '.join(sorted(known))})")
        kept = {}
        for task, entry in self.tasks.items():
            if tasks and task not in tasks:
                continue
            ckpts = tuple(c for c in entry.checkpoints if not checkpoints or c in checkpoints)
            if ckpts:
                kept[task] = replace(entry, checkpoints=ckpts)
        if not kept:
            raise ValueError(f"no checkpoint of tasks {list(tasks or self.tasks)} is among {list(checkpoints or ())}")
        return replace(self, tasks=kept)


@dataclass(frozen=True)
class Cell:
    """One table cell before seeds: ``horizon`` is T_a for fixed, T_avg for sa and random."""

    task: str
    disturbance: str
    rule: str
    horizon: int
    checkpoint: str

    def key(self) -> dict[str, Any]:
        return {"task": self.task, "disturbance": self.disturbance, "rule": self.rule,
                "horizon": self.horizon, "checkpoint": self.checkpoint}


def cells(cfg: BenchmarkConfig) -> list[Cell]:
    out = []
    for task, entry in cfg.tasks.items():
        for dist in cfg.disturbances:
            for ckpt in entry.checkpoints:
                for rule in cfg.rules:
                    out.append(Cell(task, dist, rule, cfg.target_avg_horizon, ckpt))
                for t_a in cfg.pareto_exec_horizons:
                    if t_a != cfg.target_avg_horizon or "fixed" not in cfg.rules:
                        out.append(Cell(task, dist, "fixed", t_a, ckpt))
                for t_avg in cfg.pareto_target_avg_horizons:
                    if t_avg != cfg.target_avg_horizon or "sa" not in cfg.rules:
                        out.append(Cell(task, dist, "sa", t_avg, ckpt))
    return out


def _calibration_key(cell: Cell) -> dict[str, Any]:
    return {"task": cell.task, "disturbance": cell.disturbance, "checkpoint": cell.checkpoint,
            "target_avg_horizon": cell.horizon}


def _base_spec(cfg: BenchmarkConfig, cell: Cell) -> EpisodeSpec:
    return EpisodeSpec(cell.task, cell.checkpoint, "sa" if cell.rule != "fixed" else "fixed",
                       exec_horizon=cell.horizon if cell.rule == "fixed" else None,
                       forecaster=cfg.tasks[cell.task].forecaster if cell.rule != "fixed" else None,
                       c_att=0.0 if cell.rule != "fixed" else None, gamma=cfg.gamma, t_min=cfg.t_min,
                       disturbance=cfg.disturbances[cell.disturbance], max_steps=cfg.max_steps)


Progress = Callable[[str, int, int], None]


def run_calibrations(cfg: BenchmarkConfig, progress: Progress | None = None) -> dict[str, Calibration]:
    """C_att for every SA-like cell (global protocol); cached in ``calibration.jsonl``."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "calibration.jsonl"
    done = {json.dumps(r["key"], sort_keys=True): Calibration.from_dict(r["calibration"]) for r in read_jsonl(path)}
    wanted: dict[str, Cell] = {}  # one calibration per key; sa and random cells of a key share it
    for cell in cells(cfg):
        if cell.rule in ("sa", "random"):
            wanted.setdefault(json.dumps(_calibration_key(cell), sort_keys=True), cell)
    for i, (key, cell) in enumerate(wanted.items()):
        if key in done:
            continue
        name = f"calibrate {cell.task}/{cell.disturbance}/T_avg {cell.horizon}"
        if progress:
            progress(name, i, len(wanted))
        cal_cfg = replace(cfg.calibration, target_avg_horizon=float(cell.horizon))
        known = [c for k, c in done.items() if json.loads(k)["task"] == cell.task
                 and json.loads(k)["checkpoint"] == cell.checkpoint and c.c_att > 0]
        if known:  # same forecaster: start near a threshold already found (scaled by T_avg) rather than at 1
            cal_cfg = replace(cal_cfg, initial_c_att=known[-1].c_att * cell.horizon / known[-1].target_avg_horizon)
        tried = None if progress is None else (
            lambda c, m, name=name, i=i: progress(f"{name}: C_att {c:.4g} -> mean T_a {m:.2f}", i, len(wanted)))
        result = calibrate(_base_spec(cfg, cell), cal_cfg, cfg.workers, cfg.threads, tried)
        append_jsonl(path, {"key": _calibration_key(cell), "calibration": result.to_dict()})
        done[key] = result
    return done


def episode_specs(cfg: BenchmarkConfig, calibrations: dict[str, Calibration]) -> list[tuple[Cell, EpisodeSpec]]:
    out = []
    for cell in cells(cfg):
        spec = _base_spec(cfg, cell)
        if cell.rule != "fixed":
            cal = calibrations[json.dumps(_calibration_key(cell), sort_keys=True)]
            spec = replace(spec, c_att=cal.c_att) if cell.rule == "sa" else replace(
                spec, rule="random", forecaster=None, c_att=None, random_values=tuple(cal.horizons))
        out.extend((cell, spec.with_seed(s)) for s in cfg.seeds)
    return out


def check_inputs(cfg: BenchmarkConfig) -> None:
    """Every checkpoint and forecaster folder the sweep needs exists (before hours of work start)."""
    for task, entry in cfg.tasks.items():
        folders = [("checkpoint", c) for c in entry.checkpoints]
        if any(r != "fixed" for r in cfg.rules) or cfg.pareto_target_avg_horizons:
            folders.append(("forecaster", entry.forecaster))  # the config already checked it is named
        for kind, folder in folders:
            if not (Path(folder) / "config.json").is_file():
                raise FileNotFoundError(f"tasks.{task}: {kind} {folder} has no config.json (train it first)")


def _per_episode_job(args: tuple[EpisodeSpec, CalibrationConfig, int]) -> dict[str, Any]:
    spec, cal_cfg, threads = args
    return calibrate_per_episode(spec, [spec.seed], cal_cfg, threads)[0]


def run_benchmark(cfg: BenchmarkConfig, progress: Progress | None = None) -> Path:
    """Calibrate, run every missing episode, then write the tables and plots; returns ``out``."""
    from sahorizon.evaluation.report import write_report

    check_inputs(cfg)
    out = Path(cfg.out)
    calibrations = run_calibrations(cfg, progress)
    results = out / "results.jsonl"
    done = {(json.dumps(r["cell"], sort_keys=True), r["seed"]) for r in read_jsonl(results)}
    todo = [(cell, spec) for cell, spec in episode_specs(cfg, calibrations)
            if (json.dumps(_cell_record(cfg, cell), sort_keys=True), spec.seed) not in done]
    by_identity = {(json.dumps(spec.identity(), sort_keys=True), spec.seed): cell for cell, spec in todo}
    per_episode = [(c, s) for c, s in todo if cfg.protocol == "per-episode" and c.rule == "sa"]
    regular = [(c, s) for c, s in todo if (c, s) not in per_episode]
    total, finished = len(todo), 0
    for row in run_specs([s for _, s in regular], cfg.workers, cfg.threads):
        cell = by_identity[(json.dumps(row["spec"], sort_keys=True), row["seed"])]
        append_jsonl(results, {"cell": _cell_record(cfg, cell), **row})
        finished += 1
        if progress:
            progress("episodes", finished, total)
    if per_episode:
        cal = replace(cfg.calibration, episodes=1)
        jobs = [(replace(s, c_att=1.0), replace(cal, target_avg_horizon=float(c.horizon)), cfg.threads)
                for c, s in per_episode]
        pool = mp.get_context("spawn").Pool(cfg.workers)
        try:
            for (cell, _), row in zip(per_episode, pool.imap(_per_episode_job, jobs)):
                append_jsonl(results, {"cell": _cell_record(cfg, cell), **row})
                finished += 1
                if progress:
                    progress("episodes (per-episode calibration)", finished, total)
        finally:
            pool.terminate()
            pool.join()
    write_report(cfg, read_jsonl(results), read_jsonl(out / "calibration.jsonl"))
    return out


def _cell_record(cfg: BenchmarkConfig, cell: Cell) -> dict[str, Any]:
    protocol = cfg.protocol if cell.rule == "sa" else "global"
    return {**cell.key(), "protocol": protocol, "disturbance_config": cfg.disturbances[cell.disturbance].to_dict()}
