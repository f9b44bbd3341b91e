"""The image encoder of a vision Diffusion Policy (issue J), in plain torch.

Diffusion Policy's image path (Chi et al. 2023, §III-B and its robomimic-based encoder): per camera a
ResNet-18 trunk whose batch norms are group norms (``channels // 16`` groups, so that the EMA and
batch 1 inference see the same statistics as training), pooled by a spatial softmax (32 keypoints,
their expected image coordinates in [-1, 1]) and a linear map to 64 features; random crops (84 ->
76) while training, the centre crop at inference. The features of every camera and frame are
concatenated with the normalised proprioception into the UNet's global condition.

torchvision's registry wheel does not load beside our CPU torch build (``operator torchvision::nms
does not exist``), so the trunk is written here; ``width`` scales its channels (64: ResNet-18's own,
32: the half-width one the CPU budget may prefer).

Shapes::

    images {"<camera>_image": (B, To, H, W, 3) uint8}  ->  crop (B * To, 3, c, c) float in [0, 1]
      -> trunk (B * To, 8w, ceil(c / 32), ceil(c / 32)) -> keypoints (B * To, 2K) -> (B * To, F)
      -> (B, To, cameras * F)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from einops import rearrange
from torch import nn

from sahorizon.data.hdf5 import IMAGE_SUFFIX



def image_key(camera: str) -> str:
    """robomimic's observation key of ``camera`` (``agentview`` -> ``agentview_image``)."""
    return f"{camera}{IMAGE_SUFFIX}"


@dataclass(frozen=True)
class VisionEncoderConfig:
    """One encoder per camera (module docstring); every field is part of the checkpoint's config."""

    cameras: tuple[str, ...] = ("agentview", "robot0_eye_in_hand")
    image_size: int = 84  # frames are image_size x image_size x 3 (robomimic's image datasets)
    crop: int = 76  # random crop while training, centre crop at inference (DP: 76 of 84)
    width: int = 64  # channels of the trunk's first stage (ResNet-18: 64; stages w, 2w, 4w, 8w)
    num_keypoints: int = 32  # spatial-softmax keypoints per camera
    feature_dim: int = 64  # features per camera and frame
    group_size: int = 16  # channels per group norm group (DP: num_groups = channels // 16)

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras must be distinct and at least one, got {list(self.cameras)}")
        for name in ("image_size", "crop", "width", "num_keypoints", "feature_dim", "group_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"VisionEncoderConfig.{name} must be a positive int, got {value!r}")
        if self.crop > self.image_size:
            raise ValueError(f"crop {self.crop} exceeds image_size {self.image_size}")
        if self.crop < 33:  # the trunk's output stride is 32
            raise ValueError(f"crop {self.crop} leaves the trunk a 1 x 1 map, whose keypoints do not depend on "
                             f"the image; need crop >= 33")
        if self.width % self.group_size:
            raise ValueError(f"width {self.width} must be a multiple of group_size {self.group_size} (group norm)")

    @property
    def keys(self) -> tuple[str, ...]:
        """The observation keys the encoder reads, one per camera."""
        return tuple(image_key(c) for c in self.cameras)

    @property
    def output_dim(self) -> int:
        """Features per frame, all cameras together."""
        return len(self.cameras) * self.feature_dim

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "cameras": list(self.cameras)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> VisionEncoderConfig:
        return cls(**dict(data))


def _norm(channels: int, group_size: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // group_size), channels)


class _BasicBlock(nn.Module):
    """ResNet's two 3x3 convolutions with a shortcut (a 1x1 projection where the shape changes)."""

    def __init__(self, cin: int, cout: int, stride: int, group_size: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = _norm(cout, group_size)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = _norm(cout, group_size)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or cin != cout:
            self.shortcut = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _norm(cout, group_size))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.norm1(self.conv1(x)))
        return torch.relu(self.norm2(self.conv2(y)) + self.shortcut(x))


class ResNet18Trunk(nn.Module):
    """ResNet-18 without its pooling and classifier, group norms for batch norms:
    ``(N, 3, c, c)`` -> ``(N, 8 * width, ceil(c / 32), ceil(c / 32))``."""

    def __init__(self, width: int = 64, group_size: int = 16) -> None:
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(3, width, 7, 2, 3, bias=False), _norm(width, group_size), nn.ReLU(),
                                  nn.MaxPool2d(3, 2, 1))
        stages, cin = [], width
        for i, cout in enumerate((width, 2 * width, 4 * width, 8 * width)):
            stride = 1 if i == 0 else 2
            stages += [_BasicBlock(cin, cout, stride, group_size), _BasicBlock(cout, cout, 1, group_size)]
            cin = cout
        self.stages = nn.Sequential(*stages)
        self.out_channels = cin

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x))


