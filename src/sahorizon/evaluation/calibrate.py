"""Calibrating the SA threshold C_att to a target mean horizon T_avg (DESIGN.md, "Calibration").

The mean T_a grows with C_att (eq. 21: a larger threshold is crossed later), so C_att is found by
bisection — first bracketing by factors of 4, then geometric midpoints — until the measured
mean T_a lies in ``T_avg ± tolerance``.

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

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from sahorizon.evaluation.jobs import EpisodeSpec, run_specs

CALIBRATION_SEED_START = 300_000
NEVER = 1e12  # a C_att no forecast sum reaches over a chunk: T_a = T_H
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


@dataclass
class Calibration:
    c_att: float
    mean_exec_horizon: float  # achieved at c_att on the calibration episodes
    converged: bool
    target_avg_horizon: float
    history: list[tuple[float, float]] = field(default_factory=list)  # (c_att, mean T_a) per try
    horizons: list[int] = field(default_factory=list)  # every chunk's T_a at c_att (the random rule's pool)
    seeds: list[int] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Calibration:
        data = dict(data)
        data["history"] = [tuple(h) for h in data.get("history", [])]
        return cls(**data)


Measure = Callable[[float], tuple[float, list[int], Any]]


def bisect_c_att(measure: Measure, cfg: CalibrationConfig,
                 progress: Callable[[float, float], None] | None = None,
                 propose: Callable[[Any], float | None] | None = None) -> tuple[Calibration, Any]:
    """Find C_att with ``measure(c_att)[0]`` (a mean T_a) within ``cfg.tolerance`` of the target.

    ``measure`` returns ``(mean T_a, every chunk's T_a, payload)``; the payload of the chosen
    try is returned alongside (e.g. the episode rows it ran). ``propose(payload)`` may suggest
    the next C_att (e.g. solved offline on the forecasts the try logged); it is used when it
    lies strictly inside the current bracket, else the bisection step is taken.
    """
    target = cfg.target_avg_horizon
    lo, hi = 0.0, math.inf
    c = 1.0 if cfg.initial_c_att is None else cfg.initial_c_att
    best: tuple[float, float, list[int], Any] | None = None
    history: list[tuple[float, float]] = []
    for _ in range(cfg.max_iterations):
        mean, horizons, payload = measure(c)
        history.append((c, mean))
        if progress is not None:
            progress(c, mean)
        if best is None or abs(mean - target) < abs(best[1] - target):
            best = (c, mean, horizons, payload)
        if abs(mean - target) <= cfg.tolerance:
            break
        if mean < target:
            lo = c
        else:
            hi = c
        guess = propose(payload) if propose is not None else None
        if guess is not None and lo < guess < hi and guess != c:
            c = float(guess)
        elif math.isinf(hi):
            c = c * 4.0
        elif lo == 0.0:
            c = c / 4.0
        else:
            c = math.sqrt(lo * hi)
    c, mean, horizons, payload = best
    result = Calibration(float(c), float(mean), abs(mean - target) <= cfg.tolerance, target,
                         history, [int(h) for h in horizons])
    return result, payload


def _pooled(rows: list[dict[str, Any]]) -> tuple[float, list[int]]:
    horizons = [int(c["exec_horizon"]) for r in rows for c in r["chunks"]]
    return (float(np.mean(horizons)) if horizons else float("nan")), horizons


def calibrate(spec: EpisodeSpec, cfg: CalibrationConfig, workers: int = 1, threads: int = 1,
              progress: Callable[[float, float], None] | None = None) -> Calibration:
    """Global C_att for the SA ``spec`` (its ``c_att`` is ignored) on the calibration seeds."""
    if spec.rule != "sa":
        raise ValueError(f"only the sa rule has a threshold to calibrate, not {spec.rule!r}")
    seeds = list(cfg.seeds)

    def measure(c_att: float) -> tuple[float, list[int], list[dict[str, Any]]]:
        rows = list(run_specs([replace(spec, c_att=c_att, seed=s) for s in seeds], workers, threads))
        mean, horizons = _pooled(rows)
        return mean, horizons, rows

    result, _ = _probe_then_bisect(measure, spec, cfg, progress)
    result.seeds = seeds
    return result


def _probe_then_bisect(measure: Measure, spec: EpisodeSpec, cfg: CalibrationConfig,
                       progress: Callable[[float, float], None] | None = None) -> tuple[Calibration, Any]:
    """Bisection whose tries are steered by the forecasts each try logged (``offline_c_att``).

    Without an initial guess, a first try at a threshold never crossed gives T_a = T_H: cheap
    episodes (few samplings) whose logged forecasts give a close first guess offline; starting
    at an arbitrary C_att instead can mean T_a = 1 episodes that cost a sampling per step.
    """
    probe: list[tuple[float, float]] = []
    if cfg.initial_c_att is None:
        mean, _, rows = measure(NEVER)
        probe.append((NEVER, mean))
        if progress is not None:
            progress(NEVER, mean)
        cfg = replace(cfg, initial_c_att=offline_c_att(_as_rows(rows), spec, cfg.target_avg_horizon) or 1.0)
    result, payload = bisect_c_att(measure, cfg, progress,
                                   lambda rows: offline_c_att(_as_rows(rows), spec, cfg.target_avg_horizon))
    result.history = probe + result.history
    return result, payload


def offline_c_att(rows: list[dict[str, Any]], spec: EpisodeSpec, target: float) -> float | None:
    """The C_att at which eq. 21 on the forecasts these episodes logged gives a mean T_a of ``target``.

    Not the closed-loop answer (other horizons sample other chunks), but a close next guess:
    it usually cuts the closed-loop tries from ~8 to ~3.
    """
    from sahorizon.horizon import sa_horizon

    forecasts = [np.asarray(c["info"]["forecast"]) for r in rows for c in r["chunks"] if "forecast" in c.get("info", {})]
    if not forecasts:
        return None

    def measure(c_att: float) -> tuple[float, list[int], None]:
        horizons = [sa_horizon(f, c_att, spec.gamma, spec.t_min) for f in forecasts]
        return float(np.mean(horizons)), horizons, None

    rate = float(np.median(np.concatenate(forecasts) ** (1.0 / (2 * spec.gamma + 1))))
    offline, _ = bisect_c_att(measure, CalibrationConfig(target, tolerance=0.05, max_iterations=40,
                                                         initial_c_att=max(rate * target, 1e-9)))
    return offline.c_att


def _as_rows(payload: Any) -> list[dict[str, Any]]:
    return payload if isinstance(payload, list) else [payload]  # per-episode tries carry one row


def calibrate_per_episode(spec: EpisodeSpec, seeds: Iterable[int], cfg: CalibrationConfig,
                          threads: int = 1) -> list[dict[str, Any]]:
    """The paper's protocol: each seed's episode re-run until its own mean T_a is on target.

    Returns that final run of every seed, with ``protocol: per-episode`` and its calibration.
    """
    rows = []
    for seed in seeds:
        def measure(c_att: float, seed: int = seed) -> tuple[float, list[int], dict[str, Any]]:
            row = next(run_specs([replace(spec, c_att=c_att, seed=seed)], 1, threads))
            mean, horizons = _pooled([row])
            return mean, horizons, row

        calibration, row = _probe_then_bisect(measure, spec, cfg)
        row["protocol"] = "per-episode"
        row["calibration"] = calibration.to_dict()
        rows.append(row)
    return rows
