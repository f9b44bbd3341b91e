"""Calibrating a rule's threshold (C_att for SA) to a target mean horizon T_avg (DESIGN.md, "Calibration").

Every rule whose spec has ``calibration = "threshold"`` (:mod:`sahorizon.rules.base`) is
calibrated the same way: the mean T_a grows with the threshold (eq. 21: a larger C_att is
crossed later), so it is found by bisection (:func:`sahorizon.rules.threshold.bisect_threshold`)
until the measured mean T_a lies in ``T_avg ± tolerance``, each try steered by the rule's own
offline proposal from what the try logged (``RuleSpec.propose_threshold``).

- ``global`` (default, honest): one C_att for (policy, forecaster, task, disturbance, T_avg),
  measured on calibration episodes whose seeds (``CALIBRATION_SEED_START`` +) are disjoint from
  test (100000 +), selection (200000 +) and demonstration (0 +) seeds. The mean T_a is pooled over
  all chunks of all calibration episodes, the same statistic the test table reports.
- ``per-episode`` (the paper's protocol, for reproduction only): each seeded episode is re-run,
  adjusting C_att until its own mean T_a is within the tolerance; results made so are labelled
  ``protocol: per-episode`` because the threshold has seen the test episode.

In closed loop the map C_att -> mean T_a is monotone only on average (a different horizon
changes the trajectory), so bisection may stop without meeting the tolerance; the result then
says ``converged: false`` and keeps the closest C_att found.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sahorizon.evaluation.jobs import EpisodeSpec, run_specs
from sahorizon.evaluation.results import Calibration, EpisodeRow
from sahorizon.progress import Progress, emit
from sahorizon.rules.threshold import Measure, bisect_threshold

CALIBRATION_SEED_START = 300_000
NEVER = 1e12  # a threshold no forecast sum reaches over a chunk: T_a = T_H
PROTOCOLS = ("global", "per-episode")


@dataclass(frozen=True)
class CalibrationConfig:
    target_avg_horizon: float = 16.0
    tolerance: float = 0.5
    max_iterations: int = 16
    initial_c_att: float | None = None  # None: probe first (see calibrate)
    episodes: int = 20
    seed_start: int = CALIBRATION_SEED_START

    def __post_init__(self) -> None:
        if self.target_avg_horizon < 1 or self.tolerance <= 0 or self.max_iterations < 1:
            raise ValueError("need target_avg_horizon >= 1, tolerance > 0 and max_iterations >= 1")
        if (self.initial_c_att is not None and self.initial_c_att <= 0) or self.episodes < 1 or self.seed_start < 0:
            raise ValueError("need initial_c_att > 0 (or None), episodes >= 1 and seed_start >= 0")

    @property
    def seeds(self) -> range:
        return range(self.seed_start, self.seed_start + self.episodes)


def _pooled(rows: list[EpisodeRow]) -> tuple[float, list[int]]:
    horizons = [int(c.exec_horizon) for r in rows for c in r.chunks]
    return (float(np.mean(horizons)) if horizons else float("nan")), horizons


def _check_calibrated(spec: EpisodeSpec) -> None:
    if spec.rule.calibration != "threshold":
        raise ValueError(f"rule {spec.rule.name!r} has no threshold to calibrate")


def calibrate(spec: EpisodeSpec, cfg: CalibrationConfig, workers: int = 1, threads: int = 1,
              progress: Progress | None = None, name: str = "calibrate") -> Calibration:
    """Global threshold for ``spec``'s rule (its current threshold is ignored) on the calibration seeds.

    ``progress`` gets an event named ``name`` after every closed-loop try (``done`` tries so far).
    """
    _check_calibrated(spec)
    seeds = list(cfg.seeds)

    def measure(c_att: float) -> tuple[float, list[int], list[EpisodeRow]]:
        rule = spec.rule.with_threshold(c_att)
        rows = list(run_specs([replace(spec, rule=rule, seed=s) for s in seeds], workers, threads))
        mean, horizons = _pooled(rows)
        return mean, horizons, rows

    tries: list[int] = []

    def tried(c_att: float, mean: float) -> None:
        tries.append(1)
        emit(progress, name, len(tries), None, f"C_att {c_att:.4g} -> mean T_a {mean:.2f}", unit="")

    result, _ = _probe_then_bisect(measure, spec, cfg, tried)
    result.seeds = seeds
    return result


def _propose(spec: EpisodeSpec, rows: list[EpisodeRow], target: float) -> float | None:
    return spec.rule.propose_threshold([c.info for r in rows for c in r.chunks], target)


def _probe_then_bisect(measure: Measure, spec: EpisodeSpec, cfg: CalibrationConfig,
                       progress: Callable[[float, float], None] | None = None) -> tuple[Calibration, Any]:
    """Bisection whose tries are steered by what each try logged (the rule's ``propose_threshold``).

    Without an initial guess, a first try at a threshold never crossed gives T_a = T_H: cheap
    episodes (few samplings) whose logged forecasts give a close first guess offline; starting
    at an arbitrary C_att instead can mean T_a = 1 episodes that cost a sampling per step. That
    try is also the longest mean T_a the rule can reach: a target above it stops there, not
    converged, instead of bisecting toward it for the whole budget; a target below the rule's
    shortest T_a (``min_exec_horizon``) stops before any episode.
    """
    probe: list[tuple[float, float]] = []
    target = cfg.target_avg_horizon
    shortest = spec.rule.min_exec_horizon  # every chunk at its shortest: the shortest mean the rule gives
    if target + cfg.tolerance < shortest:
        return Calibration(0.0, float(shortest), False, target, probe, []), None
    initial = cfg.initial_c_att
    if initial is None:
        mean, horizons, rows = measure(NEVER)
        probe.append((NEVER, mean))
        if progress is not None:
            progress(NEVER, mean)
        if mean < target - cfg.tolerance:  # the longest horizons the rule gives fall short: out of reach
            return Calibration(NEVER, mean, False, target, probe, [int(h) for h in horizons]), rows
        initial = _propose(spec, _as_rows(rows), target) or 1.0
    found, payload = bisect_threshold(measure, target, cfg.tolerance, cfg.max_iterations, initial, progress,
                                      lambda rows: _propose(spec, _as_rows(rows), target))
    result = Calibration(found.threshold, found.mean_exec_horizon, found.converged, target,
                         probe + found.history, found.horizons)
    return result, payload


def _as_rows(payload: Any) -> list[EpisodeRow]:
    return payload if isinstance(payload, list) else [payload]  # per-episode tries carry one row


def calibrate_per_episode(spec: EpisodeSpec, seeds: Iterable[int], cfg: CalibrationConfig,
                          threads: int = 1) -> list[EpisodeRow]:
    """The paper's protocol: each seed's episode re-run until its own mean T_a is on target.

    Returns that final run of every seed, with ``protocol: per-episode`` and its calibration.
    """
    _check_calibrated(spec)
    rows = []
    for seed in seeds:
        def measure(c_att: float, seed: int = seed) -> tuple[float, list[int], EpisodeRow]:
            row = next(run_specs([replace(spec, rule=spec.rule.with_threshold(c_att), seed=seed)], 1, threads))
            mean, horizons = _pooled([row])
            return mean, horizons, row

        calibration, row = _probe_then_bisect(measure, spec, cfg)
        row.protocol = "per-episode"
        row.calibration = calibration.to_dict()
        rows.append(row)
    return rows
