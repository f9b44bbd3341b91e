"""The plain-torch vision encoder: shapes, group norm's batch independence, crops, bad frames."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sahorizon.policies.vision import (
    ResNet18Trunk,
    SpatialSoftmax,
    VisionEncoder,
    VisionEncoderConfig,
    crop_images,
    image_key,
)

TINY = VisionEncoderConfig(cameras=("agentview", "robot0_eye_in_hand"), image_size=40, crop=36, width=16,
                           num_keypoints=4, feature_dim=8)


def frames(batch: int, to: int = 2, size: int = 40, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.integers(0, 256, (batch, to, size, size, 3), dtype=np.uint8) for k in TINY.keys}


def test_keys_and_output_shape() -> None:
    assert TINY.keys == ("agentview_image", "robot0_eye_in_hand_image")
    assert image_key("agentview") == "agentview_image"
    torch.manual_seed(0)
    enc = VisionEncoder(TINY).eval()
    out = enc(frames(3), obs_horizon=2)
    assert out.shape == (3, 2, TINY.output_dim) == (3, 2, 16)
    out.sum().backward()  # gradients reach the trunk
    assert enc.cameras["agentview"].trunk.stem[0].weight.grad is not None


def test_trunk_is_resnet18_sized() -> None:
    """The full-width trunk has ResNet-18's convolution weights (11.17 M; its classifier aside)
    and its output stride 32: a 76 crop becomes a 3 x 3 map of 512 channels."""
    trunk = ResNet18Trunk(width=64)
    convs = sum(m.weight.numel() for m in trunk.modules() if isinstance(m, torch.nn.Conv2d))
    assert convs == 11_166_912
    with torch.no_grad():
        assert trunk(torch.zeros(1, 3, 76, 76)).shape == (1, 512, 3, 3)
    half = ResNet18Trunk(width=32)
    assert sum(p.numel() for p in half.parameters()) < sum(p.numel() for p in trunk.parameters()) / 3.9


def test_group_norm_makes_each_sample_independent_of_its_batch() -> None:
    torch.manual_seed(0)
    enc = VisionEncoder(TINY).eval()
    batch = frames(4)
    with torch.no_grad():
        together = enc(batch, obs_horizon=2)
        alone = enc({k: v[2:3] for k, v in batch.items()}, obs_horizon=2)
    torch.testing.assert_close(alone[0], together[2], rtol=1e-5, atol=1e-6)


def test_spatial_softmax_finds_a_peak() -> None:
    pool = SpatialSoftmax(1, 1)
    with torch.no_grad():
        pool.keypoints.weight.fill_(1.0)
        pool.keypoints.bias.zero_()
    x = torch.zeros(1, 1, 5, 7)
    x[0, 0, 4, 6] = 50.0  # bottom right: x = +1, y = +1
    torch.testing.assert_close(pool(x), torch.tensor([[1.0, 1.0]]), atol=1e-4, rtol=0)
    x = torch.zeros(1, 1, 5, 7)
    x[0, 0, 0, 0] = 50.0
    torch.testing.assert_close(pool(x), torch.tensor([[-1.0, -1.0]]), atol=1e-4, rtol=0)


def test_crops_centre_at_inference_random_in_training() -> None:
    x = torch.arange(2 * 3 * 6 * 6, dtype=torch.float32).reshape(2, 3, 6, 6)
    centre = crop_images(x, 4)
    torch.testing.assert_close(centre, x[:, :, 1:5, 1:5])
    a = crop_images(x, 4, torch.Generator().manual_seed(1), random=True)
    b = crop_images(x, 4, torch.Generator().manual_seed(1), random=True)
    torch.testing.assert_close(a, b)  # seeded
    windows = {tuple(crop_images(x, 4, torch.Generator().manual_seed(s), random=True)[0, 0, 0, :1].tolist())
               for s in range(20)}
    assert len(windows) > 1  # not always the same window


def test_augmented_encoding_differs_from_inference() -> None:
    torch.manual_seed(0)
    enc = VisionEncoder(TINY)
    batch = frames(2)
    with torch.no_grad():
        plain = enc(batch, obs_horizon=2)
        again = enc(batch, obs_horizon=2)
        augmented = enc(batch, obs_horizon=2, augment=True, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(plain, again)
    assert not torch.allclose(plain, augmented)


@pytest.mark.parametrize("shape", [(2, 2, 41, 40, 3), (2, 3, 40, 40, 3), (2, 2, 40, 40), (2, 2, 3, 40, 40)])
def test_wrong_frames_are_named(shape: tuple[int, ...]) -> None:
    enc = VisionEncoder(TINY)
    batch = frames(2)
    batch["robot0_eye_in_hand_image"] = np.zeros(shape, dtype=np.uint8)
    with pytest.raises(ValueError, match=r"'robot0_eye_in_hand_image' must hold \(B, 2, 40, 40, 3\).*got shape"):
        enc(batch, obs_horizon=2)


def test_config_checks_and_round_trip() -> None:
    assert VisionEncoderConfig.from_dict(TINY.to_dict()) == TINY
    with pytest.raises(ValueError, match="crop 90 exceeds image_size 84"):
        VisionEncoderConfig(crop=90)
    with pytest.raises(ValueError, match="crop 32 leaves the trunk a 1 x 1 map"):
        VisionEncoderConfig(image_size=40, crop=32)
    with pytest.raises(ValueError, match="distinct"):
        VisionEncoderConfig(cameras=("agentview", "agentview"))
    with pytest.raises(ValueError, match="multiple of group_size"):
        VisionEncoderConfig(width=24)
