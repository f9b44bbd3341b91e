"""Executor semantics and the horizon-rule conformance suite (every rule must pass it)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.execution import ChunkExecutor, FixedHorizon, HorizonDecision, RandomHorizon
from sahorizon.horizon import SAHorizon, sa_horizon
from sahorizon.policies import DiffusionPolicy
from sahorizon.policies.diffusion import DiffusionPolicyConfig
from sahorizon.policies.unet import UNetConfig

DIMS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}
T_H = 8


@pytest.fixture(scope="module")
def policy():
    rng = np.random.default_rng(0)
    stats = {k: rng.normal(size=(50, d)) for k, d in DIMS.items()} | {"action": rng.normal(size=(50, 10))}
    cfg = DiffusionPolicyConfig(obs_keys=tuple(DIMS), obs_dims=DIMS, pred_horizon=T_H,
                                unet=UNetConfig(down_dims=(16, 32)), num_inference_steps=2)
    torch.manual_seed(0)
    return DiffusionPolicy(cfg, MinMaxNormalizer.fit(stats)).eval()


def _obs(t: int) -> dict[str, np.ndarray]:
    return {k: np.full(d, float(t)) for k, d in DIMS.items()}


def _forecaster():
    """A real (untrained) SA forecaster over the same observation keys, T_H = 8."""
    from sahorizon.attention.features import FeatureMap
    from sahorizon.attention.forecaster import Forecaster, ForecasterConfig

    rng = np.random.default_rng(1)
    frames = {k: rng.normal(size=(40, d)) for k, d in DIMS.items()}
    features = FeatureMap.fit(frames, task="lift")
    norm = MinMaxNormalizer.fit({"obs": rng.normal(size=(40, features.dim)), "action": rng.normal(size=(40, 10))})
    torch.manual_seed(0)
    cfg = ForecasterConfig(obs_dim=features.dim, pred_horizon=T_H, d_model=16, n_layers=1, n_heads=2)
    return Forecaster(cfg, features, norm, torch.tensor([0.0, 1.0, 1e-3])).eval()


FORECASTER = _forecaster()
RULES = [FixedHorizon(1), FixedHorizon(3), FixedHorizon(T_H),
         SAHorizon(FORECASTER, c_att=0.0), SAHorizon(FORECASTER, c_att=3.0), SAHorizon(FORECASTER, c_att=1e9),
         RandomHorizon((1, 2, 8)), RandomHorizon((T_H,), seed=4)]


@pytest.mark.parametrize("rule", RULES, ids=repr)
def test_rule_conformance(rule):
    """Every horizon rule: T_a in [1, T_H], pure (same input, same answer), logs are a mapping."""
    chunk = np.random.default_rng(0).normal(size=(T_H, 7))
    history = {k: np.zeros((2, d)) for k, d in DIMS.items()}
    first, second = rule.decide(chunk, history), rule.decide(chunk, history)
    assert isinstance(first, HorizonDecision)
    assert 1 <= first.exec_horizon <= T_H
    assert first.exec_horizon == second.exec_horizon
    assert isinstance(dict(first.info), dict)


def test_sa_rule_applies_eq21_to_its_forecast():
    chunk = np.random.default_rng(2).normal(size=(T_H, 7))
    history = {k: np.ones((2, d)) for k, d in DIMS.items()}
    for c_att in (0.0, 1.0, 3.0, 1e9):
        rule = SAHorizon(FORECASTER, c_att=c_att)
        decision = rule.decide(chunk, history)
        forecast = np.asarray(decision.info["forecast"])
        assert forecast.shape == (T_H,) and np.all(forecast >= 0)
        assert decision.exec_horizon == sa_horizon(rule.forecast(chunk, history), c_att)
    assert SAHorizon(FORECASTER, c_att=0.0).decide(chunk, history).exec_horizon == 1
    assert SAHorizon(FORECASTER, c_att=1e9).decide(chunk, history).exec_horizon == T_H


def test_random_rule_draws_its_values_evenly_and_reproducibly():
    rng = np.random.default_rng(5)
    rule = RandomHorizon((2, 4, 7))
    chunks = [rng.normal(size=(T_H, 7)) for _ in range(600)]
    draws = [rule.decide(c, {}).exec_horizon for c in chunks]
    assert set(draws) == {2, 4, 7}
    assert abs(np.mean(draws) - rule.mean) < 0.6  # sd 2 / sqrt(600) = 0.08
    assert draws == [rule.decide(c, {}).exec_horizon for c in chunks]
    assert draws != [RandomHorizon((2, 4, 7), seed=1).decide(c, {}).exec_horizon for c in chunks]
    with pytest.raises(ValueError, match="exceeds"):
        RandomHorizon((T_H + 1,)).decide(chunks[0], {})
    with pytest.raises(ValueError, match="non-empty"):
        RandomHorizon(())


@pytest.mark.parametrize("t_a", [1, 3, T_H])
def test_executor_resamples_every_t_a_steps(policy, t_a):
    ex = ChunkExecutor(policy, FixedHorizon(t_a), torch.Generator().manual_seed(0))
    for t in range(10):
        action = ex.act(_obs(t))
        assert action.shape == (7,)
    assert [r.step for r in ex.records] == list(range(0, 10, t_a))
    assert all(r.exec_horizon == t_a and r.sample_seconds > 0 for r in ex.records)


def test_executor_executes_the_chunk_in_order(policy):
    """The actions returned are the sampled chunk's first T_a, a_t first."""
    gen_seed = 3
    ex = ChunkExecutor(policy, FixedHorizon(4), torch.Generator().manual_seed(gen_seed))
    got = np.stack([ex.act(_obs(0)) for _ in range(4)])
    history = {k: v[None] for k, v in ex.obs_history().items()}
    expected = policy.predict_chunk(history, generator=torch.Generator().manual_seed(gen_seed))[0]
    np.testing.assert_allclose(got, np.asarray(expected, dtype=np.float64)[:4], rtol=1e-6, atol=1e-6)


def test_history_pads_with_first_frame_then_slides(policy):
    ex = ChunkExecutor(policy, FixedHorizon(2))
    ex.act(_obs(5))
    np.testing.assert_array_equal(ex.obs_history()["object"][:, 0], [5, 5])
    ex.act(_obs(6))
    ex.act(_obs(7))
    np.testing.assert_array_equal(ex.obs_history()["object"][:, 0], [6, 7])


def test_bad_rule_output_and_missing_keys_are_refused(policy):
    class TooLong:
        def decide(self, chunk, history):
            return HorizonDecision(len(chunk) + 1)

    with pytest.raises(ValueError, match="outside"):
        ChunkExecutor(policy, TooLong()).act(_obs(0))
    with pytest.raises(KeyError, match="object"):
        ChunkExecutor(policy, FixedHorizon(1)).act({"robot0_eef_pos": np.zeros(3)})
    with pytest.raises(ValueError, match="exec_horizon"):
        FixedHorizon(0)
    with pytest.raises(ValueError, match="exceeds"):
        FixedHorizon(T_H + 1).decide(np.zeros((T_H, 7)), {})
