"""Index conventions shared by data, policies, Spatial Attention and the executor.

Written once, here; everything else imports these helpers instead of re-deriving offsets.

Timeline at 20 Hz (control step ``t``), with ``obs_horizon`` To = 2 and ``pred_horizon`` T_H::

    step:          t-1     t      t+1    ...   t+T_H-1
    observation:  o_{t-1}  o_t                              <- obs history (To frames, oldest first)
    chunk A_t:             a_t    a_{t+1} ...  a_{t+T_H-1}  <- sampled at t, executable future only
    forecast:              Att_t  Att_{t+1} .. Att_{t+T_H-1} <- aligned with A_t (DESIGN.md)

Diffusion Policy's ``horizon`` also covers past steps; we expose only the executable future,
so ``A_t[0]`` is the action applied right after observing ``o_t``. Executing ``T_a`` actions of
``A_t`` means applying ``a_t .. a_{t+T_a-1}``; the next chunk is sampled at ``t + T_a``.

Padding for training windows near episode boundaries repeats the first frame (for observations
before step 0) and the last frame (for actions after the final step), as Diffusion Policy does.
"""

from __future__ import annotations

import numpy as np


def obs_indices(t: int, obs_horizon: int, length: int) -> np.ndarray:
    """Frame indices of the observation history ``o_{t-To+1..t}``, clamped into ``[0, length)``.

    Returns ``(To,)`` int64, oldest first; indices before the episode start repeat frame 0.
    """
    _check_step(t, length)
    idx = np.arange(t - obs_horizon + 1, t + 1)
    return np.clip(idx, 0, length - 1)


def chunk_indices(t: int, pred_horizon: int, length: int) -> np.ndarray:
    """Frame indices of the chunk ``a_t .. a_{t+T_H-1}``, clamped into ``[0, length)``.

    Returns ``(T_H,)`` int64; indices past the episode end repeat the last frame.
    """
    _check_step(t, length)
    idx = np.arange(t, t + pred_horizon)
    return np.clip(idx, 0, length - 1)


def _check_step(t: int, length: int) -> None:
    if length <= 0:
        raise ValueError(f"episode length must be positive, got {length}")
    if not 0 <= t < length:
        raise IndexError(f"step {t} outside episode of length {length}")
