"""The Spatial Attention forecaster ``Att_φ(A_t, o_t) -> [Att_t .. Att_{t+T_H-1}]`` (paper eq. 20).

A small transformer encoder over ``1 + T_H`` tokens: one for the observation features ``x_t``
(:mod:`sahorizon.attention.features`), one per action of the chunk ``A_t`` (10-D rot6d, with a
learned position embedding), and a linear head on each action token. The output at action
token ``i`` is the forecast ``Att_{t+i}`` (aligned with ``a_{t+i}``, timeline.py).

Targets are learned in log space, standardised: ``y = (log(Att + eps) − μ) / s``. SA spans
orders of magnitude along a demonstration (transit vs grasp), and a squared error on raw values
would fit the peaks only. ``eps`` (default: 1 % of the median label) keeps ``log`` finite where a
label is ~0. ``predict`` returns SA again (``exp(y s + μ) − eps``, floored at 0).

Saved like policies: ``model.safetensors`` (weights, normaliser statistics, target statistics)
and ``config.json`` (the config and the feature map), loadable without training code.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sahorizon.attention.features import FeatureMap
from sahorizon.config import check_fields
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.data.rotation import actions_to_rot6d
from sahorizon.model_dir import load_model_dir, save_model_dir


@dataclass(frozen=True)
class ForecasterConfig:
    obs_dim: int  # width of x_t
    pred_horizon: int  # T_H
    action_dim: int = 10
    d_model: int = 64
    n_layers: int = 2
    n_heads: int = 4
    dropout: float = 0.0

    def __post_init__(self) -> None:
        for name in ("obs_dim", "pred_horizon", "action_dim", "d_model", "n_layers", "n_heads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ForecasterConfig.{name} must be a positive int, got {value!r}")
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} must be divisible by n_heads {self.n_heads}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ForecasterConfig:
        check_fields(cls, data)
        return cls(**data)


class Forecaster(nn.Module):
    def __init__(self, config: ForecasterConfig, features: FeatureMap, normalizer: MinMaxNormalizer,
                 target_stats: torch.Tensor) -> None:
        """``normalizer``: fields ``obs`` (D_x) and ``action`` (10); ``target_stats``: ``(3,)`` =
        (μ, s, eps) of the log-space targets."""
        super().__init__()
        if normalizer.dims != {"obs": config.obs_dim, "action": config.action_dim}:
            raise ValueError(f"normaliser widths {normalizer.dims} do not fit the forecaster "
                             f"(obs {config.obs_dim}, action {config.action_dim})")
        if features.dim != config.obs_dim:
            raise ValueError(f"feature map width {features.dim} differs from obs_dim {config.obs_dim}")
        self.config, self.features, self.normalizer = config, features, normalizer
        self.register_buffer("target_stats", torch.as_tensor(target_stats, dtype=torch.float32).clone())
        d = config.d_model
        self.obs_in = nn.Linear(config.obs_dim, d)
        self.act_in = nn.Linear(config.action_dim, d)
        self.pos = nn.Parameter(torch.zeros(1 + config.pred_horizon, d))
        nn.init.normal_(self.pos, std=0.02)
        layer = nn.TransformerEncoderLayer(d, config.n_heads, 4 * d, config.dropout, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, config.n_layers, enable_nested_tensor=False)
        self.head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 1))

    def forward(self, x: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Normalised ``x`` ``(B, D_x)`` and ``actions`` ``(B, T_H, 10)`` -> standardised log SA ``(B, T_H)``."""
        tokens = torch.cat([self.obs_in(x)[:, None], self.act_in(actions)], dim=1) + self.pos[None]
        return self.head(self.encoder(tokens)[:, 1:]).squeeze(-1)

    def encode_targets(self, att: torch.Tensor) -> torch.Tensor:
        mu, s, eps = self.target_stats
        return (torch.log(att + eps) - mu) / s

    def decode_targets(self, y: torch.Tensor) -> torch.Tensor:
        mu, s, eps = self.target_stats
        return (torch.exp(y * s + mu) - eps).clamp(min=0.0)

    def inputs(self, x: np.ndarray, chunk_rot6d: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw features ``(B, D_x)`` and rot6d chunks ``(B, T_H, 10)`` -> normalised tensors."""
        xn = self.normalizer.normalize("obs", torch.as_tensor(x, dtype=torch.float32))
        an = self.normalizer.normalize("action", torch.as_tensor(chunk_rot6d, dtype=torch.float32))
        return xn, an

    def predict(self, x: np.ndarray, chunk: np.ndarray) -> np.ndarray:
        """SA forecast ``(B, T_H)`` from raw features ``(B, D_x)`` and env chunks ``(B, T_H, 7)``."""
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 3 or chunk.shape[1:] != (self.config.pred_horizon, 7):
            raise ValueError(f"chunk must have shape (B, {self.config.pred_horizon}, 7), got {chunk.shape}")
        with torch.inference_mode():  # lighter than no_grad: this runs once per chunk at run time
            xn, an = self.inputs(x, actions_to_rot6d(chunk))
            return self.decode_targets(self(xn, an)).double().numpy()

    # ------------------------------------------------------------------ persistence

    def save(self, directory: str | Path) -> Path:
        """A model folder (:mod:`sahorizon.model_dir`): the net with its target statistics, the feature map."""
        meta = {"config": self.config.to_dict(), "features": self.features.to_dict()}
        return save_model_dir(directory, self.state_dict(), self.normalizer.state_dict(), meta)

    @classmethod
    def load(cls, directory: str | Path) -> Forecaster:
        meta, weights, norm_state = load_model_dir(directory, "forecaster", required=("config", "features"),
                                                   hint=" (train it with `sahorizon train forecaster`)")
        norm = MinMaxNormalizer.from_state_dict(norm_state)
        model = cls(ForecasterConfig.from_dict(meta["config"]), FeatureMap.from_dict(meta["features"]), norm,
                    weights["target_stats"])
        model.load_state_dict(weights, strict=True)
        return model.eval()
