"""The Spatial Attention horizon function (paper eq. 21, ``eq:cumulative``), pure; the executor's
rule built on it is :mod:`sahorizon.rules.sa`.

With the forecast ``att = [Att_t, ..., Att_{t+T_H-1}]`` aligned with the chunk ``A_t``
(:mod:`sahorizon.timeline`) and ``s_i = Att_{t+i}^{1/(2γ+1)}`` (the optimal resampling rate of
``eq:spatial attention``, up to a constant), the chunk is executed until the integrated rate
reaches the threshold (``eq:chunk_constraint``, discretised)::

    T_a = (smallest k with s_0 + ... + s_k > C_att) + 1, clamped to [t_min, T_H]
    T_a = T_H if the sum never exceeds C_att.

The paper writes ``T_a = min{k | sum_{i<=k} s_i > C_att}`` with 0-based ``k``; DESIGN.md fixes
the ``+ 1`` so that ``T_a`` counts the actions executed, including the one at which the
threshold is crossed (the step whose attention made the sum exceed it is still run open-loop
from ``o_t``; executing ``k`` actions would make ``T_a = 0`` possible).

Note: the plain norm with exponent 1 equals the squared norm with γ = 0.5 (DESIGN.md).
"""

from __future__ import annotations

import numpy as np


def sa_rate(att: np.ndarray, gamma: float = 0.5) -> np.ndarray:
    """``s_i = Att_i^{1/(2γ+1)}``: the resampling rate per step, up to the budget's constant."""
    if gamma <= 0:
        raise ValueError(f"gamma must be positive, got {gamma}")
    att = np.asarray(att, dtype=np.float64)
    if np.any(att < 0) or not np.all(np.isfinite(att)):
        raise ValueError("attention values must be finite and non-negative")
    return att ** (1.0 / (2.0 * gamma + 1.0))


def sa_horizon(att: np.ndarray, c_att: float, gamma: float = 0.5, t_min: int = 1) -> int:
    """T_a for one chunk from its forecast ``att`` ``(T_H,)`` (eq. 21); an int in ``[t_min, T_H]``."""
    att = np.asarray(att, dtype=np.float64)
    if att.ndim != 1 or att.size == 0:
        raise ValueError(f"att must have shape (T_H,) with T_H >= 1, got {att.shape}")
    horizon = att.size
    if not 1 <= t_min <= horizon:
        raise ValueError(f"t_min must lie in [1, T_H={horizon}], got {t_min}")
    if not np.isfinite(c_att):
        raise ValueError(f"c_att must be finite, got {c_att}")
    crossed = np.flatnonzero(np.cumsum(sa_rate(att, gamma)) > c_att)
    t_a = horizon if crossed.size == 0 else int(crossed[0]) + 1
    return max(t_min, t_a)
