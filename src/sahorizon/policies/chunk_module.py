"""What the UNet chunk policies share (Diffusion Policy, Consistency Policy): normalised low-dim
observations flattened into the UNet's global condition, actions learned as ``[pos, rot6d,
gripper]`` and turned back into robosuite's 7-D axis-angle actions, and the checks on both.

A subclass sets ``self.config`` (with ``obs_keys``, ``obs_dims``, ``obs_horizon``, ``pred_horizon``,
``rot6d``, ``quat_refs``, ``action_dim`` and ``spec``), ``self.normalizer`` (:func:`check_normalizer`) and ``self.net``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from einops import rearrange
from torch import nn

from sahorizon.config import did_you_mean
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.data.rotation import actions_from_rot6d, actions_to_rot6d, canonical_quats, QuatRefs
from sahorizon.policies.base import ENV_ACTION_DIM, PolicySpec

ACTION_KEY = "action"  # the normaliser field of the actions, as in data/dataset.py


class ChunkModule(nn.Module):
    """The observation and action conversions of a UNet chunk policy (module docstring)."""

    config: Any
    normalizer: MinMaxNormalizer
    net: nn.Module

    @property
    def spec(self) -> PolicySpec:
        return self.config.spec

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def _as_tensor(self, x: np.ndarray | torch.Tensor, key: str) -> torch.Tensor:
        param = next(self.net.parameters())
        if isinstance(x, torch.Tensor):
            return x.to(device=param.device, dtype=param.dtype)
        arr = np.asarray(x)
        if not np.issubdtype(arr.dtype, np.number):
            raise TypeError(f"{key!r} must be numeric, got dtype {arr.dtype}")
        return torch.tensor(arr, device=param.device, dtype=param.dtype)

    def _encode_obs(self, obs: Mapping[str, np.ndarray | torch.Tensor], augment: bool = False,
                    generator: torch.Generator | None = None) -> torch.Tensor:
        """Normalise and flatten the history: ``{key: (B, To, D)}`` -> ``(B, To * sum D)``; a vision
        policy's frames ``{"<camera>_image": (B, To, H, W, 3)}`` add their features to each step
        (``augment``: random crops from ``generator``, for training)."""
        needed = self.spec.input_keys
        missing = [k for k in needed if k not in obs]
        if missing:
            raise KeyError(f"observation lacks {missing}; the policy needs {list(needed)}, got {sorted(obs)}")
        feats = []
        batch = None
        for key, dim in self.config.obs_dims:
            x = self._as_tensor(obs[key], key)
            if x.ndim != 3 or x.shape[1:] != (self.config.obs_horizon, dim):
                raise ValueError(
                    f"observation {key!r} must have shape (B, {self.config.obs_horizon}, {dim}), got {tuple(x.shape)}"
                )
            if batch is not None and x.shape[0] != batch:
                raise ValueError(f"observation {key!r} has batch size {x.shape[0]}, others have {batch}")
            batch = x.shape[0]
            feats.append(self.normalizer.normalize(key, canonical_quats(x, key, self.config.quat_refs)))
        vision = getattr(self, "vision", None)
        if vision is not None:
            seen = vision({k: obs[k] for k in self.spec.image_keys}, self.config.obs_horizon, augment=augment,
                          generator=generator)  # (B', To, cameras * F)
            if seen.shape[0] != batch:
                raise ValueError(f"the frames have batch size {seen.shape[0]}, the low-dim observations {batch}")
            feats.append(seen)
        return rearrange(torch.cat(feats, dim=-1), "b t d -> b (t d)")

    def _normalized_actions(self, batch: Mapping[str, Any], rows: int) -> torch.Tensor:
        """A training batch's ``"action"`` ``(B, T_H, A)`` (learned representation) -> normalised, checked."""
        actions = self._as_tensor(batch[ACTION_KEY], ACTION_KEY)
        expected = (rows, self.config.pred_horizon, self.config.action_dim)
        if tuple(actions.shape) != expected:
            hint = " (rot6d=True expects [pos, rot6d, gripper] actions)" if self.config.rot6d else ""
            raise ValueError(f"batch action must have shape {expected}{hint}, got {tuple(actions.shape)}")
        return self.normalizer.normalize(ACTION_KEY, actions)  # (B, T_H, A) in [-1, 1]

    def _normalized_prefix(self, prefix: np.ndarray | torch.Tensor, batch: int) -> torch.Tensor:
        """``(B, P, 7)`` env actions -> ``(B, P, A)`` in the sampler's normalised representation."""
        raw = prefix.detach().cpu().double().numpy() if isinstance(prefix, torch.Tensor) else np.asarray(prefix, np.float64)
        if raw.ndim != 3 or raw.shape[0] != batch or not 1 <= raw.shape[1] <= self.config.pred_horizon \
                or raw.shape[2] != ENV_ACTION_DIM:
            raise ValueError(f"prefix must have shape ({batch}, P <= {self.config.pred_horizon}, {ENV_ACTION_DIM}), "
                             f"got {raw.shape}")
        learned = actions_to_rot6d(raw) if self.config.rot6d else raw
        return self.normalizer.normalize(ACTION_KEY, self._as_tensor(learned, "prefix"))

    def _to_env_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """``(B, T_H, A)`` learned representation -> ``(B, T_H, 7)`` float32 env actions."""
        if not self.config.rot6d:
            return actions.float()
        # rotation.py works in float64 numpy; Gram–Schmidt wants the precision anyway.
        env = actions_from_rot6d(actions.detach().cpu().double().numpy())
        return torch.from_numpy(env).to(device=actions.device, dtype=torch.float32)

    def _unnormalized_env_actions(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, T_H, A)`` normalised learned actions -> ``(B, T_H, 7)`` env actions."""
        return self._to_env_actions(self.normalizer.unnormalize(ACTION_KEY, x))


def randn(shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """Standard normal draw on ``generator``'s device (so a CPU seed gives the same noise anywhere)."""
    gen_device = generator.device if generator is not None else device
    return torch.randn(shape, generator=generator, device=gen_device, dtype=dtype).to(device)


