"""Diffusion Policy's conditional 1-D temporal UNet (Chi et al. 2023, §III-C, "CNN-based").

The noise-prediction network ``ε_θ(A^k, k, O)``: a 1-D UNet over the chunk's time axis whose
every residual block is FiLM-conditioned (per-channel scale and bias) on the diffusion-step
embedding concatenated with the flattened observation history. Structure as in the reference
implementation, so parameter counts and results are comparable:

    down: per level 2 residual blocks, then a stride-2 conv (all levels but the last)
    mid:  2 residual blocks at the coarsest level
    up:   per level concat skip -> 2 residual blocks -> transposed conv (x2 in time)
    head: Conv1d block + 1x1 conv to the action width

As in the reference, the up path consumes the skips of the ``len(down_dims) - 1`` coarsest
levels only; the finest level's features reach the head through the down/up path alone.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import torch
from einops import rearrange
from torch import nn

from sahorizon.config import check_fields


@dataclass(frozen=True)
class UNetConfig:
    """``down_dims``: channels per level (the time axis halves between levels);
    ``step_embed_dim``: width of the diffusion-step embedding."""

    down_dims: tuple[int, ...] = (64, 128, 256)
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 128

    def __post_init__(self) -> None:
        object.__setattr__(self, "down_dims", tuple(self.down_dims))
        if not self.down_dims:
            raise ValueError("down_dims must list at least one level")
        for name in ("kernel_size", "n_groups", "step_embed_dim"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"UNetConfig.{name} must be a positive int, got {value!r}")
        for d in self.down_dims:
            if isinstance(d, bool) or not isinstance(d, int) or d < 1:
                raise ValueError(f"UNetConfig.down_dims must be positive ints, got {self.down_dims}")
            if d % self.n_groups:
                raise ValueError(f"UNetConfig.down_dims {self.down_dims}: {d} is not divisible by n_groups={self.n_groups}")
        if self.kernel_size % 2 == 0:
            raise ValueError(f"UNetConfig.kernel_size must be odd (same-length convs), got {self.kernel_size}")
        if self.step_embed_dim % 2 or self.step_embed_dim < 4:
            raise ValueError(f"UNetConfig.step_embed_dim must be even and >= 4 (sin/cos halves), got {self.step_embed_dim}")

    @property
    def time_divisor(self) -> int:
        """The chunk length must be a multiple of this (one halving per level but the last)."""
        return 2 ** (len(self.down_dims) - 1)

    def check_horizon(self, horizon: int) -> None:
        if horizon % self.time_divisor:
            raise ValueError(
                f"time axis length {horizon} must be divisible by 2**(len(down_dims)-1) = {self.time_divisor} "
                f"for down_dims {self.down_dims} (each level but the last halves it)"
            )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["down_dims"] = list(self.down_dims)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> UNetConfig:
        check_fields(cls, data)
        return cls(**{**data, "down_dims": tuple(data.get("down_dims", cls.down_dims))})


PAPER = UNetConfig(down_dims=(256, 512, 1024))
"""Diffusion Policy's published CNN widths (≈63.5M parameters on low-dim Lift, vs ≈4.6M for the default)."""


