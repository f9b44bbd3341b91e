from __future__ import annotations

import pytest
import torch

from sahorizon.policies import PAPER, ConditionalUnet1D, UNetConfig

from .conftest import TINY_UNET, tiny_config


def test_output_shape_and_timestep_forms():
    net = ConditionalUnet1D(action_dim=10, global_cond_dim=12, config=TINY_UNET)
    x, cond = torch.randn(3, 8, 10), torch.randn(3, 12)
    out = net(x, torch.tensor(7), cond)
    assert out.shape == (3, 8, 10)
    torch.testing.assert_close(net(x, torch.full((3,), 7), cond), out)
    torch.testing.assert_close(net(x, 7, cond), out)


def test_three_levels_and_conditioning_is_used():
    net = ConditionalUnet1D(action_dim=7, global_cond_dim=4, config=UNetConfig(down_dims=(8, 16, 16), step_embed_dim=8))
    x, cond = torch.randn(2, 16, 7), torch.randn(2, 4)
    out = net(x, torch.tensor([0, 50]), cond)
    assert out.shape == (2, 16, 7)
    assert not torch.allclose(net(x, torch.tensor([0, 50]), cond + 1.0), out)
    assert not torch.allclose(net(x, torch.tensor([1, 51]), cond), out)


def test_time_axis_must_divide_by_the_number_of_halvings():
    net = ConditionalUnet1D(action_dim=7, global_cond_dim=4, config=UNetConfig(down_dims=(8, 16, 16), step_embed_dim=8))
    with pytest.raises(ValueError, match=r"divisible by 2\*\*\(len\(down_dims\)-1\) = 4"):
        net(torch.randn(1, 6, 7), 0, torch.randn(1, 4))
    with pytest.raises(ValueError, match="divisible"):
        tiny_config(pred_horizon=6, unet=UNetConfig(down_dims=(8, 16, 16)))


def test_bad_inputs():
    net = ConditionalUnet1D(action_dim=7, global_cond_dim=4, config=TINY_UNET)
    with pytest.raises(ValueError, match="global_cond"):
        net(torch.randn(2, 8, 7), 0, torch.randn(2, 5))
    with pytest.raises(ValueError, match="sample"):
        net(torch.randn(2, 8, 6), 0, torch.randn(2, 4))
    with pytest.raises(ValueError, match="timestep"):
        net(torch.randn(2, 8, 7), torch.zeros(3), torch.randn(2, 4))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(down_dims=()), "at least one"),
        (dict(down_dims=(12, 16)), "n_groups"),
        (dict(kernel_size=4), "odd"),
        (dict(step_embed_dim=7), "even"),
        (dict(n_groups=0), "positive"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        UNetConfig(**kwargs)


def test_presets_and_dict_round_trip():
    assert UNetConfig().down_dims == (64, 128, 256)
    assert PAPER.down_dims == (256, 512, 1024)
    assert UNetConfig.from_dict(PAPER.to_dict()) == PAPER
    with pytest.raises(ValueError, match="did you mean 'kernel_size'"):
        UNetConfig.from_dict({"kernel_sise": 3})
