"""The closed-loop comparison of horizon rules (paper §V, Tables I–II), from one YAML config.

Sweep: {task} × {disturbance} × {coherence} × {rule} × {checkpoint} × {episodes}, where
``checkpoints`` of a task are the best checkpoints of its training seeds and ``coherence`` names
executor options (:mod:`sahorizon.coherence`; default ``{none: {mode: none}}``). ``rules`` are names in
:data:`sahorizon.rules.RULES`, all through the chunk executor, for example:

- ``fixed``: T_a = ``target_avg_horizon``;
- ``sa``: the paper's rule with a C_att calibrated per (task, disturbance, checkpoint, T_avg) on
  calibration seeds (:mod:`sahorizon.evaluation.calibrate`); every rule with a threshold is
  calibrated the same way;
- ``random``: T_a drawn per chunk from the horizons the SA rule chose on the calibration episodes
  (same mean and spread; only *where* the short chunks fall differs).

A rule's spec is made by its ``for_cell`` from the task's ``forecaster``, ``gamma``, ``t_min`` and
the config's ``rule_options.<rule>``.

``pareto`` adds fixed cells at other T_a and SA cells at other T_avg (success vs samplings).

``headline`` gives every rule at T_avg in some disturbances more test seeds (the same for all),
for a paired comparison powered to a wanted half-width.

``calibration.off_target_episodes`` n > 0: once every episode has run, a calibrated cell whose test
episodes averaged a T_a outside T_avg ± 0.5 (its threshold did not carry over from the calibration
seeds) is recalibrated on n more calibration seeds, starting at its threshold, and its episodes are
run again (the old rows stay in the file, superseded); once per cell, so one still off target is
reported as such.

Files in ``out``: ``calibration.jsonl`` (a :class:`~sahorizon.evaluation.results.CalibrationRow`
per calibration, the latest of a key counting), ``calibration_episodes.jsonl`` (every calibration
episode, so an interrupted calibration resumes), ``results.jsonl`` (an :class:`~sahorizon.evaluation.results.EpisodeRow` per
episode, with its cell and full spec; rolled into ``results.NNNN.jsonl.xz`` when large), then
``table.md``, ``table.csv`` and ``plots/``. Both row files are appended as work finishes, so an
interrupted run resumes where it stopped and never repeats an episode; with ``out:
results/<name>`` the rows can be committed as they come and the run resumes from them.

Example config (``benchmarks/lift_can.yaml`` is the README's)::

    out: runs/bench/lift_can
    target_avg_horizon: 16
    episodes: 50
    rules: [fixed, sa, random]
    disturbances: {none: {kind: none}, moving: {kind: moving, speed: 0.05}}
    tasks:
      lift: {forecaster: runs/lift_forecaster, checkpoints: [runs/lift_ddim_s0/best, runs/lift_ddim_s1/best]}

``workers`` × ``threads``: the processes episodes run on; ``backend: ray`` (or ``{kind: ray,
address: HOST:PORT}``) runs them as tasks on a Ray cluster instead (:mod:`.backends`); the rows
are the same on either.

A task entry may add ``sampler`` and ``num_inference_steps`` to sample its checkpoints otherwise
than their own default (``{sampler: cp, num_inference_steps: 3}``: CP-3 from a consistency
checkpoint that samples CP-1 by default); the rows' ``spec`` records them.
"""

from __future__ import annotations

import json
import os
import warnings
from collections import defaultdict
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from sahorizon.coherence import CoherenceConfig
from sahorizon.config import check_fields, check_types, did_you_mean
from sahorizon.envs.disturbance import DisturbanceConfig
from sahorizon.evaluation.calibrate import (NEVER, PROTOCOLS, CalibrationConfig, calibrate, calibrate_per_episode,
                                            calibration_key, current_rows, latest)
from sahorizon.evaluation.evaluate import TEST_SEED_START
from sahorizon.evaluation.backends import LOCAL, Backend
from sahorizon.evaluation.jobs import EpisodeSpec, run_specs
from sahorizon.evaluation.results import (Calibration, CalibrationKey, CalibrationRow, CellKey, EpisodeRow, RowLog,
                                          calibration_log, episode_log)
from sahorizon.model_dir import write_text_atomic
from sahorizon.outputs import BENCHMARK, guard_output
from sahorizon.paths import project_path
from sahorizon.progress import Progress, emit
from sahorizon.rules import RULES, RuleSpec, get_rule, rule_from_dict

