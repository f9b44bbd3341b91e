"""The denoising-variance rule on real sampling traces of a (tiny, untrained) Diffusion Policy."""

import numpy as np
import pytest
import torch

from sahorizon.policies.base import SamplingTrace
from sahorizon.rules import DVACSpec
from sahorizon.rules.dvac import position_variance, stable_prefix


def test_stable_prefix_counts_the_settled_leading_steps():
    v = np.array([0.0, 0.1, 0.2, 5.0, 0.1, 9.0])
    assert stable_prefix(v, 1.0) == 3 and stable_prefix(v, 10.0) == 6 and stable_prefix(v, 0.0) == 1
    assert stable_prefix(v, 0.0, t_min=2) == 2 and stable_prefix(v, 0.15) == 2


def test_variance_is_over_the_last_estimates_of_the_position():
    est = np.zeros((5, 1, 4, 7))
    est[-1, 0, 2, 0] = 2.0  # the last estimate moved step 2's x by 2 m
    est[0, 0, 1, 5] = 9.0  # an early estimate and a rotation dimension: ignored
    v = position_variance(SamplingTrace(est), window=2)
    assert v.tolist() == pytest.approx([0.0, 0.0, 1.0, 0.0])


def test_on_a_real_policy_trace_and_its_offline_proposal():
    from sahorizon.data.normalizer import MinMaxNormalizer
    from sahorizon.policies import DiffusionPolicy, DiffusionPolicyConfig, UNetConfig

    rng = np.random.default_rng(0)
    dims = {"robot0_eef_pos": 3, "object": 5}
    stats = {k: rng.normal(size=(50, d)) for k, d in dims.items()} | {"action": rng.normal(size=(50, 10))}
    torch.manual_seed(0)
    cfg = DiffusionPolicyConfig(obs_keys=tuple(dims), obs_dims=dims, pred_horizon=8,
                                unet=UNetConfig(down_dims=(16, 32)), num_inference_steps=4)
    policy = DiffusionPolicy(cfg, MinMaxNormalizer.fit(stats)).eval()
    obs = {k: rng.normal(size=(1, 2, d)).astype(np.float32) for k, d in dims.items()}
    traced = policy.predict_chunk(obs, generator=torch.Generator().manual_seed(0), trace=True)
    chunk = traced.actions[0].numpy()
    decisions = [DVACSpec(t).build().decide(chunk, {}, traced.trace) for t in (0.0, 1e-4, 1e9)]
    assert [d.exec_horizon for d in decisions] == sorted(d.exec_horizon for d in decisions)
    assert decisions[-1].exec_horizon == len(chunk) and len(decisions[0].info["variance"]) == len(chunk)
    infos = [d.info for d in decisions]
    proposal = DVACSpec().propose_threshold(infos, target=4)
    assert proposal is not None and proposal >= 0
    with pytest.raises(ValueError, match="needs the sampling trace"):
        DVACSpec(0.1).build().decide(chunk, {})


def test_a_one_step_consistency_trace_is_refused_and_three_steps_serve():
    from tests.policies.conftest import random_obs, tiny_consistency

    policy = tiny_consistency()
    obs = random_obs(policy.config.spec, batch=1)
    rule = DVACSpec(1e9).build()
    for steps in (1, 3):
        traced = policy.predict_chunk(obs, generator=torch.Generator().manual_seed(0), trace=True,
                                      num_inference_steps=steps)
        chunk = traced.actions[0].numpy()
        if steps == 1:  # a single estimate has no variance: every threshold would run the whole chunk
            with pytest.raises(ValueError, match=r"holds 1 .*samples: 4.*--num-inference-steps 3"):
                rule.decide(chunk, {}, traced.trace)
        else:
            assert rule.decide(chunk, {}, traced.trace).exec_horizon == len(chunk)


def test_with_samples_a_one_step_policy_is_read_through_an_ensemble_in_closed_loop():
    """CP-1 leaves one estimate; with ``samples`` the executor hands the rule n chunks of the same
    observation and the variance is theirs. A mismatched trace is refused."""
    from sahorizon.execution import ChunkExecutor
    from tests.policies.conftest import random_obs, tiny_consistency

    policy = tiny_consistency()
    spec = DVACSpec(1e-6, samples=4)
    assert DVACSpec.for_cell(16, {"samples": 4}) == DVACSpec(0.0, samples=4)
    assert DVACSpec.from_fields({k: v for k, v in spec.to_dict().items() if k != "name"}) == spec
    assert spec.with_threshold(2.0).samples == 4 and spec.build().trace_samples == 4
    with pytest.raises(ValueError, match="samples >= 1"):
        DVACSpec(samples=0)
    obs = {k: np.asarray(v)[0, -1] for k, v in random_obs(policy.config.spec, batch=1).items()}
    decisions = {}
    for threshold in (0.0, 1e9):
        ex = ChunkExecutor(policy, DVACSpec(threshold, samples=4).build(), torch.Generator().manual_seed(0))
        ex.act(obs)
        decisions[threshold] = ex.records[0]
    assert decisions[1e9].exec_horizon == policy.config.pred_horizon and decisions[0.0].exec_horizon == 1
    variance = np.asarray(decisions[0.0].info["variance"])
    assert variance.shape == (policy.config.pred_horizon,) and np.all(variance > 0)
    one = policy.predict_chunk({k: np.repeat(v[None, None], 2, axis=1) for k, v in obs.items()},
                               generator=torch.Generator().manual_seed(0), trace=True)
    with pytest.raises(ValueError, match="samples=4 reads an ensemble trace of at least as many chunks"):
        spec.build().decide(one.actions[0].numpy(), {}, one.trace)
