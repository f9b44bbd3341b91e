"""The frame VAE whose latent Spatial Attention is read in for image observations (paper §IV-B,
eq. "latent spatial attention": ``Att(z) = E ||∇_z log π(a|z)||²``, ``z = f_ψ(o)``, issue J).

One small convolutional VAE per camera (Kingma & Welling 2014): four stride-2 3x3 convolutions
(``channels``) to a Gaussian posterior over ``latent_dim`` numbers, and the mirror of them back to the
frame, trained on the demonstration frames with a per-pixel squared error and ``beta`` times the KL
to N(0, I) (summed over the latent, so ``beta`` 1 is the plain ELBO up to the decoder's variance).
The observation's latent is the posterior mean of every camera, concatenated. The paper gives no
architecture; this one is small so that encoding a frame should cost little next to a DDIM-16
sampling on a laptop CPU (not yet measured).

Shapes::

    frames {"<camera>_image": (N, H, W, 3) uint8} -> (N, 3, H, W) in [0, 1]
      -> conv (N, c_4, h_4, w_4) -> mean, log-variance (N, L) each -> z (N, L)
      -> decoder (N, 3, H, W) logits -> sigmoid; latent of an observation: (N, cameras * L)

Folder: ``config.json`` (``{"vae": ...}``) and ``model.safetensors``, loadable with
:meth:`FrameVAE.load` alone.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from einops import rearrange
from safetensors.torch import load_file, save_file
from torch import nn

CONFIG_FILE, WEIGHTS_FILE = "config.json", "model.safetensors"


@dataclass(frozen=True)
class FrameVAEConfig:
    cameras: tuple[str, ...] = ("agentview", "robot0_eye_in_hand")
    image_size: int = 84
    latent_dim: int = 16  # per camera
    channels: tuple[int, ...] = (32, 64, 128, 128)
    beta: float = 1.0  # weight of the KL term

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "channels", tuple(self.channels))
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras must be distinct and at least one, got {list(self.cameras)}")
        if self.image_size < 2 ** len(self.channels) or self.latent_dim < 1 or not self.channels \
                or min(self.channels) < 1:
            raise ValueError(f"need image_size >= 2^{len(self.channels)}, latent_dim >= 1 and positive channels; got "
                             f"{self.image_size}, {self.latent_dim}, {list(self.channels)}")
        if not self.beta >= 0:
            raise ValueError(f"beta must be >= 0, got {self.beta}")

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(f"{c}_image" for c in self.cameras)

    @property
    def latent_width(self) -> int:
        """Latent numbers of one observation, all cameras together."""
        return len(self.cameras) * self.latent_dim

    def sizes(self) -> list[int]:
        """Spatial size after each encoder convolution (3x3, stride 2, padding 1)."""
        out, s = [], self.image_size
        for _ in self.channels:
            s = (s + 1) // 2
            out.append(s)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "cameras": list(self.cameras), "channels": list(self.channels)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FrameVAEConfig:
        return cls(**dict(data))


class _CameraVAE(nn.Module):
    def __init__(self, cfg: FrameVAEConfig) -> None:
        super().__init__()
        sizes = cfg.sizes()
        layers: list[nn.Module] = []
        cin = 3
        for c in cfg.channels:
            layers += [nn.Conv2d(cin, c, 3, 2, 1), nn.SiLU()]
            cin = c
        self.encoder = nn.Sequential(*layers)
        self.shape = (cin, sizes[-1], sizes[-1])
        flat = cin * sizes[-1] ** 2
        self.posterior = nn.Linear(flat, 2 * cfg.latent_dim)
        self.expand = nn.Linear(cfg.latent_dim, flat)
        ups: list[nn.Module] = []
        targets = [*reversed(sizes[:-1]), cfg.image_size]  # the size each transposed convolution restores
        widths = [*reversed(cfg.channels[:-1]), 3]
        s = sizes[-1]
        for i, (target, cout) in enumerate(zip(targets, widths)):
            ups.append(nn.ConvTranspose2d(cin, cout, 3, 2, 1, output_padding=target - (2 * s - 1)))
            if i + 1 < len(widths):
                ups.append(nn.SiLU())
            cin, s = cout, target
        self.decoder = nn.Sequential(*ups)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(N, 3, H, W)`` in [0, 1] -> posterior mean and log-variance ``(N, L)`` each."""
        mean, logvar = self.posterior(self.encoder(x).flatten(1)).chunk(2, dim=-1)
        return mean, logvar.clamp(-12.0, 8.0)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """``(N, L)`` -> ``(N, 3, H, W)`` logits."""
        return self.decoder(self.expand(z).reshape(-1, *self.shape))


