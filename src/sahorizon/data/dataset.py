"""Training windows over demonstrations: observation history and action chunk per step.

One sample per ``(episode, t)`` for every step ``t`` in ``[0, T-1]``: the history
``o_{t-To+1..t}`` and the chunk ``A_t = [a_t .. a_{t+T_H-1}]`` (timeline.py), padded by
repeating the first observation / the last action at the episode's edges, as Diffusion Policy
does. Values are raw (physical units); normalisation belongs to the model, whose statistics
come from ``fit_normalizer`` and travel with its weights. Camera frames (``image_keys``,
``obs/<camera>_image``) are windowed the same way and stay uint8 ``(To, H, W, 3)``; they take no
part in the normaliser (the vision encoder scales them).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from sahorizon.data.hdf5 import DemoFile
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.data.rotation import actions_to_rot6d, canonical_quats, QuatRefs
from sahorizon.tasks import LOW_DIM_KEYS
from sahorizon.timeline import chunk_indices, chunk_indices_at, obs_indices, obs_indices_at

ACTION_KEY = "action"


class SequenceDataset(Dataset):
    """Windows over a split's demos, all held in memory (low-dim demos are a few MB; 200 Lift demos'
    frames of two 84 x 84 cameras about 0.5 GB).

    ``rot6d=True`` converts actions to ``[pos(3), rot6d(6), gripper(1)]`` (rotation.py), since
    the axis-angle part is discontinuous at angle π; the executor converts back.
    """

    def __init__(
        self,
        path: str | Path,
        task: str | None = None,
        obs_keys: Sequence[str] = LOW_DIM_KEYS,
        obs_horizon: int = 2,
        pred_horizon: int = 16,
        split: str | None = "train",
        rot6d: bool = True,
        image_keys: Sequence[str] = (),
        filter_key: str | None = None,
    ) -> None:
        if obs_horizon < 1 or pred_horizon < 1:
            raise ValueError(f"obs_horizon and pred_horizon must be >= 1, got {obs_horizon} and {pred_horizon}")
        if not obs_keys:
            raise ValueError("obs_keys must name at least one observation key")
        self.path = Path(path)
        self.obs_keys = tuple(obs_keys)
        self.obs_horizon = obs_horizon
        self.pred_horizon = pred_horizon
        self.split = split
        self.rot6d = rot6d
        self.image_keys = tuple(image_keys)
        overlap = set(self.obs_keys) & set(self.image_keys)
        if overlap:
            raise ValueError(f"keys {sorted(overlap)} are given as both low-dim and image keys")
        with DemoFile(self.path, task=task, obs_keys=self.obs_keys + self.image_keys) as f:
            if split is None:
                names = f.demo_names if filter_key is None else f.split(filter_key)
            else:
                names = f.select(split, filter_key)
            if not names:
                which = "the file" if split is None else f"mask/{split}"
                which += "" if filter_key is None else f" within filter key {filter_key!r}"
                raise ValueError(f"{self.path}: {which} has no demos; cannot build a dataset from it")
            self.task = f.task
            episodes = [f.load(n) for n in names]
        for ep, name in zip(episodes, names):
            for key in self.obs_keys:
                if ep.obs[key].ndim != 2:
                    what = "a camera's frames: pass it as an image key" if ep.obs[key].ndim == 4 else \
                        "low-dim keys take (T, D) observations only"
                    raise ValueError(f"{self.path}: data/{name}/obs/{key} has shape {ep.obs[key].shape}; {what}")
        self.episode_names = list(names)
        self.episode_lengths = np.array([ep.length for ep in episodes], dtype=np.int64)
        # Frames of all episodes concatenated; episode e occupies [starts[e], starts[e] + len[e]).
        self._starts = np.concatenate([[0], np.cumsum(self.episode_lengths)[:-1]]).astype(np.int64)
        self._obs = {k: np.concatenate([ep.obs[k] for ep in episodes]).astype(np.float32) for k in self.obs_keys}
        self._images = {k: np.concatenate([ep.obs[k] for ep in episodes]) for k in self.image_keys}  # (N, H, W, 3) uint8
        shapes = {k: v.shape[1:] for k, v in self._images.items()}
        if len(set(shapes.values())) > 1:
            raise ValueError(f"{self.path}: cameras' frames differ in shape: {shapes}")
        actions = np.concatenate([ep.actions for ep in episodes])  # float64: rotation maths first
        self._actions = (actions_to_rot6d(actions) if rot6d else actions).astype(np.float32)
        # Sample i -> (episode, t); every frame is a sample.
        self._sample_episode = np.repeat(np.arange(len(episodes)), self.episode_lengths)
        self._sample_step = np.concatenate([np.arange(n) for n in self.episode_lengths])

    @property
    def num_episodes(self) -> int:
        return len(self.episode_names)

    @property
    def action_dim(self) -> int:
        return int(self._actions.shape[1])

    @property
    def obs_dims(self) -> dict[str, int]:
        return {k: int(v.shape[1]) for k, v in self._obs.items()}

    @property
    def image_shape(self) -> tuple[int, int, int] | None:
        """``(H, W, 3)`` of the frames (None: no image keys)."""
        return tuple(next(iter(self._images.values())).shape[1:]) if self._images else None  # type: ignore[return-value]

    def __len__(self) -> int:
        return int(self._sample_step.shape[0])

    def __getitem__(self, index: int) -> dict[str, dict[str, torch.Tensor] | torch.Tensor]:
        """``{"obs": {key: (To, D)}, "action": (T_H, action_dim)}``, float32, raw values (frames
        ``(To, H, W, 3)`` uint8)."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for dataset of {len(self)} samples")
        index = int(index) % len(self)
        ep = int(self._sample_episode[index])
        t = int(self._sample_step[index])
        length = int(self.episode_lengths[ep])
        start = self._starts[ep]
        oi = start + obs_indices(t, self.obs_horizon, length)
        ci = start + chunk_indices(t, self.pred_horizon, length)
        return self._window(oi, ci)

    def _window(self, oi: np.ndarray, ci: np.ndarray) -> dict[str, dict[str, torch.Tensor] | torch.Tensor]:
        obs = {k: torch.from_numpy(v[oi]) for k, v in self._obs.items()}
        obs.update({k: torch.from_numpy(v[oi]) for k, v in self._images.items()})
        return {"obs": obs, ACTION_KEY: torch.from_numpy(self._actions[ci])}

    def batch(self, indices: np.ndarray | torch.Tensor) -> dict[str, dict[str, torch.Tensor] | torch.Tensor]:
        """Vectorised ``__getitem__`` over ``(B,)`` indices: ``{"obs": {key: (B, To, D)}, "action": (B, T_H, A)}``."""
        idx = np.asarray(indices, dtype=np.int64)
        if idx.ndim != 1 or (idx.size and (idx.min() < 0 or idx.max() >= len(self))):
            raise IndexError(f"batch indices must be 1-D in [0, {len(self)}), got shape {idx.shape}")
        ep = self._sample_episode[idx]
        t = self._sample_step[idx]
        length = self.episode_lengths[ep]
        start = self._starts[ep]
        oi = start[:, None] + obs_indices_at(t, self.obs_horizon, length)  # (B, To)
        ci = start[:, None] + chunk_indices_at(t, self.pred_horizon, length)  # (B, T_H)
        return self._window(oi, ci)  # images: (B, To, H, W, 3) uint8

    def frames(self) -> dict[str, np.ndarray]:
        """Every frame of the split, ``{key: (N, D)}`` for each low-dim obs key and ``"action"``
        (copies; what the normaliser is fitted on, so without the images)."""
        out = {k: v.copy() for k, v in self._obs.items()}
        out[ACTION_KEY] = self._actions.copy()
        return out


def fit_normalizer(dataset: SequenceDataset, min_range: float = 1e-4,
                   quat_refs: QuatRefs = ()) -> MinMaxNormalizer:
    """Min–max statistics over all frames of the dataset's split (obs keys and ``"action"``), with
    the quaternions ``quat_refs`` names on their hemispheres as the policy will see them.

    Fit on frames rather than windows, so padded repeats at episode edges do not weigh in.
    """
    frames = {k: canonical_quats(v, k, quat_refs) for k, v in dataset.frames().items()}
    return MinMaxNormalizer.fit(frames, min_range=min_range)
