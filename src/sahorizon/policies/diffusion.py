"""Diffusion Policy (Chi et al. 2023) with the CNN backbone, over low-dimensional observations and,
with ``vision`` set, camera frames through a per-camera image encoder (policies/vision.py).

Training (DP eq. 5): ``L = MSE(ε, ε_θ(√ᾱ_k A^0 + √(1-ᾱ_k) ε, k, O))`` on normalised actions,
``k ~ U{0..K-1}``, ``K = num_train_timesteps``. ``prediction_type`` "sample" regresses ``A^0``
instead and "v_prediction" the velocity ``v = √ᾱ_k ε − √(1-ᾱ_k) A^0`` (Salimans & Ho 2022), whose
clean estimate ``√ᾱ_k x_k − √(1-ᾱ_k) v`` does not amplify the network's error at high noise (the
teacher form a consistency student's warm start needs, policies/consistency.py). Sampling (DP eq.
4) starts from Gaussian noise and denoises with diffusers' DDPM (all ``K`` steps) or DDIM
(``num_inference_steps``, η = 0).

Why a fresh scheduler per call: ``set_timesteps`` mutates the scheduler, so a shared one would
let two concurrent ``predict_chunk`` calls (the policy server) corrupt each other's loop; all
sampling state is local to the call (DESIGN.md, "Samplers").

Actions are learned as ``[pos(3), rot6d(6), gripper(1)]`` by default (``rot6d=True``,
rotation.py) and converted back to robosuite's 7-D axis-angle actions at the end of
``predict_chunk``; the batch actions given to ``compute_loss`` must already be in the learned
representation (``SequenceDataset(rot6d=...)`` with the same flag).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler

from sahorizon.config import check_fields
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.data.rotation import QuatRefs
from sahorizon.policies.base import ENV_ACTION_DIM, ObsDims, PolicySpec, SamplingTrace, TracedChunk, freeze_obs_dims
from sahorizon.policies.chunk_module import (ACTION_KEY, ChunkModule, check_choice, check_normalizer, check_quat_refs,
                                             randint, randn)
from sahorizon.policies.unet import ConditionalUnet1D, UNetConfig
from sahorizon.policies.vision import VisionEncoder, VisionEncoderConfig

ROT6D_ACTION_DIM = 10  # [pos(3), rot6d(6), gripper(1)]

Sampler = Literal["ddim", "ddpm"]
SAMPLERS: tuple[str, ...] = ("ddim", "ddpm")
BETA_SCHEDULES: tuple[str, ...] = ("linear", "scaled_linear", "squaredcos_cap_v2")
PREDICTION_TYPES: tuple[str, ...] = ("epsilon", "sample", "v_prediction")


@dataclass(frozen=True)
class DiffusionPolicyConfig:
    """Diffusion Policy hyper-parameters (defaults: DP's low-dim CNN setup, our T_H = 32).

    ``num_inference_steps`` is the number of DDIM steps; DDPM always runs all
    ``num_train_timesteps`` (see ``inference_steps``). ``obs_dims`` accepts a mapping or
    ``(key, dim)`` pairs and is stored as pairs in ``obs_keys`` order.
    """

    obs_keys: tuple[str, ...]
    obs_dims: ObsDims
    obs_horizon: int = 2
    pred_horizon: int = 32
    unet: UNetConfig = UNetConfig()
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    sampler: Sampler = "ddim"
    num_inference_steps: int = 16
    rot6d: bool = True
    vision: VisionEncoderConfig | None = None  # a vision policy's cameras and encoder (None: low-dim only)
    # (key, start, (x, y, z, w) reference): a quaternion in an observation key, put on its reference's
    # hemisphere before normalising (data/rotation.to_hemisphere; `train policy --canonical-quats`)
    quat_refs: QuatRefs = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "obs_keys", tuple(self.obs_keys))
        object.__setattr__(self, "obs_dims", freeze_obs_dims(self.obs_keys, self.obs_dims))
        for name in ("obs_horizon", "pred_horizon", "num_train_timesteps", "num_inference_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"DiffusionPolicyConfig.{name} must be a positive int, got {value!r}")
        object.__setattr__(self, "quat_refs", check_quat_refs(self.quat_refs, dict(self.obs_dims)))
        if self.vision is not None and not isinstance(self.vision, VisionEncoderConfig):
            raise TypeError(f"DiffusionPolicyConfig.vision must be a VisionEncoderConfig, got {type(self.vision).__name__}")
        if not isinstance(self.unet, UNetConfig):
            raise TypeError(f"DiffusionPolicyConfig.unet must be a UNetConfig, got {type(self.unet).__name__}")
        self.unet.check_horizon(self.pred_horizon)
        check_choice("beta_schedule", self.beta_schedule, BETA_SCHEDULES)
        check_choice("prediction_type", self.prediction_type, PREDICTION_TYPES)
        check_choice("sampler", self.sampler, SAMPLERS)
        for name in ("clip_sample", "rot6d"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"DiffusionPolicyConfig.{name} must be a bool, got {getattr(self, name)!r}")
        if self.num_inference_steps > self.num_train_timesteps:
            raise ValueError(
                f"num_inference_steps={self.num_inference_steps} exceeds num_train_timesteps={self.num_train_timesteps}"
            )

    # ------------------------------------------------------------------ derived

    @property
    def action_dim(self) -> int:
        """Width of the actions the network learns: 10 with rot6d, else the env's 7."""
        return ROT6D_ACTION_DIM if self.rot6d else ENV_ACTION_DIM

    @property
    def obs_feature_dim(self) -> int:
        """Per-frame observation width: the low-dim keys concatenated, then the image features."""
        return sum(d for _, d in self.obs_dims) + (self.vision.output_dim if self.vision is not None else 0)

    @property
    def global_cond_dim(self) -> int:
        """Flattened history ``To * D`` fed to the UNet as its global condition."""
        return self.obs_horizon * self.obs_feature_dim

    @property
    def inference_steps(self) -> int:
        """Denoising steps of the configured sampler (DDPM: all training steps)."""
        return self.resolve_sampler()[1]

    @property
    def spec(self) -> PolicySpec:
        seen = {} if self.vision is None else {"cameras": self.vision.cameras, "image_size": self.vision.image_size}
        return PolicySpec(self.obs_keys, self.obs_dims, self.obs_horizon, self.pred_horizon, ENV_ACTION_DIM, **seen)

    def resolve_sampler(self, sampler: str | None = None, num_inference_steps: int | None = None) -> tuple[str, int]:
        """``(sampler, steps)`` for a call, filling ``None`` from the config and validating overrides."""
        sampler = self.sampler if sampler is None else sampler
        check_choice("sampler", sampler, SAMPLERS)
        if sampler == "ddpm":
            if num_inference_steps is not None and num_inference_steps != self.num_train_timesteps:
                raise ValueError(
                    f"DDPM always runs all num_train_timesteps={self.num_train_timesteps} steps; "
                    f"got num_inference_steps={num_inference_steps} (use sampler='ddim' for fewer steps)"
                )
            return sampler, self.num_train_timesteps
        steps = self.num_inference_steps if num_inference_steps is None else num_inference_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= self.num_train_timesteps:
            raise ValueError(f"DDIM num_inference_steps must be an int in [1, {self.num_train_timesteps}], got {steps!r}")
        return sampler, steps

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict; ``from_dict(to_dict())`` round-trips."""
        return {
            "obs_keys": list(self.obs_keys),
            "obs_dims": dict(self.obs_dims),
            "obs_horizon": self.obs_horizon,
            "pred_horizon": self.pred_horizon,
            "unet": self.unet.to_dict(),
            "num_train_timesteps": self.num_train_timesteps,
            "beta_schedule": self.beta_schedule,
            "prediction_type": self.prediction_type,
            "clip_sample": self.clip_sample,
            "sampler": self.sampler,
            "num_inference_steps": self.num_inference_steps,
            "rot6d": self.rot6d,
            **({} if self.vision is None else {"vision": self.vision.to_dict()}),  # low-dim configs as before
            **({} if not self.quat_refs else {"quat_refs": [[k, s, list(r)] for k, s, r in self.quat_refs]}),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DiffusionPolicyConfig:
        check_fields(cls, data)
        kwargs = dict(data)
        if "unet" in kwargs:
            kwargs["unet"] = UNetConfig.from_dict(kwargs["unet"])
        if kwargs.get("vision") is not None:
            kwargs["vision"] = VisionEncoderConfig.from_dict(kwargs["vision"])
        return cls(**kwargs)


class DiffusionPolicy(ChunkModule):
    """A ``ChunkPolicy``: the UNet ``ε_θ`` plus the normaliser its inputs and outputs went through.

    ``predict_chunk`` does not switch train/eval mode (that would mutate shared module state
    under concurrent calls); the network has no dropout or batch norm, so its output does not
    depend on the mode. ``load_policy`` returns policies in eval mode.
    """

    name: ClassVar[str] = "diffusion"
    config_class: ClassVar[type] = DiffusionPolicyConfig

    def __init__(self, config: DiffusionPolicyConfig, normalizer: MinMaxNormalizer) -> None:
        super().__init__()
        self.config = config
        self.normalizer = check_normalizer(config, normalizer)
        self.net = ConditionalUnet1D(config.action_dim, config.global_cond_dim, config.unet)
        self.vision = VisionEncoder(config.vision) if config.vision is not None else None
        # Used for add_noise only, which reads the fixed ᾱ table; sampling makes its own.
        self._train_scheduler = self._make_scheduler("ddpm")

    # ------------------------------------------------------------------ training

    def compute_loss(
        self,
        batch: Mapping[str, Any],
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """DP eq. 5 on ``{"obs": {key: (B, To, D)}, "action": (B, T_H, A)}`` raw values -> scalar MSE.

        ``A`` is the learned width (10 with rot6d). ``generator`` seeds the noise and the steps (and a
        vision policy's random crops, drawn first).
        """
        cond = self._encode_obs(batch["obs"], augment=True, generator=generator)  # (B, To * D)
        x0 = self._normalized_actions(batch, cond.shape[0])  # (B, T_H, A) in [-1, 1]
        noise = randn(x0.shape, generator, x0.device, x0.dtype)
        steps = randint(self.config.num_train_timesteps, x0.shape[0], generator, x0.device)
        noisy = self._train_scheduler.add_noise(x0, noise, steps)
        pred = self.net(noisy, steps, cond)
        kind = self.config.prediction_type
        target = noise if kind == "epsilon" else x0 if kind == "sample" else \
            self._train_scheduler.get_velocity(x0, noise, steps)
        return F.mse_loss(pred, target)

    # ------------------------------------------------------------------ inference

    def predict_chunk(
        self,
        obs: Mapping[str, np.ndarray | torch.Tensor],
        generator: torch.Generator | None = None,
        trace: bool = False,
        *,
        sampler: str | None = None,
        num_inference_steps: int | None = None,
        prefix: np.ndarray | torch.Tensor | None = None,
        prefix_until: float = 1.0,
    ) -> torch.Tensor | TracedChunk:
        """``{key: (B, To, D)}`` raw observations -> ``(B, T_H, 7)`` env actions, float32.

        ``sampler`` / ``num_inference_steps`` override the config for this call, so one trained
        network can be evaluated with DDPM-100 and DDIM-16. ``generator`` seeds the initial
        noise and DDPM's per-step noise: equal seeds give equal chunks. ``trace=True`` also
        returns the clean-action estimate after every denoising step (``(K, B, T_H, 7)``, env
        space), at the cost of converting each one; the chunk itself is unchanged.

        ``prefix`` ``(B, P, 7)`` env actions (P <= T_H) ties the chunk's first P actions to them by
        inpainting (sahorizon.coherence): after each of the first ``prefix_until`` share of the
        denoising steps, those actions of the sample are replaced by the prefix noised to the
        sample's new level (the last tied step writes the prefix itself).
        """
        sampler, steps = self.config.resolve_sampler(sampler, num_inference_steps)
        with torch.no_grad():
            cond = self._encode_obs(obs)  # (B, To * D)
            scheduler = self._make_scheduler(sampler)
            scheduler.set_timesteps(steps, device=cond.device)
            shape = (cond.shape[0], self.config.pred_horizon, self.config.action_dim)
            x = randn(shape, generator, cond.device, cond.dtype)  # (B, T_H, A), A^K ~ N(0, I)
            known, known_noise, tied = None, None, 0
            if prefix is not None:
                known = self._normalized_prefix(prefix, cond.shape[0])  # (B, P, A)
                known_noise = randn(tuple(known.shape), generator, cond.device, cond.dtype)
                tied = max(1, int(round(float(prefix_until) * len(scheduler.timesteps))))
            timesteps = list(scheduler.timesteps)
            denoised = []
            for i, k in enumerate(timesteps):
                model_output = self.net(x, k, cond)
                out = scheduler.step(model_output, k, x, generator=generator)
                x = out.prev_sample
                if known is not None and i < tied:  # x is now at the level of the next timestep
                    level = known if i + 1 == len(timesteps) else scheduler.add_noise(
                        known, known_noise, timesteps[i + 1].reshape(1))
                    x = torch.cat([level, x[:, known.shape[1]:]], dim=1)
                if trace:
                    denoised.append(self._unnormalized_env_actions(out.pred_original_sample))  # (B, T_H, 7)
            actions = self._unnormalized_env_actions(x)  # (B, T_H, 7)
            if not trace:
                return actions
            info = {"sampler": sampler, "timesteps": [int(k) for k in scheduler.timesteps]}
            return TracedChunk(actions, SamplingTrace(torch.stack(denoised).numpy(), info))

    # ------------------------------------------------------------------ helpers

    def _make_scheduler(self, sampler: str) -> DDPMScheduler | DDIMScheduler:
        c = self.config
        common = dict(
            num_train_timesteps=c.num_train_timesteps,
            beta_schedule=c.beta_schedule,
            clip_sample=c.clip_sample,
            prediction_type=c.prediction_type,
        )
        if sampler == "ddpm":
            return DDPMScheduler(variance_type="fixed_small", **common)
        # As in DP: the last step lands on ᾱ = 1 (a clean sample), no timestep offset.
        return DDIMScheduler(set_alpha_to_one=True, steps_offset=0, **common)