def as_frames(x: torch.Tensor | np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` pixel values 0-255 -> ``(N, 3, H, W)`` float32 in [0, 1]."""
    x = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x)
    return rearrange(x, "n h w c -> n c h w").float() / 255.0


class FrameVAE(nn.Module):
    """One VAE per camera (module docstring)."""

    def __init__(self, config: FrameVAEConfig) -> None:
        super().__init__()
        self.config = config
        self.cameras = nn.ModuleDict({c: _CameraVAE(config) for c in config.cameras})

    def _check(self, frames: Mapping[str, Any]) -> None:
        s = self.config.image_size
        for key in self.config.keys:
            if key not in frames:
                raise KeyError(f"frames lack {key!r}; the VAE reads {list(self.config.keys)}")
            shape = tuple(frames[key].shape)
            if len(shape) != 4 or shape[1:] != (s, s, 3):
                raise ValueError(f"{key!r} must hold (N, {s}, {s}, 3) frames, got shape {shape}")

    def loss(self, frames: Mapping[str, torch.Tensor | np.ndarray], generator: torch.Generator | None = None
             ) -> tuple[torch.Tensor, dict[str, float]]:
        """The negative ELBO per frame: squared error summed over pixels + beta KL, averaged over
        frames and cameras; also its two parts."""
        self._check(frames)
        recon, kl = 0.0, 0.0
        for camera, key in zip(self.config.cameras, self.config.keys):
            x = as_frames(frames[key])
            vae = self.cameras[camera]
            mean, logvar = vae.encode(x)
            eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
            z = mean + torch.exp(0.5 * logvar) * eps
            recon = recon + F.mse_loss(torch.sigmoid(vae.decode(z)), x, reduction="none").sum((1, 2, 3)).mean()
            kl = kl + (0.5 * (mean ** 2 + logvar.exp() - 1.0 - logvar)).sum(-1).mean()
        n = len(self.config.cameras)
        recon, kl = recon / n, kl / n
        total = recon + self.config.beta * kl
        return total, {"recon": float(recon.detach()), "kl": float(kl.detach())}

    def latent(self, frames: Mapping[str, torch.Tensor | np.ndarray]) -> torch.Tensor:
        """Posterior means of every camera, concatenated: ``{key: (N, H, W, 3)}`` -> ``(N, cameras * L)``."""
        self._check(frames)
        return torch.cat([self.cameras[c].encode(as_frames(frames[k]))[0]
                          for c, k in zip(self.config.cameras, self.config.keys)], dim=-1)

    def reconstruct(self, frames: Mapping[str, torch.Tensor | np.ndarray]) -> dict[str, np.ndarray]:
        """Each camera's frames through the posterior mean and back, uint8 ``(N, H, W, 3)``."""
        self._check(frames)
        out = {}
        with torch.no_grad():
            for camera, key in zip(self.config.cameras, self.config.keys):
                vae = self.cameras[camera]
                x = torch.sigmoid(vae.decode(vae.encode(as_frames(frames[key]))[0]))
                out[key] = (rearrange(x, "n c h w -> n h w c").numpy() * 255).round().astype(np.uint8)
        return out

    def save(self, folder: str | Path) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        save_file({k: v.detach().contiguous() for k, v in self.state_dict().items()}, str(folder / WEIGHTS_FILE))
        (folder / CONFIG_FILE).write_text(json.dumps({"vae": self.config.to_dict()}, indent=1) + "\n")

    @classmethod
    def load(cls, folder: str | Path) -> FrameVAE:
        folder = Path(folder)
        try:
            meta = json.loads((folder / CONFIG_FILE).read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{folder}: not a frame VAE ({err})") from None
        if not isinstance(meta, dict) or "vae" not in meta:
            raise ValueError(f"{folder}: not a frame VAE (its {CONFIG_FILE} has no 'vae' entry)")
        model = cls(FrameVAEConfig.from_dict(meta["vae"]))
        model.load_state_dict(load_file(str(folder / WEIGHTS_FILE)))
        return model.eval()


LATENT_KEY = "vae_latent"  # the observation key under which encode_demos stores the latents


def encode_demos(data: str | Path, vae_dir: str | Path, key: str = LATENT_KEY, overwrite: bool = False,
                 batch: int = 256, progress: Any = None) -> int:
    """Write every demo's frame latents into the image file ``data`` as ``obs/<key>`` ``(T, cameras * L)``
    float32, so that the score model, the labels and the forecaster read them as one more low-dim
    observation (SA in the latent, paper §IV-B). The file's ``data`` group records the VAE's content
    identity under ``<key>_vae``; a key already there is refused unless ``overwrite``. Returns the
    number of frames encoded."""
    import h5py

    from sahorizon.data.hdf5 import DemoFile
    from sahorizon.model_dir import model_id
    from sahorizon.progress import emit

    from sahorizon.tasks import LOW_DIM_KEYS

    if key in LOW_DIM_KEYS or key.endswith("_image") or key == "robot0_eef_quat_site":
        raise ValueError(f"--key {key!r} names a recorded observation; the latents need a key of their own")
    model = FrameVAE.load(vae_dir)
    identity = model_id(vae_dir)
    with DemoFile(data, obs_keys=model.config.keys) as f:  # names the file and key of missing or bad frames
        names, lengths = f.demo_names, f.lengths
        there = [n for n in names if key in f._h5["data"][n]["obs"]]  # noqa: SLF001
    if there and not overwrite:
        raise FileExistsError(f"{data}: data/{there[0]}/obs/{key} exists (from VAE "
                              f"{_stored_vae(data, key)}); pass --overwrite to encode again")
    total, done = sum(lengths.values()), 0
    with h5py.File(data, "a") as h5, torch.no_grad():
        for name in names:
            obs = h5["data"][name]["obs"]
            parts = []
            for start in range(0, lengths[name], batch):
                frames = {k: obs[k][start:start + batch] for k in model.config.keys}
                parts.append(model.latent(frames).numpy())
                done += len(parts[-1])
                emit(progress, "frames", done, total, name, unit="step")
            if key in obs:
                del obs[key]
            obs.create_dataset(key, data=np.concatenate(parts).astype(np.float32))
        h5["data"].attrs[f"{key}_vae"] = json.dumps({"vae": str(vae_dir), "model_id": identity})
    return done


def _stored_vae(data: str | Path, key: str) -> str:
    import h5py

    with h5py.File(data, "r") as h5:
        raw = h5["data"].attrs.get(f"{key}_vae")
    return json.loads(raw)["vae"] if raw is not None else "unknown"
