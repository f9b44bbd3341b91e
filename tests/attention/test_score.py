"""The score network's Jacobian smoothness term (attention/score.py): Hutchinson's estimate against
the exact Jacobian, and its effect when training with it (training/scores.py)."""

import numpy as np
import torch

from sahorizon.attention.estimator import EstimatorConfig
from sahorizon.attention.score import ScoreNet, ScoreNetConfig
from sahorizon.training.scores import fit_estimator


def _exact(net, x, sigma, cond):
    """``||∂F/∂u||_F² / obs_dim`` per row, from the full Jacobian."""
    sd = net.config.sigma_data
    out = []
    for i in range(len(x)):
        u = x[i : i + 1] / (sigma[i] ** 2 + sd**2).sqrt()
        jac = torch.autograd.functional.jacobian(lambda v: net.network(v, sigma[i : i + 1], cond[i : i + 1]), u)
        out.append(float((jac**2).sum()) / x.shape[1])
    return np.array(out)


def test_hutchinson_estimate_matches_the_exact_jacobian_norm():
    torch.manual_seed(0)
    net = ScoreNet(ScoreNetConfig(obs_dim=5, cond_dim=2, hidden=32, depth=2))
    for p in net.out.parameters():  # the zero-initialised read-out would make the term vanish
        torch.nn.init.normal_(p, std=0.3)
    x, cond = torch.randn(1, 5).repeat(4000, 1), torch.randn(1, 2).repeat(4000, 1)
    sigma = torch.full((4000,), 0.3)
    exact = _exact(net, x[:1], sigma[:1], cond[:1])[0]
    estimate = float(net.jacobian_penalty(x, sigma, cond, generator=torch.Generator().manual_seed(1)).detach())
    assert exact > 0 and abs(estimate - exact) / exact < 0.1  # 4000 probes of one row
    # differentiable in the weights
    net.zero_grad()
    net.jacobian_penalty(x[:8], sigma[:8], cond[:8]).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())


def test_training_with_the_penalty_flattens_the_learned_field():
    rng = np.random.default_rng(0)
    o = rng.uniform(-1, 1, (600, 2))
    a = np.sin(3 * o[:, :1]) + 0.1 * rng.normal(size=(600, 1))
    plain = EstimatorConfig(hidden=32, depth=1, steps=150, batch_size=64, warmup_steps=5, threads=1)
    smooth = EstimatorConfig(**{**plain.to_dict(), "jacobian_penalty": 10.0, "jacobian_rows": 32})
    assert EstimatorConfig.from_dict(smooth.to_dict()) == smooth
    norms = []
    for cfg in (plain, smooth):
        est = fit_estimator(o, a, config=cfg, seed=0)
        x = est.normalizer.normalize("obs", torch.from_numpy(o[:64]).float())
        c = est.normalizer.normalize("action", torch.from_numpy(a[:64]).float())
        sigma = torch.full((64,), 0.1)
        norms.append(_exact(est.net, x, sigma, c).mean())
    assert norms[1] < 0.5 * norms[0], norms
