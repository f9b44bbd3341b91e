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

Twenty calibration episodes do not pin the mean T_a down to ``± 0.5``: on Lift the bootstrap
standard deviation of the pooled mean over 20 episodes is 0.4 for SA undisturbed (short episodes,
3-4 chunks each) and 0.6 under the moving cube, so a threshold that met the tolerance on 20 seeds
missed it on 100 test seeds (17.2, 16.7). ``confirm_episodes`` adds a second stage: the threshold
the bisection found on ``episodes`` seeds is measured on ``confirm_episodes`` more calibration
seeds, pooled with the first; if the pooled mean misses the tolerance, the bisection goes on over
all of them. The first stage aims at the tolerance widened by √(all seeds / its seeds), since its
mean is that much noisier (``first_tolerance``). Every episode is cached by (threshold, seed), so
the first stage's episodes are never run twice.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sahorizon.evaluation.backends import LOCAL, Backend
from sahorizon.evaluation.jobs import EpisodeSpec, run_specs
from sahorizon.evaluation.results import Calibration, CalibrationKey, CalibrationRow, CellKey, EpisodeRow, RowLog
from sahorizon.progress import Progress, emit
from sahorizon.rules import get_rule, rule_from_dict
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
    confirm_episodes: int = 0  # more calibration seeds the found threshold must also meet (pooled); 0: none
    # a benchmark cell whose test episodes averaged a T_a outside T_avg ± 0.5 is recalibrated once on this
    # many more calibration seeds (after the others) and run again; 0: it is reported as off target
    off_target_episodes: int = 0

    def __post_init__(self) -> None:
        if self.target_avg_horizon < 1 or self.tolerance <= 0 or self.max_iterations < 1:
            raise ValueError("need target_avg_horizon >= 1, tolerance > 0 and max_iterations >= 1")
        if (self.initial_c_att is not None and self.initial_c_att <= 0) or self.episodes < 1 or self.seed_start < 0:
            raise ValueError("need initial_c_att > 0 (or None), episodes >= 1 and seed_start >= 0")
        if self.confirm_episodes < 0 or self.off_target_episodes < 0:
            raise ValueError(f"confirm_episodes and off_target_episodes must be >= 0, got {self.confirm_episodes} "
                             f"and {self.off_target_episodes}")

    @property
    def first_tolerance(self) -> float:
        """The bisection's tolerance on the first ``episodes`` seeds when a confirmation follows:
        ``tolerance`` widened by √(all seeds / first seeds), as the standard error of a mean widens
        (20 then 60 more: twice). Holding 20 episodes to the final tolerance only chases their noise;
        the confirmation on all seeds holds the result to ``tolerance`` itself."""
        return self.tolerance * math.sqrt((self.episodes + self.confirm_episodes) / self.episodes)

    @property
    def seeds(self) -> range:
        """Every calibration seed a result is measured on: the bisection's, then the confirmation's."""
        return range(self.seed_start, self.seed_start + self.episodes + self.confirm_episodes)

    @property
    def widened(self) -> CalibrationConfig:
        """The calibration of a cell that missed its target on the test seeds: ``off_target_episodes``
        more confirmation seeds."""
        return replace(self, confirm_episodes=self.confirm_episodes + self.off_target_episodes, off_target_episodes=0)


def _pooled(rows: list[EpisodeRow], earlier: list[int] = ()) -> tuple[float, list[int]]:
    """Mean T_a over every chunk of ``rows`` (and ``earlier`` chunks' T_a, measured before)."""
    horizons = [int(h) for h in earlier] + [int(c.exec_horizon) for r in rows for c in r.chunks]
    return (float(np.mean(horizons)) if horizons else float("nan")), horizons


def _check_calibrated(spec: EpisodeSpec) -> None:
    if spec.rule.calibration != "threshold":
        raise ValueError(f"rule {spec.rule.name!r} has no threshold to calibrate")