class SinusoidalStepEmbedding(nn.Module):
    """``(B,)`` diffusion steps -> ``(B, dim)`` ``[sin, cos]`` features at geometric frequencies."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / (half - 1))
        # Not persistent: derived from dim, so checkpoints hold learned weights only.
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, steps: torch.Tensor) -> torch.Tensor:
        angles = steps.to(self.freqs.dtype)[:, None] * self.freqs[None, :]  # (B, half)
        return torch.cat([angles.sin(), angles.cos()], dim=-1)  # (B, dim)


class Conv1dBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish, length-preserving: ``(B, C_in, T) -> (B, C_out, T)``."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, n_groups: int) -> None:
        super().__init__(
            nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, c_out),
            nn.Mish(),
        )


class FiLMResidualBlock(nn.Module):
    """Two conv blocks; the condition sets a per-channel scale and bias between them (FiLM)."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel_size: int, n_groups: int) -> None:
        super().__init__()
        self.block1 = Conv1dBlock(c_in, c_out, kernel_size, n_groups)
        self.block2 = Conv1dBlock(c_out, c_out, kernel_size, n_groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.residual = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """``x (B, C_in, T)``, ``cond (B, cond_dim)`` -> ``(B, C_out, T)``."""
        scale, bias = rearrange(self.film(cond), "b (two c) -> two b c 1", two=2)
        h = scale * self.block1(x) + bias
        return self.block2(h) + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """``ε_θ``: noisy chunk, diffusion step, observation condition -> same-shape prediction."""

    def __init__(self, action_dim: int, global_cond_dim: int, config: UNetConfig = UNetConfig()) -> None:
        super().__init__()
        if action_dim < 1 or global_cond_dim < 0:
            raise ValueError(f"need action_dim >= 1 and global_cond_dim >= 0, got {action_dim} and {global_cond_dim}")
        self.config = config
        self.action_dim = action_dim
        self.global_cond_dim = global_cond_dim
        e, k, g = config.step_embed_dim, config.kernel_size, config.n_groups
        self.step_encoder = nn.Sequential(
            SinusoidalStepEmbedding(e), nn.Linear(e, 4 * e), nn.Mish(), nn.Linear(4 * e, e)
        )
        cond_dim = e + global_cond_dim

        def block(c_in: int, c_out: int) -> FiLMResidualBlock:
            return FiLMResidualBlock(c_in, c_out, cond_dim, k, g)

        dims = (action_dim, *config.down_dims)
        levels = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList()
        for i, (c_in, c_out) in enumerate(levels):
            last = i == len(levels) - 1
            self.down.append(
                nn.ModuleList([
                    block(c_in, c_out),
                    block(c_out, c_out),
                    nn.Conv1d(c_out, c_out, 3, stride=2, padding=1) if not last else nn.Identity(),
                ])
            )
        mid = config.down_dims[-1]
        self.mid = nn.ModuleList([block(mid, mid), block(mid, mid)])
        self.up = nn.ModuleList()
        for c_in, c_out in reversed(levels[1:]):
            # Input: the coarser features (c_out channels) concatenated with the skip (c_out).
            self.up.append(
                nn.ModuleList([
                    block(2 * c_out, c_in),
                    block(c_in, c_in),
                    nn.ConvTranspose1d(c_in, c_in, 4, stride=2, padding=1),
                ])
            )
        first = config.down_dims[0]
        self.head = nn.Sequential(Conv1dBlock(first, first, k, g), nn.Conv1d(first, action_dim, 1))

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | int, global_cond: torch.Tensor) -> torch.Tensor:
        """``sample (B, T, A)``, ``timestep (B,)`` or scalar, ``global_cond (B, C)`` -> ``(B, T, A)``."""
        if sample.ndim != 3 or sample.shape[-1] != self.action_dim:
            raise ValueError(f"sample must have shape (B, T, {self.action_dim}), got {tuple(sample.shape)}")
        batch, horizon = sample.shape[:2]
        self.config.check_horizon(horizon)
        if global_cond.shape != (batch, self.global_cond_dim):
            raise ValueError(f"global_cond must have shape ({batch}, {self.global_cond_dim}), got {tuple(global_cond.shape)}")
        steps = torch.as_tensor(timestep, device=sample.device)
        if steps.ndim == 0:
            steps = steps.expand(batch)
        elif steps.shape != (batch,):
            raise ValueError(f"timestep must be a scalar or have shape ({batch},), got {tuple(steps.shape)}")
        cond = torch.cat([self.step_encoder(steps), global_cond.to(sample.dtype)], dim=-1)  # (B, E + C)

        x = rearrange(sample, "b t a -> b a t")
        skips = []
        for res1, res2, downsample in self.down:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res(x, cond)
        for res1, res2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)  # (B, 2C, T_level)
            x = upsample(res2(res1(x, cond), cond))
        return rearrange(self.head(x), "b a t -> b t a")
