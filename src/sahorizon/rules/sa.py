"""The Spatial Attention rule (paper eq. 21): forecast SA along the sampled chunk, then ``sa_horizon``."""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from sahorizon.attention.forecaster import Forecaster
from sahorizon.attention.vae import LATENT_KEY, FrameVAE
from sahorizon.horizon import sa_horizon, sa_rate
from sahorizon.policies.base import SamplingTrace
from sahorizon.rules.base import HorizonDecision, RuleSpec
from sahorizon.rules.threshold import offline_threshold


@dataclass(frozen=True)
class SAHorizon:
    """Stateless (the forecaster is only read), so one rule serves many episodes and threads.
    ``decide`` returns the forecast in ``info["forecast"]`` for the per-chunk records."""

    forecaster: Forecaster = field(repr=False)
    c_att: float = 0.0
    gamma: float = 0.5
    t_min: int = 1
    # image observations: the frame VAE that turns the history's frames into the latent the
    # forecaster reads (obs "vae_latent", paper §IV-B); None for state observations
    vae: FrameVAE | None = field(default=None, repr=False)
    needs_trace = False

    def __post_init__(self) -> None:
        reads_latent = LATENT_KEY in self.forecaster.features.config.keys
        if reads_latent and self.vae is None:
            raise ValueError(f"the forecaster reads {LATENT_KEY!r}: the sa rule needs the frame VAE that made it "
                             f"(rule option vae)")
        if not np.isfinite(self.c_att) or self.c_att < 0:
            raise ValueError(f"c_att must be finite and non-negative, got {self.c_att}")
        if self.gamma <= 0:
            raise ValueError(f"gamma must be positive, got {self.gamma}")
        if not 1 <= self.t_min <= self.forecaster.config.pred_horizon:
            raise ValueError(f"t_min must lie in [1, {self.forecaster.config.pred_horizon}], got {self.t_min}")

    def forecast(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray]) -> np.ndarray:
        """``(T_H,)`` SA forecast for ``chunk`` ``(T_H, 7)`` from ``obs_history`` ``{key: (To, D)}`` (with
        a VAE, its frames ``(To, H, W, 3)`` are encoded into ``vae_latent`` ``(To, L)`` first)."""
        if self.vae is not None:
            with torch.no_grad():
                latent = self.vae.latent({k: obs_history[k] for k in self.vae.config.keys}).numpy()
            obs_history = {**obs_history, LATENT_KEY: latent}
        x = self.forecaster.features.history(obs_history)  # (D_x,)
        return self.forecaster.predict(x[None], np.asarray(chunk)[None])[0]

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray],
               trace: SamplingTrace | None = None) -> HorizonDecision:
        att = self.forecast(chunk, obs_history)
        t_a = sa_horizon(att, self.c_att, self.gamma, self.t_min)
        return HorizonDecision(t_a, {"forecast": att.round(6).tolist()})


@functools.lru_cache(maxsize=8)
def load_forecaster(path: str) -> Forecaster:
    """One loaded forecaster per folder and process (worker processes run many episodes)."""
    return Forecaster.load(path)


@functools.lru_cache(maxsize=8)
def load_vae(path: str) -> FrameVAE:
    """One loaded frame VAE per folder and process."""
    return FrameVAE.load(path)


@dataclass(frozen=True)
class SASpec(RuleSpec):
    """``forecaster``: a folder from ``sahorizon train forecaster``; ``c_att`` the calibrated threshold;
    ``vae``: for a forecaster that reads the frame latent, the VAE folder (``sahorizon train vae``)."""

    name = "sa"
    calibration = "threshold"
    forecaster: str = ""
    c_att: float = 0.0
    gamma: float = 0.5
    t_min: int = 1
    vae: str = ""

    def __post_init__(self) -> None:
        if not self.forecaster:
            raise ValueError("the sa rule needs a forecaster")
        object.__setattr__(self, "forecaster", str(self.forecaster))
        if not np.isfinite(self.c_att) or self.c_att < 0:
            raise ValueError(f"c_att must be finite and non-negative, got {self.c_att}")
        if self.gamma <= 0 or self.t_min < 1:
            raise ValueError(f"need gamma > 0 and t_min >= 1, got {self.gamma}, {self.t_min}")

    def build(self, seed: int = 0) -> SAHorizon:
        return SAHorizon(load_forecaster(self.forecaster), c_att=float(self.c_att), gamma=self.gamma, t_min=self.t_min,
                         vae=load_vae(self.vae) if self.vae else None)

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        if not self.vae:  # state observations: the spec (and so every row's identity) as before the option
            out.pop("vae")
        return out

    @classmethod
    def for_cell(cls, horizon: int, options: Mapping[str, Any]) -> SASpec:
        if not options.get("forecaster"):
            raise ValueError("the sa rule needs a forecaster")
        return cls(str(options["forecaster"]), 0.0, float(options.get("gamma", 0.5)), int(options.get("t_min", 1)),
                   str(options.get("vae") or ""))

    def model_paths(self) -> dict[str, str]:
        return {"forecaster": self.forecaster, **({"vae": self.vae} if self.vae else {})}

    @property
    def min_exec_horizon(self) -> int:
        return self.t_min

    @property
    def threshold(self) -> float:
        return self.c_att

    def with_threshold(self, value: float) -> SASpec:
        return SASpec(self.forecaster, float(value), self.gamma, self.t_min, self.vae)

    def propose_threshold(self, chunk_infos: Sequence[Mapping[str, Any]], target: float) -> float | None:
        forecasts = [np.asarray(i["forecast"]) for i in chunk_infos if "forecast" in i]
        return offline_c_att(forecasts, target, self.gamma, self.t_min)


def offline_c_att(forecasts: Sequence[np.ndarray], target: float, gamma: float = 0.5, t_min: int = 1) -> float | None:
    """The C_att at which eq. 21 on these logged forecasts ``[(T_H,)]`` gives a mean T_a of ``target``.

    Not the closed-loop answer (other horizons sample other chunks), but a close next guess:
    it usually cuts the closed-loop tries from ~8 to ~3.
    """
    if not forecasts:
        return None
    rate = float(np.median(sa_rate(np.concatenate(forecasts), gamma)))
    return offline_threshold(lambda c_att: [sa_horizon(f, c_att, gamma, t_min) for f in forecasts], target,
                             initial=max(rate * target, 1e-9))