def calibrate(spec: EpisodeSpec, cfg: CalibrationConfig, workers: int = 1, threads: int = 1,
              progress: Progress | None = None, name: str = "calibrate",
              earlier: Calibration | None = None, store: RowLog | None = None,
              backend: Backend = LOCAL) -> Calibration:
    """Global threshold for ``spec``'s rule (its current threshold is ignored) on the calibration seeds.

    ``progress`` gets an event named ``name`` after every closed-loop try (``done`` tries so far).
    ``earlier``: this rule's bisection result on the first ``cfg.episodes`` seeds, from a run with
    fewer confirmation episodes; its episodes are not run again (their chunks' T_a are pooled).
    ``store``: a row file every calibration episode is appended to as it finishes, and read back
    (by spec and seed) before running one, so an interrupted calibration resumes where it stopped.
    ``backend``: where the episodes run (:mod:`sahorizon.evaluation.backends`).
    """
    _check_calibrated(spec)
    cache: dict[tuple[float, int], EpisodeRow] = {}  # episodes are deterministic in (threshold, seed)
    stored = {(json.dumps(r.spec, sort_keys=True), r.seed): r for r in store.read()} if store and store.exists() else {}
    first = list(cfg.seeds)[: cfg.episodes]
    reuse = earlier is not None and list(earlier.seeds) == first and 0 < earlier.c_att < NEVER
    known: dict[float, list[int]] = {earlier.c_att: list(earlier.horizons)} if reuse else {}

    def measure_on(seeds: list[int]) -> Measure:
        def measure(c_att: float) -> tuple[float, list[int], list[EpisodeRow]]:
            rule = spec.rule.with_threshold(c_att)
            skip = first if c_att in known else []
            todo = [s for s in seeds if (c_att, s) not in cache and s not in skip]
            identity = json.dumps(replace(spec, rule=rule).identity(), sort_keys=True) if stored else ""
            for s in [s for s in todo if (identity, s) in stored]:
                cache[(c_att, s)] = stored[(identity, s)]
            todo = [s for s in todo if (c_att, s) not in cache]
            for row in run_specs([replace(spec, rule=rule, seed=s) for s in todo], workers, threads, backend):
                cache[(c_att, row.seed)] = row
                if store is not None:
                    store.append(row)
            rows = [cache[(c_att, s)] for s in seeds if s not in skip]
            mean, horizons = _pooled(rows, known.get(c_att, []) if skip else [])
            return mean, horizons, rows
        return measure

    tries: list[int] = []

    def tried(c_att: float, mean: float) -> None:
        tries.append(1)
        emit(progress, name, len(tries), None, f"C_att {c_att:.4g} -> mean T_a {mean:.2f}", unit="")

    if reuse:
        result = earlier
    else:
        result, _ = _probe_then_bisect(measure_on(first), spec, replace(cfg, confirm_episodes=0,
                                                                         tolerance=cfg.first_tolerance), tried)
        result.seeds = first
    if cfg.confirm_episodes == 0 or not 0 < result.c_att < NEVER:  # nothing to confirm: out of reach
        return result
    seeds = list(cfg.seeds)
    confirmed, _ = _probe_then_bisect(measure_on(seeds), spec, replace(cfg, initial_c_att=result.c_att), tried)
    confirmed.history = result.history + confirmed.history
    confirmed.seeds = seeds
    return confirmed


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


# ------------------------------------------------------------------ which rows a calibration backs
def calibration_key(cell: CellKey) -> CalibrationKey | None:
    """The calibration a cell's rule uses: its own (threshold rules), the one it copies (matched), or none."""
    spec = get_rule(cell.rule)  # a variant (sa:x) is calibrated on its own; matched rules copy the plain rule
    rule = {"threshold": cell.rule, "matched": spec.matched_to}.get(spec.calibration)
    return None if rule is None else CalibrationKey(cell.task, cell.disturbance, cell.checkpoint, cell.horizon, rule,
                                                    cell.coherence)


def latest(calibrations: Iterable[CalibrationRow]) -> dict[str, CalibrationRow]:
    """The last calibration written for each key (a recalibration is appended, never overwrites)."""
    return {row.key.key(): row for row in calibrations}


def superseded(row: EpisodeRow, calibrations: dict[str, CalibrationRow]) -> bool:
    """Whether a benchmark row was made at a threshold (or matched pool), or with rule settings, its
    cell's latest calibration no longer gives: the cell was recalibrated after it ran. Such rows stay
    in the file but are not counted (nor treated as done). Rows of uncalibrated rules, of the per-episode
    protocol, of a calibration not in ``calibrations`` or without a spec are current."""
    if row.cell is None or row.cell.protocol != "global" or not row.spec.get("rule"):
        return False
    key = calibration_key(row.cell)
    cal = calibrations.get(key.key()) if key is not None else None
    if cal is None:
        return False
    rule = rule_from_dict(row.spec["rule"])
    if rule.calibration != "threshold":
        return rule.matched(cal.calibration.horizons) != rule
    # the calibrated spec's other settings too (e.g. the oracle's far horizon changed, same key)
    calibrated = rule_from_dict(cal.spec["rule"]) if cal.spec.get("rule") else rule
    return calibrated.with_threshold(cal.calibration.c_att) != rule


def current_rows(rows: Iterable[EpisodeRow], calibrations: Iterable[CalibrationRow]) -> tuple[list[EpisodeRow], int]:
    """``rows`` without the superseded ones (:func:`superseded`), and how many were left out."""
    cals = latest(calibrations)
    rows = list(rows)
    kept = [r for r in rows if not superseded(r, cals)]
    return kept, len(rows) - len(kept)
