"""The observation vector in which Spatial Attention is measured (DESIGN.md, "Spatial Attention").

``x_t = (o_{t-1}, o_t)``: the stacked history of the configured keys, oldest first, with every
quaternion's sign canonicalised (q ≡ −q) against a reference fitted on the data, and a floor on
each dimension's range for the estimator's min–max normalisation, by physical kind:

- positions (m): ``pos_min_range`` (default 2 cm, i.e. a normalised unit of at least 1 cm),
- quaternion components: ``quat_min_range`` (default 0.1, a unit of at least 0.05),
- anything else (gripper fingers, flags): ``other_min_range``.

Why: per-dimension min–max makes near-constant dimensions huge (the gripper quaternion barely
varies yet carried a third of SA in the planning probe), and the sign of a quaternion is not
physical: a flip would read as an enormous observation change. The reference is the average
orientation (principal eigenvector of ``Σ q qᵀ``), not ``w ≥ 0``: a top-down gripper has
``w ≈ 0``, where that rule would flip back and forth.

Which components of ``object`` are positions and quaternions follows the task's observable
list (:mod:`sahorizon.tasks`): names ending in ``_pos`` are 3-D, ``_quat`` 4-D (xyzw).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from sahorizon.config import check_fields
from sahorizon.data.rotation import mean_quaternion, to_hemisphere
from sahorizon.tasks import LOW_DIM_KEYS, obs_layout
from sahorizon.timeline import chunk_index_matrix, obs_index_matrix

Kind = str  # "pos", "quat" or "other" (tasks.obs_layout)


@dataclass(frozen=True)
class FeatureConfig:
    keys: tuple[str, ...] = LOW_DIM_KEYS
    obs_horizon: int = 2
    pos_min_range: float = 0.02
    quat_min_range: float = 0.1
    other_min_range: float = 0.01

    def __post_init__(self) -> None:
        object.__setattr__(self, "keys", tuple(self.keys))
        if not self.keys:
            raise ValueError("FeatureConfig.keys must name at least one observation key")
        if self.obs_horizon < 1:
            raise ValueError(f"obs_horizon must be >= 1, got {self.obs_horizon}")
        for name in ("pos_min_range", "quat_min_range", "other_min_range"):
            if getattr(self, name) <= 0:
                raise ValueError(f"FeatureConfig.{name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True)
class FeatureMap:
    """Fitted feature map: layout per key and the quaternion sign references."""

    config: FeatureConfig
    dims: tuple[tuple[str, int], ...]  # (key, width) in order
    task: str | None = None
    layouts: tuple[tuple[tuple[Kind, int], ...], ...] = ()
    quat_refs: tuple[tuple[float, float, float, float], ...] = field(default=())  # one per quaternion, in order

    @classmethod
    def fit(cls, frames: Mapping[str, np.ndarray], config: FeatureConfig | None = None,
            task: str | None = None) -> FeatureMap:
        """From all frames ``{key: (N, D)}`` of the training demos."""
        config = config or FeatureConfig()
        missing = [k for k in config.keys if k not in frames]
        if missing:
            raise KeyError(f"frames lack observation keys {missing}; have {sorted(frames)}")
        dims = tuple((k, int(np.asarray(frames[k]).shape[1])) for k in config.keys)
        layouts = tuple(tuple(obs_layout(k, d, task)) for k, d in dims)
        refs = []
        for (key, _), layout in zip(dims, layouts):
            col = 0
            for kind, width in layout:
                if kind == "quat":
                    q = np.asarray(frames[key], dtype=np.float64)[:, col:col + 4]
                    refs.append(tuple(float(v) for v in mean_quaternion(q)))
                col += width
        return cls(config, dims, task, layouts, tuple(refs))

    @property
    def frame_dim(self) -> int:
        return sum(d for _, d in self.dims)

    @property
    def dim(self) -> int:
        """Width of ``x``: ``obs_horizon * frame_dim``."""
        return self.config.obs_horizon * self.frame_dim

    def frame(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """``{key: (..., D)}`` -> ``(..., frame_dim)`` with canonical quaternion signs."""
        parts, q = [], 0
        for (key, dim), layout in zip(self.dims, self.layouts):
            x = np.array(obs[key], dtype=np.float64)
            if x.shape[-1] != dim:
                raise ValueError(f"observation {key!r} has width {x.shape[-1]}; the feature map expects {dim}")
            col = 0
            for kind, width in layout:
                if kind == "quat":
                    x[..., col:col + 4] = to_hemisphere(x[..., col:col + 4], np.asarray(self.quat_refs[q]))
                    q += 1
                col += width
            parts.append(x)
        return np.concatenate(parts, axis=-1)

    def episode(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """An episode's ``{key: (T, D)}`` -> ``(T, dim)``: ``x_t`` for every step (start padded)."""
        frames = self.frame(obs)  # (T, F)
        length = len(frames)
        idx = obs_index_matrix(length, self.config.obs_horizon)  # (T, To)
        return frames[idx].reshape(length, -1)

    def history(self, obs_history: Mapping[str, np.ndarray]) -> np.ndarray:
        """The executor's ``{key: (To, D)}`` (or batched ``(B, To, D)``) -> ``(dim,)`` / ``(B, dim)``."""
        frames = self.frame(obs_history)  # (..., To, F)
        if frames.shape[-2] != self.config.obs_horizon:
            raise ValueError(f"history has {frames.shape[-2]} frames; the feature map stacks {self.config.obs_horizon}")
        return frames.reshape(*frames.shape[:-2], -1)

    def min_range(self) -> np.ndarray:
        """``(dim,)`` floor on each feature's range, by physical kind, repeated per history frame."""
        c = self.config
        floor = {"pos": c.pos_min_range, "quat": c.quat_min_range, "other": c.other_min_range}
        per_frame = np.concatenate([np.full(w, floor[kind]) for layout in self.layouts for kind, w in layout])
        return np.tile(per_frame, c.obs_horizon)

    def groups(self) -> list[tuple[str, list[int]]]:
        """Named column groups of ``x`` (e.g. ``"object[0:3] pos"``), each over all history frames."""
        groups: list[tuple[str, list[int]]] = []
        col = 0
        for (key, _), layout in zip(self.dims, self.layouts):
            start = 0
            for kind, width in layout:
                label = f"{key}[{start}:{start + width}] {kind}" if len(layout) > 1 else key
                cols = [c + k * self.frame_dim for k in range(self.config.obs_horizon) for c in range(col, col + width)]
                groups.append((label, cols))
                col += width
                start += width
        return groups

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FeatureMap:
        check_fields(cls, data)
        config = FeatureConfig(**data["config"])
        return cls(config, tuple((k, int(d)) for k, d in data["dims"]), data.get("task"),
                   tuple(tuple((kind, int(w)) for kind, w in layout) for layout in data["layouts"]),
                   tuple(tuple(float(v) for v in ref) for ref in data["quat_refs"]))


def action_windows(actions: np.ndarray, window: int) -> np.ndarray:
    """``(T, A)`` -> ``(T, window * A)``: ``[a_t .. a_{t+w-1}]`` per step, the end padded (timeline)."""
    length = len(actions)
    return actions[chunk_index_matrix(length, window)].reshape(length, -1)


def group_shares(groups: Sequence[tuple[str, Sequence[int]]], values: np.ndarray) -> dict[str, float]:
    """Share of ``values`` ``(N, dim)`` (squared gradients) per named column group."""
    total = float(values.sum())
    return {name: float(values[:, list(cols)].sum()) / total if total > 0 else 0.0 for name, cols in groups}
