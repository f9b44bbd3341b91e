"""What every action-chunking policy looks like from the outside (DESIGN.md, style 4).

A policy maps an observation history ``o_{t-To+1..t}`` to a whole chunk
``A_t = [a_t .. a_{t+T_H-1}]`` (timeline.py) in the environment's action space: un-normalised,
``[pos(3), axis_angle(3), gripper(1)]``, ready for the OSC controller. Policies keep no action
queue and no episode state; the executor decides how many actions of a chunk to execute.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

ENV_ACTION_DIM = 7  # [pos(3), axis_angle(3), gripper(1)], robosuite's absolute OSC pose action

ObsDims = tuple[tuple[str, int], ...]


def freeze_obs_dims(obs_keys: tuple[str, ...], obs_dims: Mapping[str, int] | Iterable[tuple[str, int]]) -> ObsDims:
    """Validate ``obs_dims`` against ``obs_keys`` and return ``((key, dim), ...)`` in ``obs_keys`` order.

    Why pairs rather than a dict: frozen dataclasses must stay hashable and immutable;
    ``dict(spec.obs_dims)`` gives the mapping back.
    """
    if not obs_keys:
        raise ValueError("obs_keys must name at least one observation key")
    if len(set(obs_keys)) != len(obs_keys):
        raise ValueError(f"obs_keys has duplicates: {list(obs_keys)}")
    pairs = list(obs_dims.items()) if isinstance(obs_dims, Mapping) else [tuple(p) for p in obs_dims]
    dims: dict[str, int] = {}
    for pair in pairs:
        if len(pair) != 2:
            raise ValueError(f"obs_dims entries must be (key, dim) pairs, got {pair!r}")
        key, dim = pair
        if key in dims:
            raise ValueError(f"obs_dims names {key!r} twice")
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
            raise ValueError(f"obs_dims[{key!r}] must be a positive int, got {dim!r}")
        dims[key] = int(dim)
    missing = [k for k in obs_keys if k not in dims]
    extra = [k for k in dims if k not in obs_keys]
    if missing or extra:
        raise ValueError(f"obs_dims must have exactly the obs_keys {list(obs_keys)}: missing {missing}, unexpected {extra}")
    return tuple((k, dims[k]) for k in obs_keys)


@dataclass(frozen=True)
class PolicySpec:
    """Inputs and outputs of a chunk policy.

    ``obs_dims`` accepts a mapping or ``(key, dim)`` pairs and is stored as pairs in ``obs_keys``
    order; ``action_dim`` is the *environment's* action width (7), whatever the policy's
    internal representation (e.g. 10-D rot6d) is.
    """

    obs_keys: tuple[str, ...]
    obs_dims: ObsDims
    obs_horizon: int
    pred_horizon: int
    action_dim: int = ENV_ACTION_DIM
    # a vision policy's cameras: it also reads obs "<camera>_image", (H, W, 3) uint8 frames of image_size
    cameras: tuple[str, ...] = ()
    image_size: int = 84

    def __post_init__(self) -> None:
        object.__setattr__(self, "obs_keys", tuple(self.obs_keys))
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "obs_dims", freeze_obs_dims(self.obs_keys, self.obs_dims))
        for name in ("obs_horizon", "pred_horizon", "action_dim"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")

    @property
    def image_keys(self) -> tuple[str, ...]:
        """The frames' observation keys, one per camera (robomimic's ``<camera>_image``)."""
        return tuple(f"{c}_image" for c in self.cameras)

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Every observation key the policy reads: the low-dim ones, then the frames'."""
        return self.obs_keys + self.image_keys

    def obs_dim(self, key: str) -> int:
        """Width ``D`` of observation ``key``."""
        for k, d in self.obs_dims:
            if k == key:
                return d
        raise KeyError(f"policy takes no observation {key!r}; it takes {', '.join(self.obs_keys)}")

    @property
    def total_obs_dim(self) -> int:
        """Sum of all keys' widths: the per-frame feature size."""
        return sum(d for _, d in self.obs_dims)


@dataclass(frozen=True)
class SamplingTrace:
    """What a sampler saw while producing a chunk, for horizon rules that read it (DESIGN.md).

    ``denoised``: the clean-action estimate after each denoising step, ``(K, B, T_H, 7)`` in env
    space (for diffusion: the scheduler's ``pred_original_sample``; a 1-step sampler has K = 1).
    ``info``: anything else a policy family records (e.g. the timesteps).
    """

    denoised: np.ndarray
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TracedChunk:
    """``predict_chunk(..., trace=True)``: the chunk ``(B, T_H, 7)`` and its sampling trace."""

    actions: torch.Tensor
    trace: SamplingTrace


@runtime_checkable
class ChunkPolicy(Protocol):
    """A policy that returns whole action chunks and holds no per-episode state."""

    spec: PolicySpec

    def predict_chunk(
        self,
        obs: Mapping[str, np.ndarray | torch.Tensor],
        generator: torch.Generator | None = None,
        trace: bool = False,
        *,
        prefix: np.ndarray | torch.Tensor | None = None,
        prefix_until: float = 1.0,
    ) -> torch.Tensor | TracedChunk:
        """``{key: (B, To, D)}`` raw observations -> ``(B, T_H, 7)`` env actions (un-normalised, axis-angle).

        Extra keys in ``obs`` are ignored; ``generator`` seeds every random draw of the call.
        With ``trace=True`` a :class:`TracedChunk` (the same actions and what the sampler saw).
        ``prefix`` ``(B, P, 7)``: env actions the chunk's first P steps are tied to (coherence
        mode ``inpaint``, :mod:`sahorizon.coherence`); a family that cannot condition on a prefix
        raises ``TypeError`` for it. ``prefix_until``: the share of sampling it is imposed for.
        """
        ...
