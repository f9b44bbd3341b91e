"""The Spatial Attention forecaster ``Att_φ(A_t, o_t) -> [Att_t .. Att_{t+T_H-1}]`` (paper eq. 20).

A small transformer encoder over ``1 + T_H`` tokens: one for the observation features ``x_t``
(:mod:`sahorizon.attention.features`), one per action of the chunk ``A_t`` (10-D rot6d, with a
learned position embedding), and a linear head on each action token. The output at action
token ``i`` is the forecast ``Att_{t+i}`` (aligned with ``a_{t+i}``, timeline.py).

Targets are learned in log space, standardised: ``y = (log(Att + eps) − μ) / s``. SA spans
orders of magnitude along a demonstration (transit vs grasp), and a squared error on raw values
would fit the peaks only. ``eps`` (default: 1 % of the median label) keeps ``log`` finite where a
label is ~0. ``predict`` returns SA again (``exp(y s + μ) − eps``, floored at 0).

**At run time** (``predict``, once per chunk) the normalisation, the network and the decoding run as
one TorchScript trace of :class:`_RawPath`, made on the first call in eval mode and kept beside the
module (never in its state dict or a pickle): the eager path's Python overhead cost as much as
the network itself, and a one-step Consistency Policy samples a chunk in ~7 ms (issue H wants the
rule under 10 % of that). Same weights, same numbers (bit for bit on the shipped forecasters, any
batch); training and ``forward`` stay eager. ``torch.export`` and ``torch.compile`` ran this
network slower than the trace on this CPU.

Saved like policies: ``model.safetensors`` (weights, normaliser statistics, target statistics)
and ``config.json`` (the config and the feature map), loadable without training code.
"""

from __future__ import annotations

import threading
import warnings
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

_TRACE_LOCK = threading.Lock()  # one trace per forecaster, even when threads share it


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
        mu, s, eps = self.target_stats.unbind(0)
        return (torch.log(att + eps) - mu) / s

    def decode_targets(self, y: torch.Tensor) -> torch.Tensor:
        mu, s, eps = self.target_stats.unbind(0)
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
        x = torch.as_tensor(np.asarray(x), dtype=torch.float32)
        if x.ndim != 2 or x.shape[1] != self.config.obs_dim:
            raise ValueError(f"features must have shape (B, {self.config.obs_dim}), got {tuple(x.shape)}")
        a = torch.as_tensor(actions_to_rot6d(chunk), dtype=torch.float32)  # (B, T_H, 10)
        with torch.inference_mode():  # lighter than no_grad: this runs once per chunk at run time
            path = self._raw_path() if not self.training else _RawPath(self)
            return path(x, a).double().numpy()

    def _raw_path(self) -> torch.jit.ScriptModule:
        """The traced run-time path (module docstring), made once."""
        traced = self.__dict__.get("_traced")
        if traced is None:
            with _TRACE_LOCK:
                traced = self.__dict__.get("_traced")
                if traced is None:
                    example = (torch.zeros(1, self.config.obs_dim), torch.zeros(1, self.config.pred_horizon,
                                                                                 self.config.action_dim))
                    with torch.no_grad(), warnings.catch_warnings():  # records the fused inference kernels
                        warnings.simplefilter("ignore", DeprecationWarning)  # torch 2.13 deprecates tracing
                        # the normaliser's width check reads shapes, which are fixed for a forecaster
                        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning,
                                                module="sahorizon.data.normalizer")
                        traced = torch.jit.trace(_RawPath(self), example, check_trace=False)
                    self.__dict__["_traced"] = traced  # a plain attribute: not a submodule, not in the state dict
        return traced

    def __getstate__(self) -> dict[str, Any]:
        """Pickles and deep copies (the EMA copy) leave the trace behind; the copy traces its own."""
        state = self.__dict__.copy()
        state.pop("_traced", None)
        return state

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


class _RawPath(nn.Module):
    """Raw features ``(B, D_x)`` and rot6d chunks ``(B, T_H, 10)`` -> SA ``(B, T_H)``: the forecaster's
    normaliser, network and decoding. Shares its weights (a trace of it follows them)."""

    def __init__(self, forecaster: Forecaster) -> None:
        super().__init__()
        self.net = forecaster

    def forward(self, x: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        xn, an = self.net.normalizer.normalize("obs", x), self.net.normalizer.normalize("action", actions)
        return self.net.decode_targets(self.net(xn, an))  # (B, T_H)