def rand(size: int, generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
    """``size`` uniform draws from ``[0, 1)`` on ``generator``'s device, moved to ``device``."""
    gen_device = generator.device if generator is not None else device
    return torch.rand(size, generator=generator, device=gen_device).to(device)


def randint(high: int, size: int, generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
    """``size`` draws from ``{0..high-1}`` on ``generator``'s device, moved to ``device``."""
    gen_device = generator.device if generator is not None else device
    return torch.randint(0, high, (size,), generator=generator, device=gen_device).to(device)


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}{did_you_mean(str(value), choices)}")


def check_quat_refs(refs: Any, obs_dims: Mapping[str, int]) -> QuatRefs:
    """``quat_refs`` as ``((key, start, (x, y, z, w)), ...)`` after checking each names a 4-wide slice of
    an observation key and a non-zero reference (a one-line error otherwise)."""
    out = []
    for item in refs:
        key, start, ref = item
        if key not in obs_dims:
            raise ValueError(f"quat_refs names key {key!r}, not among the observation keys {sorted(obs_dims)}")
        if isinstance(start, bool) or not isinstance(start, int) or not 0 <= start <= obs_dims[key] - 4:
            raise ValueError(f"quat_refs: a quaternion at {start!r} does not fit in {key!r} ({obs_dims[key]} dims)")
        ref = tuple(float(v) for v in ref)
        if len(ref) != 4 or not np.isfinite(ref).all() or np.linalg.norm(ref) < 0.5:
            raise ValueError(f"quat_refs: the reference of {key!r}[{start}:{start + 4}] must be a unit 4-vector, got {ref}")
        out.append((key, start, ref))
    return tuple(out)


def check_normalizer(config: Any, normalizer: MinMaxNormalizer) -> MinMaxNormalizer:
    """The normaliser restricted to the policy's fields, after checking each field and width.

    Why loud: a normaliser fit on other keys or on 7-D actions for a rot6d policy would
    otherwise feed silently wrong inputs (DESIGN.md, style 8). Extra fields are dropped.
    """
    if not isinstance(normalizer, MinMaxNormalizer):
        raise TypeError(f"normalizer must be a MinMaxNormalizer, got {type(normalizer).__name__}")
    needed = dict(config.obs_dims)
    needed[ACTION_KEY] = config.action_dim
    have = normalizer.dims
    missing = [k for k in needed if k not in have]
    if missing:
        raise KeyError(f"normaliser lacks field(s) {missing} needed by the policy; it has {sorted(have)}")
    for key, dim in needed.items():
        if have[key] != dim:
            what = f" (rot6d={config.rot6d}: {config.action_dim}-D actions)" if key == ACTION_KEY else ""
            raise ValueError(f"normaliser field {key!r} has {have[key]} dims, the policy expects {dim}{what}")
    return MinMaxNormalizer({k: normalizer.bounds(k) for k in needed})