DEFAULT_RULES = ("fixed", "sa", "random")
CONFIG_FILE = "config.yaml"


@dataclass(frozen=True)
class TaskEntry:
    """A task's policies and models: ``forecaster`` for SA, ``forecasters`` by rule name for the
    variants of a rule that read other models (``{"sa:policy": <folder>}``); ``sampler`` and
    ``num_inference_steps`` override the checkpoints' own (e.g. ``cp`` with 3 steps for CP-3)."""

    checkpoints: tuple[str, ...]
    forecaster: str | None = None
    forecasters: dict[str, str] = field(default_factory=dict)
    sampler: str | None = None
    num_inference_steps: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "checkpoints", tuple(str(c) for c in self.checkpoints))
        object.__setattr__(self, "forecasters", {str(k): str(v) for k, v in dict(self.forecasters).items()})
        if not self.checkpoints:
            raise ValueError("a task needs at least one checkpoint")
        if self.num_inference_steps is not None and self.num_inference_steps < 1:
            raise ValueError(f"num_inference_steps must be >= 1, got {self.num_inference_steps}")

    def __hash__(self) -> int:
        return hash((self.checkpoints, self.forecaster, tuple(sorted(self.forecasters.items())), self.sampler,
                     self.num_inference_steps))

    def sampling(self) -> dict[str, Any]:
        """The sampler overrides that are set, as the config file spells them."""
        return {k: v for k, v in (("sampler", self.sampler), ("num_inference_steps", self.num_inference_steps))
                if v is not None}


MODEL_OPTIONS = ("vae",)  # rule options that name a model folder (the SA rule's frame VAE)


def _resolve_paths(data: dict[str, Any], base: Path) -> dict[str, Any]:
    """``out``, the checkpoints, forecasters and model-folder rule options (``MODEL_OPTIONS``) of a
    config file, relative to the file's folder (so a config means the same from any working
    directory), as project paths."""
    def here(p: Any) -> Any:
        return project_path(os.path.normpath(base / p)) if isinstance(p, str) and p and not Path(p).is_absolute() else p

    data = dict(data)
    if "out" in data:
        data["out"] = here(data["out"])
    if isinstance(data.get("rule_options"), dict):
        data["rule_options"] = {rule: {k: here(v) if k in MODEL_OPTIONS else v for k, v in opts.items()}
                                if isinstance(opts, dict) else opts for rule, opts in data["rule_options"].items()}
    if isinstance(data.get("tasks"), dict):
        tasks = {}
        for name, entry in data["tasks"].items():
            if isinstance(entry, dict):
                entry = dict(entry)
                if isinstance(entry.get("checkpoints"), list):
                    entry["checkpoints"] = [here(c) for c in entry["checkpoints"]]
                if "forecaster" in entry:
                    entry["forecaster"] = here(entry["forecaster"])
                if isinstance(entry.get("forecasters"), dict):
                    entry["forecasters"] = {rule: here(p) for rule, p in entry["forecasters"].items()}
            tasks[name] = entry
        data["tasks"] = tasks
    return data


