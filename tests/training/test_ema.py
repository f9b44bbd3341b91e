import torch

from sahorizon.training.ema import EMA
from sahorizon.training.policy import TrainConfig, lr_at


def test_ema_warms_up_then_tracks():
    net = torch.nn.Linear(2, 1)
    ema = EMA(net)
    assert ema.decay(0) == 0.0 and 0.99 < ema.decay(10_000) <= 0.9999
    with torch.no_grad():
        net.weight.fill_(1.0)
    ema.update(net, 0)  # decay 0: copies
    assert torch.equal(ema.model.weight, net.weight)
    with torch.no_grad():
        net.weight.fill_(3.0)
    ema.update(net, 1)  # decay 1 - 2**-0.75 ≈ 0.405
    assert torch.allclose(ema.model.weight, torch.full_like(net.weight, 1.0 * 0.4054 + 3.0 * 0.5946), atol=1e-3)
    assert not ema.model.weight.requires_grad


def test_lr_warmup_then_cosine_to_zero():
    cfg = TrainConfig(data="x", out="y", lr=1e-3, warmup_steps=10)
    assert lr_at(0, cfg, 100) == 1e-4
    assert lr_at(9, cfg, 100) == 1e-3
    assert abs(lr_at(55, cfg, 100) - 5e-4) < 1e-9
    assert lr_at(100, cfg, 100) < 1e-12
