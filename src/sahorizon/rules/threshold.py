"""Bisection of a threshold that lengthens the mean T_a (C_att of eq. 21), shared by closed-loop
calibration (:mod:`sahorizon.evaluation.calibrate`) and offline solves on logged forecasts.

First bracketing by factors of 4, then geometric midpoints, until the measured mean T_a lies in
``target ± tolerance``; a ``propose`` callback may steer each next try.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Measure = Callable[[float], tuple[float, list[int], Any]]


@dataclass
class Bisection:
    threshold: float
    mean_exec_horizon: float  # measured at ``threshold``
    converged: bool
    history: list[tuple[float, float]] = field(default_factory=list)  # (threshold, mean T_a) per try
    horizons: list[int] = field(default_factory=list)  # every chunk's T_a at ``threshold``


def bisect_threshold(measure: Measure, target: float, tolerance: float, max_iterations: int, initial: float = 1.0,
                     progress: Callable[[float, float], None] | None = None,
                     propose: Callable[[Any], float | None] | None = None) -> tuple[Bisection, Any]:
    """Find a threshold with ``measure(threshold)[0]`` (a mean T_a) within ``tolerance`` of ``target``.

    ``measure`` returns ``(mean T_a, every chunk's T_a, payload)``; the payload of the chosen try
    is returned alongside (e.g. the episode rows it ran). ``propose(payload)`` may suggest the
    next threshold; it is used when it lies strictly inside the current bracket, else the
    bisection step is taken. Without convergence the closest try is kept (``converged`` False).
    """
    lo, hi = 0.0, math.inf
    c = initial
    best: tuple[float, float, list[int], Any] | None = None
    history: list[tuple[float, float]] = []
    for _ in range(max_iterations):
        mean, horizons, payload = measure(c)
        history.append((c, mean))
        if progress is not None:
            progress(c, mean)
        if best is None or abs(mean - target) < abs(best[1] - target):
            best = (c, mean, horizons, payload)
        if abs(mean - target) <= tolerance:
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
    return Bisection(float(c), float(mean), abs(mean - target) <= tolerance, history,
                     [int(h) for h in horizons]), payload


def offline_threshold(horizons_at: Callable[[float], list[int]], target: float, initial: float,
                      max_iterations: int = 40) -> float:
    """The threshold at which ``horizons_at(threshold)`` — every logged chunk's T_a recomputed
    offline, no episodes run — averages ``target`` (to 0.05): a rule's next closed-loop guess."""
    def measure(threshold: float) -> tuple[float, list[int], None]:
        horizons = horizons_at(threshold)
        return float(np.mean(horizons)), horizons, None

    found, _ = bisect_threshold(measure, target, tolerance=0.05, max_iterations=max_iterations, initial=initial)
    return found.threshold