@dataclass(frozen=True)
class BenchmarkConfig:
    out: str
    tasks: dict[str, TaskEntry]
    disturbances: dict[str, DisturbanceConfig] = field(default_factory=lambda: {"none": DisturbanceConfig()})
    coherence: dict[str, CoherenceConfig] = field(default_factory=lambda: {"none": CoherenceConfig()})
    rules: tuple[str, ...] = DEFAULT_RULES  # names in sahorizon.rules.RULES
    rule_options: dict[str, dict[str, Any]] = field(default_factory=dict)  # per rule, e.g. {sa: {gamma: 0.5}}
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
    backend: Backend = LOCAL  # where episodes run (YAML: local, ray or {kind: ray, address: HOST:PORT})
    max_steps: int | None = None  # None: each task's episode limit (shorter only for smoke runs)
    # the headline pairs (every rule at T_avg, in these disturbances) get more test episodes, the same
    # seeds for every rule, so their paired half-width reaches the one wanted (stats.episodes_for_half_width)
    headline_episodes: int = 0
    headline_disturbances: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        from sahorizon.tasks import get_task

        needed = list(self.rules) + [get_rule(r).matched_to for r in self.rules if get_rule(r).matched_to]
        needed += ["sa"] if self.pareto_target_avg_horizons else []
        unknown = [r for r in self.rule_options if r not in self.rules]
        if unknown:
            raise ValueError(f"rule_options name rules {unknown} that the config does not run ({', '.join(self.rules)})")
        for rule, options in self.rule_options.items():  # settings are the spec's fields
            check_fields(get_rule(rule), options, f"rule_options.{rule}.")
        for task in self.tasks:
            get_task(task)
            for rule in dict.fromkeys(needed):  # each rule's spec can be made here (e.g. sa needs a forecaster)
                try:
                    self.cell_rule(task, rule, self.target_avg_horizon)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"task {task!r}: {err}") from None
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}")
        if self.episodes < 1 or self.workers < 1 or self.threads < 1 or self.target_avg_horizon < 1:
            raise ValueError("episodes, workers, threads and target_avg_horizon must be >= 1")
        missing = [d for d in self.headline_disturbances if d not in self.disturbances]
        if missing:
            raise ValueError(f"headline.disturbances {missing} are not in the config ({', '.join(self.disturbances)})")
        if self.headline_disturbances and self.headline_episodes < self.episodes:
            raise ValueError(f"headline.episodes ({self.headline_episodes}) must be at least episodes ({self.episodes})")
        overlap = set(self.seeds) & set(self.calibration.widened.seeds)
        if overlap:
            raise ValueError(f"test and calibration seeds overlap (e.g. {min(overlap)}); keep them apart")

    @property
    def seeds(self) -> range:
        """Every test seed a cell may run (a headline cell's are the longest list)."""
        return range(self.seed_start, self.seed_start + max(self.episodes, self.headline_episodes))

    def cell_seeds(self, cell: CellKey) -> range:
        """A cell's test seeds: ``headline_episodes`` of them for a rule at T_avg in a headline disturbance
        (fixed at T_avg, the rules' partner, included), ``episodes`` for the rest."""
        headline = cell.disturbance in self.headline_disturbances and cell.horizon == self.target_avg_horizon \
            and cell.rule in self.rules
        return range(self.seed_start, self.seed_start + (self.headline_episodes if headline else self.episodes))

    def rule_settings(self, task: str, rule: str) -> dict[str, Any]:
        """What a rule's spec is made from: the task's forecaster (its ``forecasters[rule]`` for a
        variant that has one), γ, T_min, then ``rule_options`` (a variant ``sa:x`` has its own)."""
        entry = self.tasks[task]
        return {"forecaster": entry.forecasters.get(rule, entry.forecaster), "gamma": self.gamma, "t_min": self.t_min,
                **self.rule_options.get(rule, {})}

    def cell_rule(self, task: str, rule: str, horizon: int) -> RuleSpec:
        """The (uncalibrated) spec of ``rule`` in a cell of ``task`` at ``horizon``."""
        return get_rule(rule).for_cell(horizon, self.rule_settings(task, rule))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BenchmarkConfig:
        data = dict(data)
        known = (set(cls.__dataclass_fields__) - {"headline_episodes", "headline_disturbances"}) | \
            {"pareto", "headline", "name"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown benchmark settings {sorted(unknown)}; known: {sorted(known)}")
        data.pop("name", None)
        check_types(cls, {k: v for k, v in data.items()
                          if k not in ("tasks", "disturbances", "coherence", "calibration", "rules", "backend")})
        if "backend" in data:
            data["backend"] = Backend.parse(data["backend"])
        tasks = {}
        raw_tasks = data.pop("tasks", None) or {}
        if not isinstance(raw_tasks, dict):
            raise ValueError(f"tasks: expected a mapping of task names, got {raw_tasks!r}")
        for task, entry in raw_tasks.items():
            if not isinstance(entry, dict) or "checkpoints" not in entry:
                raise ValueError(f"tasks.{task} must map to {{checkpoints: [...], forecaster: ...}}")
            check_fields(TaskEntry, entry, f"tasks.{task}.")
            check_types(TaskEntry, entry, f"tasks.{task}.")
            forecasters = entry.get("forecasters") or {}
            if not isinstance(forecasters, dict) or not all(isinstance(v, str) for v in forecasters.values()):
                raise ValueError(f"tasks.{task}.forecasters must map rule names to model folders, got {forecasters!r}")
            tasks[task] = TaskEntry(tuple(entry["checkpoints"]), entry.get("forecaster"), forecasters,
                                    entry.get("sampler"), entry.get("num_inference_steps"))
        if not tasks:
            raise ValueError("the config lists no tasks")
        data["tasks"] = tasks
        if "disturbances" in data:
            if not isinstance(data["disturbances"], dict):
                raise ValueError(f"disturbances: expected a mapping of names to settings, got {data['disturbances']!r}")
            for name, d in data["disturbances"].items():
                check_types(DisturbanceConfig, d or {}, f"disturbances.{name}.")
            data["disturbances"] = {name: DisturbanceConfig.from_dict(d or {}) for name, d in data["disturbances"].items()}
        if "coherence" in data:
            if not isinstance(data["coherence"], dict) or not data["coherence"]:
                raise ValueError(f"coherence: expected a mapping of names to settings, got {data['coherence']!r}")
            for name, c in data["coherence"].items():
                check_types(CoherenceConfig, c or {}, f"coherence.{name}.")
                try:
                    data["coherence"][name] = CoherenceConfig.from_dict(c or {})
                except (TypeError, ValueError) as err:
                    raise ValueError(f"coherence.{name}: {err}") from None
        if "calibration" in data:
            if not isinstance(data["calibration"], dict):
                raise ValueError(f"calibration: expected a mapping of settings, got {data['calibration']!r}")
            check_fields(CalibrationConfig, data["calibration"], "calibration.")
            check_types(CalibrationConfig, data["calibration"], "calibration.")
            data["calibration"] = CalibrationConfig(**{"target_avg_horizon": data.get("target_avg_horizon", 16),
                                                       **data["calibration"]})
        else:
            data["calibration"] = CalibrationConfig(target_avg_horizon=data.get("target_avg_horizon", 16))
        pareto = data.pop("pareto", None) or {}
        for key, value in pareto.items():
            if key not in ("exec_horizons", "target_avg_horizons"):
                raise ValueError(f"pareto: unknown setting {key!r}{did_you_mean(key, ('exec_horizons', 'target_avg_horizons'))}")
            if not isinstance(value, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
                raise ValueError(f"pareto.{key}: expected a list of whole numbers, got {value!r}")
        data["pareto_exec_horizons"] = tuple(pareto.get("exec_horizons", ()))
        data["pareto_target_avg_horizons"] = tuple(pareto.get("target_avg_horizons", ()))
        headline = data.pop("headline", None) or {}
        if not isinstance(headline, dict):
            raise ValueError(f"headline: expected {{episodes: N, disturbances: [...]}}, got {headline!r}")
        for key in headline:
            if key not in ("episodes", "disturbances"):
                raise ValueError(f"headline: unknown setting {key!r}{did_you_mean(key, ('episodes', 'disturbances'))}")
        if headline:
            episodes, names = headline.get("episodes"), headline.get("disturbances")
            if not isinstance(episodes, int) or isinstance(episodes, bool):
                raise ValueError(f"headline.episodes: expected a whole number, got {episodes!r}")
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise ValueError(f"headline.disturbances: expected a list of disturbance names, got {names!r}")
            data["headline_episodes"], data["headline_disturbances"] = episodes, tuple(names)
        if "rules" in data:
            if not isinstance(data["rules"], list) or not all(isinstance(r, str) for r in data["rules"]):
                raise ValueError(f"rules must be a list of rule names ({', '.join(RULES)}), got {data['rules']!r}")
            data["rules"] = tuple(data["rules"])
        if "rule_options" in data:
            options = data["rule_options"]
            if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
                raise ValueError(f"rule_options must map rule names to settings, got {options!r}")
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
            return cls.from_dict(_resolve_paths(data, path.resolve().parent))
        except (TypeError, ValueError, KeyError) as err:
            raise ValueError(f"{path}: {err}") from None

    def to_dict(self, relative_to: str | Path | None = None) -> dict[str, Any]:
        """The YAML mapping ``from_dict`` reads; with ``relative_to`` (a folder) its paths are written
        relative to that folder, as ``from_yaml`` reads a file there (``config.yaml`` beside the rows)."""
        def rel(p: str | None) -> str | None:
            if p is None or relative_to is None or Path(p).is_absolute():
                return p
            return os.path.relpath(p, relative_to)

        cal = asdict(self.calibration)
        cal.pop("target_avg_horizon")  # the top-level one, per cell
        return {"out": rel(self.out), "target_avg_horizon": self.target_avg_horizon, "episodes": self.episodes,
                "seed_start": self.seed_start, "rules": list(self.rules),
                "rule_options": {rule: {k: rel(v) if k in MODEL_OPTIONS and v else v for k, v in opts.items()}
                                 for rule, opts in self.rule_options.items()},
                "calibration": cal, "protocol": self.protocol, "gamma": self.gamma, "t_min": self.t_min,
                "pareto": {"exec_horizons": list(self.pareto_exec_horizons),
                           "target_avg_horizons": list(self.pareto_target_avg_horizons)},
                **({"headline": {"episodes": self.headline_episodes, "disturbances": list(self.headline_disturbances)}}
                   if self.headline_disturbances else {}),
                "workers": self.workers, "threads": self.threads, "backend": self.backend.to_dict(),
                "max_steps": self.max_steps,
                "disturbances": {name: d.to_dict() for name, d in self.disturbances.items()},
                "coherence": {name: c.to_dict() for name, c in self.coherence.items()},
                "tasks": {name: {"checkpoints": [rel(c) for c in e.checkpoints], "forecaster": rel(e.forecaster),
                                 **({"forecasters": {r: rel(p) for r, p in e.forecasters.items()}} if e.forecasters else {}),
                                 **e.sampling()}
                          for name, e in self.tasks.items()}}

    def only(self, tasks: list[str] | None = None, checkpoints: list[str] | None = None,
             disturbances: list[str] | None = None, rules: list[str] | None = None) -> BenchmarkConfig:
        """The same sweep restricted to some of its tasks, checkpoints, disturbances and/or rules (e.g.
        to add a training seed without touching the others, or to run the disturbed cells or the fixed
        horizons first); every name must be in the config. A checkpoint is named as the config
        resolved it or as a path from the working directory. The ``pareto`` cells stay with ``fixed``
        (other T_a) and ``sa`` (other T_avg); a matched rule needs the rule it copies."""
        narrowed = self._only_rules(rules) if rules else self
        return narrowed._only_cells(tasks, checkpoints, disturbances)

    def _only_rules(self, rules: list[str]) -> BenchmarkConfig:
        missing = [r for r in rules if r not in self.rules]
        if missing:
            raise ValueError(f"rules {missing} are not in the config ({', '.join(self.rules)})")
        for rule in rules:
            source = get_rule(rule).matched_to
            if source and source not in rules:
                raise ValueError(f"rule {rule!r} copies the horizons of {source!r}: name {source!r} too")
        return replace(self, rules=tuple(r for r in self.rules if r in rules),
                       rule_options={k: v for k, v in self.rule_options.items() if k in rules},
                       pareto_exec_horizons=self.pareto_exec_horizons if "fixed" in rules else (),
                       pareto_target_avg_horizons=self.pareto_target_avg_horizons if "sa" in rules else ())

    def _only_cells(self, tasks: list[str] | None, checkpoints: list[str] | None,
                    disturbances: list[str] | None) -> BenchmarkConfig:
        missing = [d for d in disturbances or () if d not in self.disturbances]
        if missing:
            raise ValueError(f"disturbances {missing} are not in the config ({', '.join(self.disturbances)})")
        narrowed = replace(self, disturbances={k: v for k, v in self.disturbances.items() if k in disturbances},
                           headline_disturbances=tuple(d for d in self.headline_disturbances if d in disturbances)) \
            if disturbances else self
        return narrowed._only_models(tasks, checkpoints) if tasks or checkpoints else narrowed

    def _only_models(self, tasks: list[str] | None, checkpoints: list[str] | None) -> BenchmarkConfig:
        known_paths = {project_path(c): c for entry in self.tasks.values() for c in entry.checkpoints}
        checkpoints = [known_paths.get(project_path(c), c) for c in checkpoints] if checkpoints else checkpoints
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


def cells(cfg: BenchmarkConfig) -> list[CellKey]:
    out = []
    for task, entry in cfg.tasks.items():
        for dist, dist_cfg in cfg.disturbances.items():
            def cell(rule: str, horizon: int) -> CellKey:
                protocol = cfg.protocol if get_rule(rule).calibration == "threshold" else "global"
                return CellKey(task, dist, rule, horizon, ckpt, protocol, dist_cfg.to_dict(), coherence)

            for coherence, ckpt in ((c, k) for c in cfg.coherence for k in entry.checkpoints):
                for rule in cfg.rules:
                    out.append(cell(rule, cfg.target_avg_horizon))
                for t_a in cfg.pareto_exec_horizons:
                    if t_a != cfg.target_avg_horizon or "fixed" not in cfg.rules:
                        out.append(cell("fixed", t_a))
                for t_avg in cfg.pareto_target_avg_horizons:
                    if t_avg != cfg.target_avg_horizon or "sa" not in cfg.rules:
                        out.append(cell("sa", t_avg))
    return out


def _base_spec(cfg: BenchmarkConfig, cell: CellKey, rule: str | None = None) -> EpisodeSpec:
    return EpisodeSpec(cell.task, cell.checkpoint, cfg.cell_rule(cell.task, rule or cell.rule, cell.horizon),
                       disturbance=cfg.disturbances[cell.disturbance], max_steps=cfg.max_steps,
                       coherence=cfg.coherence[cell.coherence], **cfg.tasks[cell.task].sampling())


CALIBRATION_EPISODES = "calibration_episodes.jsonl"  # every calibration try's episodes, so a killed run resumes


def run_calibrations(cfg: BenchmarkConfig, progress: Progress | None = None,
                     widen: frozenset[str] = frozenset()) -> dict[str, Calibration]:
    """The threshold of every calibrated cell (global protocol), by ``CalibrationKey.key()``;
    cached in ``calibration.jsonl``. A cached calibration measured on other seeds than the config's
    calibration now names (e.g. ``confirm_episodes`` raised), of a rule whose settings have changed
    since (``rule_options``), or whose mean T_a misses a tolerance tightened since, is redone,
    starting at its threshold; the new row is appended and the cell's rows made before stop counting
    (``current_rows``). The keys in ``widen`` (cells that missed their target on the test seeds,
    :func:`off_target_keys`) are recalibrated on ``calibration.widened``'s seeds, and a calibration on
    those seeds is current as well."""
    log = calibration_log(cfg.out)
    rows = latest(log.read())
    done = {k: (row.key, row.calibration) for k, row in rows.items()}
    seeds, wide = list(cfg.calibration.seeds), list(cfg.calibration.widened.seeds)
    wanted: dict[str, tuple[CalibrationKey, CellKey]] = {}  # one per key; matched cells share it
    for cell in cells(cfg):
        key = calibration_key(cell)
        if key is not None:
            wanted.setdefault(key.key(), (key, cell))
    for i, (name_key, (key, cell)) in enumerate(wanted.items()):
        spec = _base_spec(cfg, cell, key.rule)
        stale = done.get(name_key, (None, None))[1]
        stored = rows[name_key].spec.get("rule") if name_key in rows else None
        same_rule = stored is None or rule_from_dict(stored) == spec.rule
        # one that met a looser tolerance than the config's now (a converged one; one that never
        # converged is reported as such, not retried on every run)
        loose = stale is not None and stale.converged and \
            abs(stale.mean_exec_horizon - stale.target_avg_horizon) > cfg.calibration.tolerance
        widening = name_key in widen
        if stale is not None and list(stale.seeds) in ([wide] if widening else [seeds, wide]) and same_rule \
                and not loose:
            continue
        name = f"{cell.task}/{cell.disturbance}/{key.rule}{'' if key.coherence == 'none' else ' + ' + key.coherence}" \
               f"/T_avg {cell.horizon}"
        emit(progress, "calibrate", i, len(wanted), name, unit="cell")
        cal_cfg = replace(cfg.calibration.widened if widening else cfg.calibration,
                          target_avg_horizon=float(cell.horizon))
        known = [c for k, c in done.values() if (k.task, k.checkpoint, k.rule) == (key.task, key.checkpoint, key.rule)
                 and 0 < c.c_att < NEVER]
        if stale is not None and 0 < stale.c_att < NEVER:  # recalibrating: start where it was
            cal_cfg = replace(cal_cfg, initial_c_att=stale.c_att)
        elif known:  # same forecaster: start near a threshold already found (scaled by T_avg) rather than at 1
            cal_cfg = replace(cal_cfg, initial_c_att=known[-1].c_att * cell.horizon / known[-1].target_avg_horizon)
        result = calibrate(spec, cal_cfg, cfg.workers, cfg.threads, progress, "calibration tries",
                           earlier=stale if same_rule else None, store=episode_log(cfg.out, CALIBRATION_EPISODES),
                           backend=cfg.backend)
        log.append(CalibrationRow(key, result, spec.identity()))
        done[name_key] = (key, result)
        emit(progress, "calibrate", i + 1, len(wanted), f"{name}: C_att {result.c_att:.4g}", unit="cell")
    return {k: c for k, (_, c) in done.items()}


def episode_specs(cfg: BenchmarkConfig, calibrations: dict[str, Calibration]) -> list[tuple[CellKey, EpisodeSpec]]:
    out = []
    for cell in cells(cfg):
        spec = _base_spec(cfg, cell)
        key = calibration_key(cell)
        if key is not None:
            cal = calibrations[key.key()]
            rule = spec.rule.with_threshold(cal.c_att) if spec.rule.calibration == "threshold" else \
                spec.rule.matched(cal.horizons)
            spec = spec.with_rule(rule)
        out.extend((cell, spec.with_seed(s)) for s in cfg.cell_seeds(cell))
    # every cell's first ``episodes`` seeds before any headline cell's extra ones, and those seed by
    # seed across the headline cells, so that a run stopped part-way leaves a whole table at the base
    # depth and every headline pair equally deep, rather than some cells at 300 and others at 100
    def order(item: tuple[CellKey, EpisodeSpec]) -> tuple[bool, int]:
        extra = item[1].seed >= cfg.seed_start + cfg.episodes
        return extra, item[1].seed if extra else 0

    return sorted(out, key=order)


def check_inputs(cfg: BenchmarkConfig) -> None:
    """Every checkpoint and every model folder a rule reads (``RuleSpec.model_paths``: the SA
    forecaster) exists, before hours of work start."""
    swept = cells(cfg)
    rules = {c.rule for c in swept} | {k.rule for c in swept if (k := calibration_key(c)) is not None}
    for task, entry in cfg.tasks.items():
        folders = {("checkpoint", c) for c in entry.checkpoints}
        folders |= {item for r in rules for item in cfg.cell_rule(task, r, cfg.target_avg_horizon).model_paths().items()}
        for kind, folder in sorted(folders):
            if not (Path(folder) / "config.json").is_file():
                raise FileNotFoundError(f"tasks.{task}: {kind} {folder} has no config.json (train it first)")


def check_models(cfg: BenchmarkConfig) -> None:
    """Rows in ``cfg.out`` made with other weights than the config's models now have (a checkpoint or
    forecaster retrained into the same folder) are refused, naming the first; rows written before
    rows carried model identities cannot be checked and are kept with a warning."""
    current: dict[str, dict[str, str | None]] = {}
    for cell in cells(cfg):
        current[cell.key()] = _base_spec(cfg, cell).model_ids()
        key = calibration_key(cell)
        if key is not None:
            current[key.key()] = _base_spec(cfg, cell, key.rule).model_ids()
    unchecked = 0
    found = [(where, r.cell.key(), r.spec) for where, r in episode_log(cfg.out).iter() if r.cell is not None]
    found += [(where, r.key.key(), r.spec) for where, r in calibration_log(cfg.out).iter()]
    for where, key, spec in found:
        if key not in current:
            continue
        had = spec.get("model_ids")
        if had is None:
            unchecked += 1
            continue
        changed = {role: (had[role], now) for role, now in current[key].items() if role in had and had[role] != now}
        if changed:
            role, (then, now) = next(iter(changed.items()))
            raise ValueError(f"{where}: made with other weights of its {role} (id {then}, now {now}: retrained?); "
                             f"use a new out folder, or delete these rows to start over")
    if unchecked:
        warnings.warn(f"{cfg.out}: {unchecked} rows predate model identities; they are assumed to match the "
                      f"config's models", UserWarning, stacklevel=2)


def _per_episode_job(args: tuple[int, EpisodeSpec, CalibrationConfig, int]) -> tuple[int, EpisodeRow]:
    i, spec, cal_cfg, threads = args
    return i, calibrate_per_episode(spec, [spec.seed], cal_cfg, threads)[0]


def run_benchmark(cfg: BenchmarkConfig, progress: Progress | None = None,
                  sweep: BenchmarkConfig | None = None) -> Path:
    """Calibrate, run every missing episode, then write the tables and plots; returns ``out``.

    ``out`` must be new or hold this kind of rows, made with the same models (``check_models``);
    a second process running into the same ``out`` at once is refused. ``sweep``: the whole config
    that ``cfg`` was narrowed from (``BenchmarkConfig.only``), saved beside the rows in its place so
    that rerunning the saved config continues the whole sweep, not the last part run.
    """
    import yaml

    check_inputs(cfg)
    out = Path(cfg.out)
    guard_output(out, BENCHMARK)
    log = episode_log(out)
    with log.exclusive():
        check_models(cfg)
        out.mkdir(parents=True, exist_ok=True)
        saved = cfg if sweep is None else sweep
        write_text_atomic(out / CONFIG_FILE, f"# the config of the last run that wrote these rows, whole where that run "
                                             f"was narrowed (paths relative to this folder; `sahorizon benchmark "
                                             f"--config` reruns it)\n"
                                             f"{yaml.safe_dump(saved.to_dict(relative_to=out), sort_keys=False)}")
        return _run_locked(cfg, out, log, progress)


def off_target_keys(cfg: BenchmarkConfig) -> frozenset[str]:
    """The calibrations (``CalibrationKey.key()``) to widen: of each calibrated cell whose test
    episodes all have current rows in ``cfg.out`` and averaged a T_a outside T_avg ± ``ON_TARGET``
    (issue G: recalibrated, not reported), unless already calibrated on the widened seeds (once:
    a cell still off target then is reported as such). Empty, and nothing read, when
    ``off_target_episodes`` is 0."""
    from sahorizon.evaluation.report import off_target, summarize_cells

    if not cfg.calibration.off_target_episodes:
        return frozenset()
    wide = list(cfg.calibration.widened.seeds)
    cal_rows = calibration_log(cfg.out).read()
    rows, _ = current_rows(episode_log(cfg.out).read(), cal_rows)
    calibrations = latest(cal_rows)
    by_cell: dict[str, list[EpisodeRow]] = defaultdict(list)
    for row in rows:
        if row.cell is not None:
            by_cell[row.cell.key()].append(row)
    keys = set()
    for cell in cells(cfg):
        key = calibration_key(cell)
        cal = calibrations.get(key.key()) if key is not None else None
        got = by_cell.get(cell.key(), [])
        if cal is None or list(cal.calibration.seeds) == wide or not set(cfg.cell_seeds(cell)) <= {r.seed for r in got}:
            continue
        if any(off_target(s) for s in summarize_cells(got)):
            keys.add(key.key())
    return frozenset(keys)


def _run_locked(cfg: BenchmarkConfig, out: Path, log: RowLog, progress: Progress | None) -> Path:
    from sahorizon.evaluation.report import ON_TARGET, current, write_report

    calibrations = run_calibrations(cfg, progress)
    _run_episodes(cfg, log, calibrations, progress)
    widen = off_target_keys(cfg)
    if widen:
        emit(progress, "off target", len(widen), None, f"{len(widen)} calibrated cell(s) missed T_avg ± "
             f"{ON_TARGET} on the test seeds: recalibrated on {cfg.calibration.off_target_episodes} more "
             f"calibration seeds and run again", unit="key")
        calibrations = run_calibrations(cfg, progress, widen)
        _run_episodes(cfg, log, calibrations, progress)
    write_report(out, *current(log.read(), calibration_log(out).read(), str(log.path)))
    return out


def _run_episodes(cfg: BenchmarkConfig, log: RowLog, calibrations: dict[str, Calibration],
                  progress: Progress | None) -> None:
    """Every episode of the sweep not in ``log`` yet (superseded rows do not count), appended as it ends."""
    cal_rows = calibration_log(cfg.out).read()
    kept, stale = current_rows(log.read(), cal_rows)
    if stale:
        emit(progress, "superseded", stale, None, f"{stale} rows made before their cell was recalibrated: kept in "
                                                  f"{log.path.name}, not counted", unit="row")
    done = {row.key() for row in kept}
    todo = [(cell, spec) for cell, spec in episode_specs(cfg, calibrations) if (cell.key(), spec.seed) not in done]
    per_episode = [(c, s) for c, s in todo if c.protocol == "per-episode"]
    regular = [(c, s) for c, s in todo if c.protocol != "per-episode"]
    by_identity = {(json.dumps(spec.identity(), sort_keys=True), spec.seed): cell for cell, spec in regular}
    total, finished = len(todo), 0
    for row in run_specs([s for _, s in regular], cfg.workers, cfg.threads, cfg.backend):
        row.cell = by_identity[(json.dumps(row.spec, sort_keys=True), row.seed)]
        log.append(row)
        finished += 1
        emit(progress, "episodes", finished, total, unit="ep")
    if per_episode:
        cal = replace(cfg.calibration, episodes=1)
        jobs = [(i, s.with_rule(s.rule.with_threshold(1.0)), replace(cal, target_avg_horizon=float(c.horizon)),
                 cfg.threads) for i, (c, s) in enumerate(per_episode)]
        for i, row in cfg.backend.map(_per_episode_job, jobs, cfg.workers, cfg.threads):
            row.cell = per_episode[i][0]
            log.append(row)
            finished += 1
            emit(progress, "episodes", finished, total, "per-episode calibration", unit="ep")
