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

The ``*_at`` forms take many steps at once (each with its own episode length, for batches that
mix episodes); the ``*_matrix`` forms give the window of every step of one episode.
"""

from __future__ import annotations

import numpy as np


def obs_indices(t: int, obs_horizon: int, length: int) -> np.ndarray:
    """Frame indices of the observation history ``o_{t-To+1..t}``, clamped into ``[0, length)``.

    Returns ``(To,)`` int64, oldest first; indices before the episode start repeat frame 0.
    """
    _check_step(t, length)
    return _windows(np.asarray(t), -obs_horizon + 1, obs_horizon, np.asarray(length))


def chunk_indices(t: int, pred_horizon: int, length: int) -> np.ndarray:
    """Frame indices of the chunk ``a_t .. a_{t+T_H-1}``, clamped into ``[0, length)``.

    Returns ``(T_H,)`` int64; indices past the episode end repeat the last frame.
    """
    _check_step(t, length)
    return _windows(np.asarray(t), 0, pred_horizon, np.asarray(length))


def obs_indices_at(t: np.ndarray, obs_horizon: int, length: np.ndarray | int) -> np.ndarray:
    """:func:`obs_indices` for steps ``t`` ``(B,)`` of episodes of ``length`` ``(B,)`` (or one int): ``(B, To)``."""
    t, length = _check_steps(t, length)
    return _windows(t, -obs_horizon + 1, obs_horizon, length)


def chunk_indices_at(t: np.ndarray, pred_horizon: int, length: np.ndarray | int) -> np.ndarray:
    """:func:`chunk_indices` for steps ``t`` ``(B,)`` of episodes of ``length`` ``(B,)`` (or one int): ``(B, T_H)``."""
    t, length = _check_steps(t, length)
    return _windows(t, 0, pred_horizon, length)


def obs_index_matrix(length: int, obs_horizon: int) -> np.ndarray:
    """``(T, To)``: row ``t`` is ``obs_indices(t, To, T)``, for every step of an episode of ``T`` frames."""
    return obs_indices_at(np.arange(length), obs_horizon, length)


def chunk_index_matrix(length: int, pred_horizon: int) -> np.ndarray:
    """``(T, T_H)``: row ``t`` is ``chunk_indices(t, T_H, T)``, for every step of an episode of ``T`` frames."""
    return chunk_indices_at(np.arange(length), pred_horizon, length)


def _windows(t: np.ndarray, first: int, width: int, length: np.ndarray) -> np.ndarray:
    """Frames ``t + first .. t + first + width - 1`` clamped into ``[0, length)``: ``(*t.shape, width)``."""
    return np.clip(t[..., None] + np.arange(first, first + width), 0, length[..., None] - 1)


def _check_steps(t: np.ndarray, length: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    t, length = np.asarray(t, dtype=np.int64), np.asarray(length, dtype=np.int64)
    if t.ndim != 1 or length.ndim not in (0, 1):
        raise ValueError(f"steps must be (B,) and lengths (B,) or a scalar, got {t.shape} and {length.shape}")
    if np.any(length <= 0):
        raise ValueError(f"episode length must be positive, got {length.min()}")
    outside = (t < 0) | (t >= length)
    if np.any(outside):
        i = int(np.argmax(outside))
        raise IndexError(f"step {t[i]} outside episode of length {np.broadcast_to(length, t.shape)[i]}")
    return t, length


def _check_step(t: int, length: int) -> None:
    if length <= 0:
        raise ValueError(f"episode length must be positive, got {length}")
    if not 0 <= t < length:
        raise IndexError(f"step {t} outside episode of length {length}")
