"""A noise-conditional score model of observations, with and without an action condition.

One network gives both scores that Spatial Attention needs (paper eq. 17, Bayes' rule):
``∇_x log p_σ(x | c)`` with the action window ``c`` as condition, and ``∇_x log p_σ(x)`` with a
learned null condition in its place (classifier-free-guidance style; DESIGN.md allows one
network or two). Continuous VE SDE: ``x_σ = x + σ z``, σ log-uniform in ``[sigma_min,
sigma_max]`` during training, denoising score matching.

Parametrisation: Karras et al. 2022's preconditioning of a denoiser
``D(x; σ, c) = c_skip x + c_out F(c_in x, log σ, c)`` with the score ``(D − x) / σ²``. It keeps
the network's input and target at unit scale at every σ, which is what lets a small MLP fit the
sharp, small-σ scores at which SA is read (with a plain ε-prediction the probe under-estimated
SA 2–3×). The loss weight makes the DSM objective equal to ``σ²``-weighted score matching per
σ up to a constant (``λ(σ) = 1 / c_out²``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from sahorizon.config import check_fields


@dataclass(frozen=True)
class ScoreNetConfig:
    """``obs_dim``: width of the (normalised) observation vector ``x``; ``cond_dim``: width of the
    (normalised, flattened) action window; ``sigma_data``: the data's scale in normalised units."""

    obs_dim: int
    cond_dim: int
    hidden: int = 512
    depth: int = 4
    fourier_dim: int = 64
    sigma_min: float = 0.02
    sigma_max: float = 10.0
    sigma_data: float = 0.5

    def __post_init__(self) -> None:
        for name in ("obs_dim", "cond_dim", "hidden", "depth", "fourier_dim"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ScoreNetConfig.{name} must be a positive int, got {value!r}")
        if self.fourier_dim % 2:
            raise ValueError(f"ScoreNetConfig.fourier_dim must be even (sin/cos halves), got {self.fourier_dim}")
        if not 0 < self.sigma_min < self.sigma_max:
            raise ValueError(f"need 0 < sigma_min < sigma_max, got {self.sigma_min}, {self.sigma_max}")
        if self.sigma_data <= 0:
            raise ValueError(f"sigma_data must be positive, got {self.sigma_data}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScoreNetConfig:
        check_fields(cls, data)
        return cls(**data)


class FourierEmbedding(nn.Module):
    """``log σ`` -> ``(B, fourier_dim)`` sin/cos features at fixed log-spaced frequencies."""

    def __init__(self, dim: int, max_period: float = 100.0) -> None:
        super().__init__()
        freqs = torch.exp(torch.linspace(0.0, math.log(max_period), dim // 2))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, log_sigma: torch.Tensor) -> torch.Tensor:
        angles = log_sigma[:, None] * self.freqs[None]  # (B, dim/2)
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ScoreNet(nn.Module):
    """Residual MLP denoiser; ``score(x, σ, c)`` with ``c=None`` (or rows masked) = unconditional."""

    def __init__(self, config: ScoreNetConfig) -> None:
        super().__init__()
        self.config = config
        h = config.hidden
        self.embed_sigma = nn.Sequential(FourierEmbedding(config.fourier_dim), nn.Linear(config.fourier_dim, h), nn.SiLU())
        self.embed_cond = nn.Linear(config.cond_dim, h)
        self.null_cond = nn.Parameter(torch.zeros(h))  # the learned "no action" condition
        self.inp = nn.Linear(config.obs_dim, h)
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.LayerNorm(h), nn.Linear(h, h), nn.SiLU(), nn.Linear(h, h)) for _ in range(config.depth)
        )
        self.film = nn.ModuleList(nn.Linear(h, 2 * h) for _ in range(config.depth))
        self.out = nn.Sequential(nn.LayerNorm(h), nn.Linear(h, config.obs_dim))
        nn.init.zeros_(self.out[-1].weight)
        nn.init.zeros_(self.out[-1].bias)

    def _context(self, sigma: torch.Tensor, cond: torch.Tensor | None, use_cond: torch.Tensor | None) -> torch.Tensor:
        ctx = self.embed_sigma(sigma.log())  # (B, h)
        null = self.null_cond.expand_as(ctx)
        if cond is None:
            return ctx + null
        c = self.embed_cond(cond)  # (B, h)
        if use_cond is not None:
            c = torch.where(use_cond[:, None], c, null)
        return ctx + c

    def denoise(self, x: torch.Tensor, sigma: torch.Tensor, cond: torch.Tensor | None = None,
                use_cond: torch.Tensor | None = None) -> torch.Tensor:
        """``D(x; σ, c)``: ``x`` ``(B, obs_dim)``, ``sigma`` ``(B,)``, ``cond`` ``(B, cond_dim)`` or None,
        ``use_cond`` ``(B,)`` bool (False rows use the null condition). Returns ``(B, obs_dim)``."""
        sd = self.config.sigma_data
        s = sigma[:, None]
        c_skip = sd**2 / (s**2 + sd**2)
        c_out = s * sd / (s**2 + sd**2).sqrt()
        c_in = 1.0 / (s**2 + sd**2).sqrt()
        return c_skip * x + c_out * self.network(c_in * x, sigma, cond, use_cond)

    def network(self, u: torch.Tensor, sigma: torch.Tensor, cond: torch.Tensor | None = None,
                use_cond: torch.Tensor | None = None) -> torch.Tensor:
        """``F(u; σ, c)`` ``(B, obs_dim)``, the learned part of ``D`` on the scaled input ``u = c_in x``."""
        ctx = self._context(sigma, cond, use_cond)
        h = self.inp(u)
        for block, film in zip(self.blocks, self.film):
            scale, shift = film(ctx).chunk(2, dim=-1)
            h = h + block(h) * (1 + scale) + shift
        return self.out(h)

    def jacobian_penalty(self, x: torch.Tensor, sigma: torch.Tensor, cond: torch.Tensor | None,
                         use_cond: torch.Tensor | None = None, generator: torch.Generator | None = None) -> torch.Tensor:
        """``E ||∂F/∂u||_F² / obs_dim`` at the noisy inputs ``x`` ``(B, obs_dim)``: how steeply the learned
        field bends with the observation, by Hutchinson's estimator (one Gaussian probe per row,
        ``||(∂F/∂u)ᵀ v||²``), differentiable in the weights. A scalar."""
        sd = self.config.sigma_data
        u = (x / (sigma[:, None] ** 2 + sd**2).sqrt()).detach().requires_grad_(True)
        out = self.network(u, sigma, cond, use_cond)
        probe = torch.randn(out.shape, generator=generator)
        (grad,) = torch.autograd.grad((out * probe).sum(), u, create_graph=True)
        return (grad**2).sum(dim=-1).mean() / out.shape[-1]

    def score(self, x: torch.Tensor, sigma: torch.Tensor, cond: torch.Tensor | None = None,
              use_cond: torch.Tensor | None = None) -> torch.Tensor:
        """``∇_x log p_σ(x | c)`` ``(B, obs_dim)`` (unconditional where there is no condition)."""
        return (self.denoise(x, sigma, cond, use_cond) - x) / sigma[:, None] ** 2

    def loss_weight(self, sigma: torch.Tensor) -> torch.Tensor:
        """``λ(σ) = 1 / c_out²`` ``(B,)``: unit-scale regression target at every σ."""
        sd = self.config.sigma_data
        return (sigma**2 + sd**2) / (sigma * sd) ** 2

    def sample_sigma(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``(n,)`` noise levels, log-uniform in ``[sigma_min, sigma_max]``."""
        lo, hi = math.log(self.config.sigma_min), math.log(self.config.sigma_max)
        u = torch.rand(n, generator=generator)
        return torch.exp(lo + (hi - lo) * u)

    def dsm_loss(self, x: torch.Tensor, sigma: torch.Tensor, noise: torch.Tensor, cond: torch.Tensor | None,
                 use_cond: torch.Tensor | None = None, reduce: bool = True) -> torch.Tensor:
        """Weighted denoising loss ``λ(σ) ||D(x + σ z; σ, c) − x||² / obs_dim``; per row if not ``reduce``."""
        denoised = self.denoise(x + sigma[:, None] * noise, sigma, cond, use_cond)
        per_row = self.loss_weight(sigma) * ((denoised - x) ** 2).mean(dim=-1)  # (B,)
        return per_row.mean() if reduce else per_row
