"""Consistency Policy (Prasad et al. 2024): a student distilled from a Diffusion Policy teacher that
jumps along the teacher's probability-flow ODE in one or a few network calls.

**The teacher's form.** CP distils an EDM (Karras) teacher; its authors reject a DDPM teacher
because DDPM's ancestral sampler is stochastic, and distillation needs a deterministic ODE to
follow. Our DDPM-ε teacher has one: DDIM with η = 0 is the Euler solver of the VP
probability-flow ODE, written in ``x̃ = x / √ᾱ`` over ``σ = √((1 − ᾱ) / ᾱ)`` (Song et al., DDIM,
§4.3). So the teacher is distilled as it is, and the student is compared with the very DDIM-16
policy it came from. The ODE's levels are the teacher's timesteps ``k = 0..K-1`` plus "clean",
level ``-1`` with ``ᾱ = 1``. The teacher's ``prediction_type`` is ``epsilon`` or ``v_prediction``
(its ODE is the same DDIM, read through the noise estimate its output implies).

**The student** is CTM's (Kim et al. 2024), as in CP: ``G_θ(x_t, t, s)`` jumps from level ``t``
to any level ``s`` at or below it,

    x_s = √ᾱ_s · x̂_0 + √(1 − ᾱ_s) · ε_θ(x_t, t, s),   x̂_0 = (x_t − √(1 − ᾱ_t) · ε_θ) / √ᾱ_t,

which is CTM's ``(σ_s / σ_t) x̃_t + (1 − σ_s / σ_t) g_θ`` in ``x̃`` (a DDIM jump with the student's ε):
``G(x, t, t) = x`` for any network output, and ``s`` clean gives ``x̂_0``. The network
(:class:`JumpNet`) is the teacher's UNet with the embedding of ``s`` (the UNet's own step encoder,
as CP shares one) appended to its condition; :meth:`ConsistencyPolicy.from_teacher` copies the
teacher's weights with zeros on that embedding, so the untrained student is the teacher's
single-jump DDIM.

**Distillation loss** (:meth:`ConsistencyPolicy.distillation_loss`, CP's CTM + DSM, weights 1 and 1):
``t ~ U{0..top}``, ``u = max(t − ode_steps · skip, −1)``, ``s ~ U{−1..u}``; the teacher solves
``t → u`` with ``ode_steps`` DDIM steps of ``skip`` levels each (default: one step of DDIM-16's
spacing, 6 levels, as the skipping step of latent consistency distillation; CP's one solver step
on an 80-bin grid is about the same share of its noise range); the CTM term compares the student's jump ``t → s``
with the stop-gradient student's jump ``u → s``, both carried on to clean by the stop-gradient
student (CP's target network has EMA rate 0: the current weights, detached), as a mean squared
error (weighted, below); ``target="cm"`` instead lands every jump on clean (plain consistency
distillation, CP's ``ctm_to_cm``). ``chain_steps`` n restricts the jumps' start levels to those
an n-step sampling uses (the top one fed pure noise, as at sampling time): the student's capacity
goes where it is used, a departure from CP, which trains every level. The DSM term is the
teacher's own ε loss on the student's jumps to clean (CP's code; ``dsm_level="same"``: at their own
level, CTM's ``g_θ(x_t, t, t)``), on half the batch's windows (as CP). CP applies an element-wise
"Huber" with δ ≈ 0.007 to the squared error, which is the squared error for all but tiny residuals;
ours is the squared error.

**The top level.** The student jumps from levels ``0..top`` only, ``top`` = 90 by default, where
its teacher's DDIM-16 starts from ``N(0, I)``. At the schedule's last timestep (99, ᾱ ≈ 2e-7) the
ε-parameterised clean estimate ``(x − √(1 − ᾱ) ε) / √ᾱ`` multiplies any error of ε by ≈ 2000: one
optimiser step of a distillation from 99 sent the loss from 1e-4 to 1e3; at 90 the factor is 7.
For the same reason CTM's distance in clean space is weighted by ``ᾱ_s``, the square of the factor
by which the map from level ``s`` to clean scales a difference at ``s``.

**The output** (``output``). ``"epsilon"`` reads the network as the teacher's ε, so the warm start
is the teacher's own jump; but the clean estimate ``(x − √(1 − ᾱ_t) ε) / √ᾱ_t`` multiplies the
network's error by ``1 / √ᾱ_t``, 7 at the top level 90, and to land there the network must copy
the input noise to within a seventh of the wanted precision. Distilled that way, CP-1 passes the
noise on: across initial noises its first action varies 2.5× as much as the teacher's on Lift
(standard deviation, ``benchmarks/consistency_fidelity.py``), and that costs success.
``"edm"`` is CP's (EDM's) preconditioning, in ``x̃``: ``x̂_0 = c_skip x̃ + c_out F`` with ``c_skip
= σ_d² / (σ² + σ_d²)``, ``c_out = σ σ_d / √(σ² + σ_d²)``, ``σ_d`` = 0.5 (the network's input stays
``x_t``, already of unit scale in VP). At the top level ``x̂_0 ≈ 0.5 F``; at clean ``x̂_0 = x``, so
the boundary condition holds for any network. The jump's noise is the one ``x̂_0`` implies,
``(x_t − √ᾱ_t x̂_0) / √(1 − ᾱ_t)``. Its warm start copies the teacher's weights too, which now
read differently: the untrained student is not the teacher's jump. Its DSM term is EDM's (unit
weight on ``F``: ``F`` against ``(x_0 − c_skip x̃) / c_out``).
``"hybrid"`` reads through EDM only where ``σ`` exceeds ``hybrid_sigma`` (2: level 90, σ 7,
but not 60, σ 1.4, or 30, σ 0.7) and as ε below. Level by level (``consistency_fidelity.py
--levels``), the edm students' jumps from 60 and 30 are worse than the ε students' (Can, 30: 2.2
cm from the teacher's ODE against 1.0), because an ε read at low noise makes the warm start
nearly the teacher's exact step while EDM's read of the same weights starts those levels from
scratch; only the top level gains from EDM (3.0 cm against 6.3). The hybrid starts with the
teacher's low-level jumps and EDM's top one; training all levels' shared weights moves both
(README "Consistency Policy": with ``--chain-steps 1`` its low levels drifted from the warm start).
``"v"`` needs a teacher trained to predict the velocity ``v = √ᾱ ε − √(1 − ᾱ) x_0`` (``train policy
--prediction-type v_prediction``) and reads the network as it: ``x̂_0 = √ᾱ x_t − √(1 − ᾱ) F``. It is
EDM's read with σ_d = 1 in VP form (``c_skip = ᾱ``, ``c_out = √(1 − ᾱ)``), so at the top level a change
of ``F`` moves ``x̂_0`` by at most as much (the ε read: 7 times as much) and at clean ``x̂_0 = x``; and
since it is the teacher's own read, the warm start is the teacher's single jump at every level, the
low ones included (which the edm read of an ε teacher loses). CP's teacher is EDM for the same reason.

**Sampling** (``sampler="cp"``, ``num_inference_steps`` n): the steps start at levels
``round(top · (n − i) / n)``, ``i = 0..n−1`` (1 step: 90; 3 steps: 90, 60, 30), the first from
``x ~ N(0, I)``, each later one from the previous clean estimate noised afresh to its level (CP's
chaining; CP's own three levels are σ 80, 12 and 0.885 of its Karras grid), every jump straight
to clean. The clean estimate is clipped to [-1, 1] when ``clip_sample`` (CP clamps its outputs).
The trace holds each step's clean estimate (``K = n``). ``noise_scale`` s multiplies every Gaussian
draw (``x ~ N(0, s² I)`` and the chaining noise): 1 is CP's; 0 makes the chunk a function of the
observation alone (README "Consistency Policy": Can's CP-1 at s = 0, chosen on selection seeds;
``benchmarks/tempered_copy.py`` writes a checkpoint copy with another s).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDPMScheduler
from torch import nn
from torch.func import functional_call

from sahorizon.config import check_fields
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.data.rotation import QuatRefs
from sahorizon.policies.base import ObsDims, PolicySpec, SamplingTrace, TracedChunk
from sahorizon.policies.chunk_module import ChunkModule, check_choice, check_normalizer, rand, randint, randn
from sahorizon.policies.diffusion import DiffusionPolicy, DiffusionPolicyConfig
from sahorizon.policies.unet import ConditionalUnet1D, UNetConfig

SAMPLERS: tuple[str, ...] = ("cp",)
OUTPUTS: tuple[str, ...] = ("epsilon", "edm", "hybrid", "v")  # what the network's output is read as (module docstring)
TEACHER_PREDICTIONS: tuple[str, ...] = ("epsilon", "v_prediction")  # teachers whose ODE the student follows
# the teacher an output's warm start reads the weights of (edm: any, its read starts from scratch)
OUTPUT_TEACHER: dict[str, str] = {"epsilon": "epsilon", "hybrid": "epsilon", "v": "v_prediction"}
SIGMA_DATA = 0.5  # EDM's (and CP's) σ_data, in the normaliser's [-1, 1] action space
TARGETS: tuple[str, ...] = ("ctm", "cm")  # where the distilled jumps land: any lower level (CP's) or clean
DSM_LEVELS: tuple[str, ...] = ("clean", "same")  # where the denoising term's jumps land
CLEAN = -1  # the level of a clean chunk (ᾱ = 1), below the teacher's timesteps 0..K-1


def _is_number(value: Any) -> bool:
    """A config number: an int or a float, not a bool (``True > 0`` would pass a range check)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class ConsistencyPolicyConfig:
    """``teacher``: the teacher's settings (observations, horizons, UNet widths, noise schedule),
    which are the student's; ``num_inference_steps``: the default number of jumps (1 or 3 in CP)."""

    teacher: DiffusionPolicyConfig
    num_inference_steps: int = 1
    top_level: int | None = None  # None: DDIM-16's first timestep (90 for K = 100)
    output: str = "epsilon"  # the network's output read as ε (the teacher's), "edm" (CP's preconditioning), "hybrid" or "v"
    hybrid_sigma: float = 2.0  # "hybrid": EDM's read where σ exceeds this (level 90's σ is 7, 60's 1.4), ε's below
    noise_scale: float = 1.0  # sampling's Gaussian draws (initial and chaining) times this: 1 is CP's, < 1 a tempered draw

    def __post_init__(self) -> None:
        if not isinstance(self.teacher, DiffusionPolicyConfig):
            raise TypeError(f"ConsistencyPolicyConfig.teacher must be a DiffusionPolicyConfig, "
                            f"got {type(self.teacher).__name__}")
        if self.teacher.vision is not None:
            raise ValueError("a consistency student of a vision teacher is not supported yet (its frames would need "
                             "the teacher's image encoder)")
        if self.teacher.prediction_type not in TEACHER_PREDICTIONS:
            raise ValueError(f"a consistency student follows its teacher's ODE through its ε or v; the teacher predicts "
                             f"{self.teacher.prediction_type!r} (prediction_type must be 'epsilon' or 'v_prediction')")
        k = self.teacher.num_train_timesteps
        if self.top_level is not None and (isinstance(self.top_level, bool) or not isinstance(self.top_level, int)
                                           or not 0 <= self.top_level < k):
            raise ValueError(f"ConsistencyPolicyConfig.top_level must be an int in [0, {k - 1}], got {self.top_level!r}")
        check_choice("output", self.output, OUTPUTS)
        wanted = OUTPUT_TEACHER.get(self.output, self.teacher.prediction_type)
        if wanted != self.teacher.prediction_type:
            other = "v" if self.teacher.prediction_type == "v_prediction" else "epsilon, edm or hybrid"
            raise ValueError(f"output {self.output!r} reads the teacher's weights as its {wanted}, but the teacher predicts "
                             f"{self.teacher.prediction_type!r} (use output {other})")
        if not _is_number(self.hybrid_sigma) or not self.hybrid_sigma > 0:
            raise ValueError(f"ConsistencyPolicyConfig.hybrid_sigma must be a number > 0, got {self.hybrid_sigma!r}")
        if not _is_number(self.noise_scale) or not 0 <= self.noise_scale <= 1:
            raise ValueError(f"ConsistencyPolicyConfig.noise_scale must be a number in [0, 1], got {self.noise_scale!r}")
        self.resolve_sampler(None, self.num_inference_steps)

    @property
    def ddim16_spacing(self) -> int:
        """Levels between DDIM-16's timesteps (leading spacing: 0, K // 16, ..., (K // 16) · 15)."""
        return max(1, self.teacher.num_train_timesteps // 16)

    @property
    def top(self) -> int:
        """The noisiest level the student jumps from (module docstring): DDIM-16's first timestep."""
        k = self.teacher.num_train_timesteps
        return self.top_level if self.top_level is not None else min(self.ddim16_spacing * 15, k - 1)

    # the teacher's fields the shared code reads (chunk_module.ChunkModule)
    @property
    def obs_keys(self) -> tuple[str, ...]:
        return self.teacher.obs_keys

    @property
    def obs_dims(self) -> ObsDims:
        return self.teacher.obs_dims

    @property
    def obs_horizon(self) -> int:
        return self.teacher.obs_horizon

    @property
    def pred_horizon(self) -> int:
        return self.teacher.pred_horizon

    @property
    def quat_refs(self) -> QuatRefs:
        return self.teacher.quat_refs

    @property
    def rot6d(self) -> bool:
        return self.teacher.rot6d

    @property
    def action_dim(self) -> int:
        return self.teacher.action_dim

    @property
    def spec(self) -> PolicySpec:
        return self.teacher.spec

    def resolve_sampler(self, sampler: str | None = None, num_inference_steps: int | None = None) -> tuple[str, int]:
        """``("cp", steps)`` for a call, filling ``None`` from the config and validating overrides."""
        sampler = "cp" if sampler is None else sampler
        if sampler in ("ddim", "ddpm"):
            raise ValueError(f"a consistency policy samples with 'cp', not {sampler!r} (that is its teacher's sampler)")
        check_choice("sampler", sampler, SAMPLERS)
        steps = self.num_inference_steps if num_inference_steps is None else num_inference_steps
        top = self.top
        if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= max(1, top):
            raise ValueError(f"cp num_inference_steps must be an int in [1, {max(1, top)}], got {steps!r}")
        return sampler, steps

    def chain(self, steps: int) -> list[int]:
        """The levels the ``steps`` jumps start from, noisiest first (module docstring)."""
        return [round(self.top * (steps - i) / steps) for i in range(steps)]

    def to_dict(self) -> dict[str, Any]:
        return {"teacher": self.teacher.to_dict(), "num_inference_steps": self.num_inference_steps,
                "top_level": self.top_level, "output": self.output,
                **({"hybrid_sigma": self.hybrid_sigma} if self.output == "hybrid" else {}),
                **({"noise_scale": self.noise_scale} if self.noise_scale != 1 else {})}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ConsistencyPolicyConfig:
        check_fields(cls, data)
        kwargs = dict(data)
        if "teacher" in kwargs:
            kwargs["teacher"] = DiffusionPolicyConfig.from_dict(kwargs["teacher"])
        return cls(**kwargs)


class JumpNet(nn.Module):
    """``ε_θ(x_t, t, s, obs)``: the teacher's UNet with the target level's step embedding appended
    to its global condition: ``x (B, T, A)``, ``t (B,)``, ``s (B,)``, ``cond (B, C)`` -> ``(B, T, A)``."""

    def __init__(self, action_dim: int, global_cond_dim: int, unet: UNetConfig) -> None:
        super().__init__()
        self.unet = ConditionalUnet1D(action_dim, global_cond_dim + unet.step_embed_dim, unet)

    def forward(self, x: torch.Tensor, t: torch.Tensor, s: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.unet(x, t, torch.cat([cond, self.unet.step_encoder(s)], dim=-1))


class ConsistencyPolicy(ChunkModule):
    """A ``ChunkPolicy`` sampling with 1 or a few consistency jumps (module docstring)."""

    name: ClassVar[str] = "consistency"
    config_class: ClassVar[type] = ConsistencyPolicyConfig

    def __init__(self, config: ConsistencyPolicyConfig, normalizer: MinMaxNormalizer) -> None:
        super().__init__()
        self.config = config
        self.normalizer = check_normalizer(config, normalizer)
        self.net = JumpNet(config.action_dim, config.teacher.global_cond_dim, config.teacher.unet)
        t = config.teacher
        alphas = DDPMScheduler(num_train_timesteps=t.num_train_timesteps, beta_schedule=t.beta_schedule).alphas_cumprod
        # level l at index l + 1 (CLEAN = -1 at 0); not persistent: derived from the config
        self.register_buffer("_alpha_bar", torch.cat([torch.ones(1), alphas.float()]), persistent=False)

    @classmethod
    def from_teacher(cls, teacher: DiffusionPolicy, num_inference_steps: int = 1,
                     output: str = "epsilon") -> ConsistencyPolicy:
        """The teacher's weights, zeros on the ``s`` embedding: with ``output="epsilon"`` (an ε teacher)
        or ``"v"`` (a v teacher) a student equal to the teacher's single-jump DDIM (with ``"edm"`` the
        same weights read as ``F``)."""
        if not isinstance(teacher, DiffusionPolicy):
            raise TypeError(f"a consistency student is distilled from a diffusion policy, got {type(teacher).__name__}")
        student = cls(ConsistencyPolicyConfig(teacher.config, num_inference_steps, output=output), teacher.normalizer)
        mine = student.net.unet.state_dict()
        copied = {}
        for key, value in teacher.net.state_dict().items():
            want = mine[key].shape
            if value.shape == want:
                copied[key] = value.detach().clone()
            else:  # a FiLM layer's input: [emb(t), obs] -> [emb(t), obs, emb(s)], the new columns zero
                pad = torch.zeros(want, dtype=value.dtype)
                pad[:, : value.shape[1]] = value
                copied[key] = pad
        student.net.unet.load_state_dict(copied, strict=True)
        return student.to(next(teacher.parameters()).device).float()

    # ------------------------------------------------------------------ the jump

    def _alpha(self, level: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return self._alpha_bar.to(like.device, like.dtype)[level + 1].reshape(-1, 1, 1)  # (B, 1, 1)

    def jump(self, x: torch.Tensor, t: torch.Tensor, s: torch.Tensor, cond: torch.Tensor,
             params: Mapping[str, torch.Tensor] | None = None, clip: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """``G(x_t, t, s)`` and its clean estimate ``x̂_0``, both ``(B, T_H, A)``; ``t``, ``s`` ``(B,)`` levels.
        ``params``: weights to use instead of the module's (the stop-gradient copy); ``clip``: clip ``x̂_0``."""
        out = self.net(x, t, s, cond) if params is None else functional_call(self.net, dict(params), (x, t, s, cond))
        return self._land(x, *self._read(x, out, t), s, clip)

    def _noised(self, x0: torch.Tensor, level: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """``x0`` brought to ``level`` (the forward process): ``√ᾱ x0 + √(1 − ᾱ) noise``."""
        a = self._alpha(level, x0)
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    @staticmethod
    def _preconditioning(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """EDM's ``(c_skip, c_out)`` for ``ᾱ`` ``(B, 1, 1)`` (``σ = √((1 − ᾱ) / ᾱ)``), each ``(B, 1, 1)``."""
        var = (1 - a) / a  # σ²
        return SIGMA_DATA ** 2 / (var + SIGMA_DATA ** 2), var.sqrt() * SIGMA_DATA / (var + SIGMA_DATA ** 2).sqrt()

    def _edm(self, a: torch.Tensor) -> torch.Tensor | None:
        """Which rows ``(B, 1, 1)`` read the output through EDM's preconditioning, for ``ᾱ`` ``(B, 1, 1)``
        (None: none do)."""
        if self.config.output == "epsilon":
            return None
        if self.config.output == "edm":
            return torch.ones_like(a, dtype=torch.bool)
        return (1 - a) > self.config.hybrid_sigma ** 2 * a  # σ² = (1 − ᾱ) / ᾱ above hybrid_sigma²

    def _read(self, x: torch.Tensor, out: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's output at ``x_t`` as ``(ε̂, x̂_0)`` under the config's ``output``."""
        a = self._alpha(t, x)
        if self.config.output == "v":
            return _velocity_read(x, out, a)
        edm = self._edm(a)
        if edm is None:
            return out, self._clean(x, out, t)
        c_skip, c_out = self._preconditioning(a)
        x0 = c_skip * x / a.sqrt() + c_out * out
        noisy = (1 - a) > 0  # at clean (ᾱ = 1) x̂_0 = x and the noise is moot: 0
        eps = torch.where(noisy, (x - a.sqrt() * x0) / (1 - a).clamp(min=1e-12).sqrt(), torch.zeros_like(x))
        return torch.where(edm, eps, out), torch.where(edm, x0, self._clean(x, out, t))

    def _output_target(self, x_t: torch.Tensor, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """What the network should output at ``x_t = noised(x0, t, noise)`` (the DSM term's target)."""
        a = self._alpha(t, x0)
        if self.config.output == "v":
            return a.sqrt() * noise - (1 - a).sqrt() * x0  # the velocity
        edm = self._edm(a)
        if edm is None:
            return noise
        c_skip, c_out = self._preconditioning(a)
        return torch.where(edm, (x0 - c_skip * x_t / a.sqrt()) / c_out, noise)

    def _land(self, x: torch.Tensor, eps: torch.Tensor, x0: torch.Tensor, s: torch.Tensor,
              clip: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """The DDIM jump to ``s`` with noise estimate ``eps`` and clean estimate ``x0``: ``(x_s, x̂_0)``."""
        if clip:
            x0 = x0.clamp(-1.0, 1.0)
        a_s = self._alpha(s, x)
        return a_s.sqrt() * x0 + (1 - a_s).sqrt() * eps, x0

    def _clean(self, x: torch.Tensor, eps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The clean estimate that noise ``eps`` at level ``t`` implies: ``(x − √(1 − ᾱ_t) ε) / √ᾱ_t``."""
        a = self._alpha(t, x)
        return (x - (1 - a).sqrt() * eps) / a.sqrt()

    def _ddim(self, x: torch.Tensor, eps: torch.Tensor, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """The teacher's DDIM step ``t -> s`` (η = 0, unclipped) with its ε."""
        return self._land(x, eps, self._clean(x, eps, t), s)[0]

    def _teacher_eps(self, teacher: DiffusionPolicy, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """The teacher's noise estimate at ``x`` ``(B, T_H, A)``, levels ``t`` ``(B,)``, whatever it predicts."""
        out = teacher.net(x, t, cond)
        if teacher.config.prediction_type == "epsilon":
            return out
        return _velocity_read(x, out, self._alpha(t, x))[0]

    def teacher_solve(self, teacher: DiffusionPolicy, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor,
                      ode_steps: int, skip: int) -> torch.Tensor:
        """The teacher's ODE from ``x`` ``(B, T_H, A)`` at levels ``t`` ``(B,)``: ``ode_steps`` DDIM steps of
        ``skip`` levels each (η = 0, unclipped), stopping at clean; ``(B, T_H, A)`` (no gradient)."""
        with torch.no_grad():
            x_u, level = x.clone(), t
            for _ in range(ode_steps):
                live = level > CLEAN  # rows already clean skip the teacher (a long solve is ~half of them)
                if not bool(live.any()):
                    break
                at, nxt = level[live], (level - skip).clamp(min=CLEAN)
                x_u[live] = self._ddim(x_u[live], self._teacher_eps(teacher, x_u[live], at, cond[live]), at, nxt[live])
                level = nxt
        return x_u

    def level_probe(self, batch: Mapping[str, Any], teacher: DiffusionPolicy, level: int,
                    generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """What this student's jump to clean and the teacher's whole ODE (DDIM-16's spacing) make of the
        same input at ``level``: the batch's demonstrated chunk noised to it (pure noise at the top
        level, as a sampling's first jump starts). ``(student, teacher)`` env actions, each ``(B, T_H, 7)``:
        the error of one jump of a chained sampling, level by level (a diagnostic)."""
        if not 0 <= level <= self.config.top:
            raise ValueError(f"level must lie in [0, {self.config.top}], got {level}")
        with torch.no_grad():
            cond = self._encode_obs(batch["obs"])  # (B, To * D)
            rows = cond.shape[0]
            x0 = self._normalized_actions(batch, rows)  # (B, T_H, A)
            t = torch.full((rows,), level, dtype=torch.long, device=x0.device)
            noise = randn(tuple(x0.shape), generator, x0.device, x0.dtype)
            x_t = noise if level == self.config.top else self._noised(x0, t, noise)
            skip = self.config.ddim16_spacing
            solved = self.teacher_solve(teacher, x_t, t, cond, -(-(level + 1) // skip), skip)  # to clean
            clean = torch.full_like(t, CLEAN)
            _, jumped = self.jump(x_t, t, clean, cond, clip=self.config.teacher.clip_sample)
            return self._unnormalized_env_actions(jumped), self._unnormalized_env_actions(solved)

    # ------------------------------------------------------------------ training

    def distillation_loss(self, batch: Mapping[str, Any], teacher: DiffusionPolicy,
                          generator: torch.Generator | None = None, ode_steps: int = 1,
                          dsm_weight: float = 1.0, target: str = "ctm", skip: int | None = None,
                          dsm_level: str = "clean", chain_steps: int = 0) -> tuple[torch.Tensor, dict[str, float]]:
        """CTM (``target="ctm"``) or plain consistency distillation (``"cm"``: every jump to clean)
        + ``dsm_weight`` · DSM (module docstring) on a raw batch ``{"obs": {key: (B, To, D)},
        "action": (B, T_H, A)}`` -> the scalar loss and its two terms. ``skip``: levels per teacher
        DDIM step (None: DDIM-16's spacing, ``K // 16``). ``dsm_level``: the DSM jumps land on clean
        (CP's code) or stay at their own level (``"same"``: CTM's ``g_θ(x_t, t, t)``, the denoiser apart
        from the jump to clean, which the consistency term trains on the same inputs). ``chain_steps`` n > 0:
        the jumps start only from the levels an n-step sampling starts from (``chain(n)``; 90/60/30 for
        n = 3, whose top is also CP-1's), the top one from pure noise as the sampler's (0: any level)."""
        check_choice("target", target, TARGETS)
        check_choice("dsm_level", dsm_level, DSM_LEVELS)
        skip = self.config.ddim16_spacing if skip is None else skip
        if skip < 1 or ode_steps < 1:
            raise ValueError(f"need skip >= 1 and ode_steps >= 1, got {skip} and {ode_steps}")
        cond = self._encode_obs(batch["obs"])  # (B, To * D)
        rows = cond.shape[0]
        x0 = self._normalized_actions(batch, rows)  # (B, T_H, A)
        k = self.config.top + 1
        if chain_steps < 0 or chain_steps > self.config.top:
            raise ValueError(f"chain_steps must lie in [0, {self.config.top}], got {chain_steps}")
        if chain_steps:
            starts = torch.tensor(self.config.chain(chain_steps), device=x0.device)
            t = starts[randint(len(starts), rows, generator, x0.device)]
        else:
            t = randint(k, rows, generator, x0.device)
        u = (t - ode_steps * skip).clamp(min=CLEAN)
        s = (rand(rows, generator, x0.device) * (u + 2)).floor().long().clamp(max=u + 1) - 1  # U{-1..u}
        clean = torch.full_like(s, CLEAN)
        if target == "cm":
            s = clean
        noise = randn(tuple(x0.shape), generator, x0.device, x0.dtype)
        x_t = self._noised(x0, t, noise)
        if chain_steps:  # the sampler's first jump starts from N(0, I), not from a noised demonstration
            x_t = torch.where((t == self.config.top).reshape(-1, 1, 1), noise, x_t)
        x_u = self.teacher_solve(teacher, x_t, t, cond, ode_steps, skip)
        # the student's jumps t -> s and, for DSM on the first half of the rows, d -> clean, in one pass
        half = (rows + 1) // 2
        d = randint(k, half, generator, x0.device)
        noise_d = randn((half, *x0.shape[1:]), generator, x0.device, x0.dtype)
        x_d = self._noised(x0[:half], d, noise_d)
        lands = clean[:half] if dsm_level == "clean" else d
        out_both = self.net(torch.cat([x_t, x_d]), torch.cat([t, d]), torch.cat([s, lands]),
                            torch.cat([cond, cond[:half]]))
        out_ts, out_d = out_both[:rows], out_both[rows:]
        pred, _ = self._land(x_t, *self._read(x_t, out_ts, t), s)
        frozen = {name: p.detach() for name, p in self.net.named_parameters()}
        with torch.no_grad():
            aim, _ = self.jump(x_u, u, s, cond, frozen)
        if target == "ctm":  # both carried on to clean by the stop-gradient student (the gradient reaches pred only)
            _, both = self.jump(torch.cat([pred, aim]), torch.cat([s, s]), torch.cat([clean, clean]),
                                torch.cat([cond, cond]), frozen)
            # weighted by ᾱ_s: the ε map to clean scales a difference at level s by 1/√ᾱ_s (7 at the
            # top level 90), which would let the noisiest targets drown the rest
            weight = self._alpha(s, x0)
            ctm = (weight * (both[:rows] - both[rows:].detach()) ** 2).mean()
        else:
            ctm = F.mse_loss(pred, aim)
        dsm = F.mse_loss(out_d, self._output_target(x_d, x0[:half], noise_d, d))
        return ctm + dsm_weight * dsm, {"ctm": float(ctm.detach()), "dsm": float(dsm.detach())}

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

        ``num_inference_steps`` overrides the config's number of jumps for this call (one
        checkpoint samples CP-1 and CP-3). ``generator`` seeds the initial and the chaining noise.
        ``prefix`` ``(B, P, 7)`` ties the chunk's first P actions (sahorizon.coherence): after each of
        the first ``prefix_until`` share of the jumps, those actions of the clean estimate are
        replaced by the prefix (so the next jump starts from it noised to its level).
        """
        _, steps = self.config.resolve_sampler(sampler, num_inference_steps)
        levels = self.config.chain(steps)
        with torch.no_grad():
            cond = self._encode_obs(obs)  # (B, To * D)
            rows = cond.shape[0]
            shape = (rows, self.config.pred_horizon, self.config.action_dim)
            known, tied = None, 0
            if prefix is not None:
                known = self._normalized_prefix(prefix, rows)  # (B, P, A)
                tied = max(1, int(round(float(prefix_until) * steps)))
            scale = float(self.config.noise_scale)
            x = scale * randn(shape, generator, cond.device, cond.dtype)  # (B, T_H, A) at the first level
            clean = torch.full((rows,), CLEAN, dtype=torch.long, device=cond.device)
            x0, denoised = x, []
            for i, level in enumerate(levels):
                t = torch.full((rows,), level, dtype=torch.long, device=cond.device)
                if i:  # CP's chaining: the last clean estimate, noised afresh to this level
                    x = self._noised(x0, t, scale * randn(shape, generator, cond.device, cond.dtype))
                _, x0 = self.jump(x, t, clean, cond, clip=self.config.teacher.clip_sample)
                if known is not None and i < tied:
                    x0 = torch.cat([known, x0[:, known.shape[1]:]], dim=1)
                if trace:
                    denoised.append(self._unnormalized_env_actions(x0))  # (B, T_H, 7)
            actions = self._unnormalized_env_actions(x0)  # (B, T_H, 7)
            if not trace:
                return actions
            return TracedChunk(actions, SamplingTrace(torch.stack(denoised).numpy(), {"sampler": "cp", "timesteps": levels}))


def _velocity_read(x: torch.Tensor, v: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(ε̂, x̂_0)`` that a velocity ``v`` at ``x_t`` ``(B, T_H, A)`` implies, for ``ᾱ_t`` ``(B, 1, 1)``:
    ``ε̂ = √(1 − ᾱ) x_t + √ᾱ v``, ``x̂_0 = √ᾱ x_t − √(1 − ᾱ) v`` (at clean, ``x̂_0 = x``)."""
    return (1 - a).sqrt() * x + a.sqrt() * v, a.sqrt() * x - (1 - a).sqrt() * v