class SpatialSoftmax(nn.Module):
    """Keypoints of a feature map (Levine et al. 2016): a 1x1 convolution to K maps, a softmax over
    each map's positions, and its expected (x, y) in [-1, 1]: ``(N, C, H, W)`` -> ``(N, 2K)``."""

    def __init__(self, channels: int, num_keypoints: int) -> None:
        super().__init__()
        self.keypoints = nn.Conv2d(channels, num_keypoints, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        maps = self.keypoints(x)  # (N, K, H, W)
        h, w = maps.shape[-2:]
        attention = torch.softmax(rearrange(maps, "n k h w -> n k (h w)"), dim=-1)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h, dtype=x.dtype, device=x.device),
                                torch.linspace(-1, 1, w, dtype=x.dtype, device=x.device), indexing="ij")
        grid = torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1)  # (H * W, 2): x, y
        return rearrange(attention @ grid, "n k xy -> n (k xy)")


class CameraEncoder(nn.Module):
    """One camera's trunk, keypoints and linear map: ``(N, 3, c, c)`` -> ``(N, feature_dim)``."""

    def __init__(self, config: VisionEncoderConfig) -> None:
        super().__init__()
        self.trunk = ResNet18Trunk(config.width, config.group_size)
        self.pool = SpatialSoftmax(self.trunk.out_channels, config.num_keypoints)
        self.out = nn.Linear(2 * config.num_keypoints, config.feature_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.pool(self.trunk(x)))


def crop_images(x: torch.Tensor, size: int, generator: torch.Generator | None = None,
                random: bool = False) -> torch.Tensor:
    """``(N, 3, H, W)`` -> ``(N, 3, size, size)``: a random window per image (``random``, drawn from
    ``generator``) or the centre one."""
    n, _, h, w = x.shape
    if not random:
        top, left = (h - size) // 2, (w - size) // 2
        return x[:, :, top:top + size, left:left + size]
    tops = torch.randint(h - size + 1, (n,), generator=generator).tolist()
    lefts = torch.randint(w - size + 1, (n,), generator=generator).tolist()
    return torch.stack([x[i, :, t:t + size, l_:l_ + size] for i, (t, l_) in enumerate(zip(tops, lefts))])


class VisionEncoder(nn.Module):
    """Every camera's frames of an observation history -> their features (module docstring)."""

    def __init__(self, config: VisionEncoderConfig) -> None:
        super().__init__()
        self.config = config
        self.cameras = nn.ModuleDict({c: CameraEncoder(config) for c in config.cameras})

    def check(self, key: str, x: torch.Tensor | np.ndarray, obs_horizon: int) -> None:
        """Raise a one-line error naming ``key`` unless ``x`` is ``(B, To, H, W, 3)`` frames of the
        configured size."""
        s = self.config.image_size
        shape = tuple(x.shape)
        if len(shape) != 5 or shape[1:] != (obs_horizon, s, s, 3):
            raise ValueError(f"observation {key!r} must hold (B, {obs_horizon}, {s}, {s}, 3) frames (uint8, HWC), "
                             f"got shape {shape}")

    def forward(self, images: Mapping[str, torch.Tensor | np.ndarray], obs_horizon: int, *, augment: bool = False,
                generator: torch.Generator | None = None) -> torch.Tensor:
        """``{"<camera>_image": (B, To, H, W, 3)}`` pixel values 0-255 (uint8, or any numeric dtype) ->
        ``(B, To, cameras * feature_dim)``; ``augment``: random crops drawn from ``generator``."""
        param = next(self.parameters())
        feats = []
        for camera, key in zip(self.config.cameras, self.config.keys):
            x = images[key]
            self.check(key, x, obs_horizon)
            if not isinstance(x, torch.Tensor):
                x = np.asarray(x)
                x = x if x.flags.writeable else x.copy()  # e.g. frames decoded from a network message
            x = torch.as_tensor(x, device=param.device)
            frames = rearrange(x, "b t h w c -> (b t) c h w").to(param.dtype) / 255.0
            frames = crop_images(frames, self.config.crop, generator, random=augment)
            feats.append(rearrange(self.cameras[camera](frames), "(b t) f -> b t f", t=obs_horizon))
        return torch.cat(feats, dim=-1)
