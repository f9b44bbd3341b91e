"""Denoising-variance horizons: execute the prefix of the chunk on which the sampler had settled.

After the diffusion sampler's last denoising steps, the clean-action estimates of a step that the
policy is sure about agree with each other; where they still move, the chunk has become
uncertain (after "Denoising Tells When to Replan", 2026, issue G's ``dvac``). Training-free: it
reads only the sampling trace (:class:`~sahorizon.policies.base.SamplingTrace`).

Per chunk step ``i``: ``v_i`` = the variance, over the last ``window`` clean-action estimates, of
the commanded position (summed over x, y, z; m²). ``T_a`` = the number of leading steps whose
``v_i`` stays at or below ``threshold``, clamped to ``[t_min, T_H]``. A larger threshold keeps
more steps, so the threshold is calibrated to T_avg like SA's C_att.

A one-step sampler (CP-1) leaves a single estimate, which has no variance, and CP-3 leaves three.
With ``samples`` n ≥ 2 the rule reads an ensemble instead: the executor samples n chunks for the
same observation in one batch (the executed one among them) and hands them over as the trace
(``trace_samples``); ``v_i`` is then their variance, the spread of the policy's own distribution
at each step, which is what the denoising estimates' variance stands in for. For CP-1 a batch of 4
costs little more than one chunk; the rows' sampling times show it. Without ``samples`` the rule
refuses a one-estimate trace, naming the option.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sahorizon.policies.base import SamplingTrace
from sahorizon.rules.base import HorizonDecision, RuleSpec
from sahorizon.rules.threshold import offline_threshold


def position_variance(trace: SamplingTrace, window: int) -> np.ndarray:
    """``(T_H,)`` variance of the position over the last ``window`` estimates of a batch-1 trace
    (an ensemble trace: over its chunks)."""
    denoised = np.asarray(trace.denoised, dtype=np.float64)  # (K, 1, T_H, 7)
    if denoised.ndim != 4 or denoised.shape[1] != 1:
        raise ValueError(f"the trace must hold (K, 1, T_H, 7) estimates, got shape {denoised.shape}")
    if len(denoised) < 2:  # one estimate has no variance: every chunk would run whole, whatever the threshold
        raise ValueError(f"the dvac rule compares two or more clean-action estimates and this sampling trace holds "
                         f"{len(denoised)} (a one-step sampler); give the rule an ensemble (rule_options: dvac: "
                         f"{{samples: 4}}), sample with more steps (--num-inference-steps 3) or choose another rule")
    last = denoised[-min(window, len(denoised)):, 0, :, :3]  # (W, T_H, 3)
    return last.var(axis=0).sum(axis=-1)


def stable_prefix(variance: np.ndarray, threshold: float, t_min: int = 1) -> int:
    """Leading steps with ``variance <= threshold``, clamped to ``[t_min, len(variance)]``."""
    above = np.flatnonzero(np.asarray(variance) > threshold)
    t_a = len(variance) if above.size == 0 else int(above[0])
    return int(min(max(t_a, t_min), len(variance)))


@dataclass(frozen=True)
class DenoisingVarianceHorizon:
    threshold: float
    window: int = 4
    t_min: int = 1
    samples: int = 1  # n >= 2: read an ensemble of n chunks (module docstring); 1: the sampler's trace
    needs_trace = True

    @property
    def trace_samples(self) -> int:
        return self.samples

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray],
               trace: SamplingTrace | None = None) -> HorizonDecision:
        if trace is None:
            raise ValueError("the dvac rule needs the sampling trace (predict_chunk(..., trace=True))")
        ensemble = int(trace.info.get("ensemble", 0))  # select may draw more than asked: all are read
        if self.samples > 1 and ensemble < self.samples:
            raise ValueError(f"the dvac rule with samples={self.samples} reads an ensemble trace of at least as many "
                             f"chunks, got {ensemble or 'a sampler trace'}")
        variance = position_variance(trace, ensemble if self.samples > 1 else self.window)
        if len(variance) != len(chunk):
            raise ValueError(f"the trace covers {len(variance)} steps, the chunk {len(chunk)}")
        return HorizonDecision(stable_prefix(variance, self.threshold, self.t_min),
                               {"variance": [float(f"{v:.4g}") for v in variance]})


@dataclass(frozen=True)
class DVACSpec(RuleSpec):
    """``threshold`` in m² (calibrated); ``window``: how many of the last estimates are compared;
    ``samples`` n ≥ 2: compare an ensemble of n chunks instead (module docstring)."""

    name = "dvac"
    calibration = "threshold"
    threshold: float = 0.0
    window: int = 4
    t_min: int = 1
    samples: int = 1

    def __post_init__(self) -> None:
        if not np.isfinite(self.threshold) or self.threshold < 0:
            raise ValueError(f"threshold must be finite and non-negative, got {self.threshold}")
        if self.window < 2 or self.t_min < 1 or self.samples < 1:
            raise ValueError(f"need window >= 2, t_min >= 1 and samples >= 1, got {self.window}, {self.t_min}, "
                             f"{self.samples}")

    def build(self, seed: int = 0) -> DenoisingVarianceHorizon:
        return DenoisingVarianceHorizon(float(self.threshold), self.window, self.t_min, self.samples)

    @classmethod
    def for_cell(cls, horizon: int, options: Mapping[str, Any]) -> DVACSpec:
        return cls(0.0, int(options.get("window", 4)), int(options.get("t_min", 1)), int(options.get("samples", 1)))

    @property
    def min_exec_horizon(self) -> int:
        return self.t_min

    def with_threshold(self, value: float) -> DVACSpec:
        return DVACSpec(float(value), self.window, self.t_min, self.samples)

    def propose_threshold(self, chunk_infos: Sequence[Mapping[str, Any]], target: float) -> float | None:
        variances = [np.asarray(i["variance"]) for i in chunk_infos if "variance" in i]
        if not variances:
            return None
        typical = float(np.median(np.concatenate(variances))) or 1e-12
        return offline_threshold(lambda t: [stable_prefix(v, t, self.t_min) for v in variances], target,
                                 initial=typical, max_iterations=60)
