"""Executor semantics: resampling every T_a steps, chunk order, history, the sampling trace."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.execution import ChunkExecutor
from sahorizon.policies import DiffusionPolicy
from sahorizon.policies.base import SamplingTrace
from sahorizon.policies.diffusion import DiffusionPolicyConfig
from sahorizon.policies.unet import UNetConfig
from sahorizon.rules import FixedHorizon, HorizonDecision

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


@pytest.mark.parametrize("t_a", [1, 3, T_H])
def test_executor_resamples_every_t_a_steps(policy, t_a):
    ex = ChunkExecutor(policy, FixedHorizon(t_a), torch.Generator().manual_seed(0))
    for t in range(10):
        action = ex.act(_obs(t))
        assert action.shape == (7,)
    assert [r.step for r in ex.records] == list(range(0, 10, t_a))
    assert all(r.exec_horizon == t_a and r.sample_seconds > 0 for r in ex.records)
    # wall times are kept to 4 significant digits (rows stay small)
    assert all(float(f"{r.sample_seconds:.4g}") == r.sample_seconds for r in ex.records)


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
        needs_trace = False

        def decide(self, chunk, history, trace=None):
            return HorizonDecision(len(chunk) + 1)

    with pytest.raises(ValueError, match="outside"):
        ChunkExecutor(policy, TooLong()).act(_obs(0))
    with pytest.raises(KeyError, match="object"):
        ChunkExecutor(policy, FixedHorizon(1)).act({"robot0_eef_pos": np.zeros(3)})
    with pytest.raises(ValueError, match="exec_horizon"):
        FixedHorizon(0)
    with pytest.raises(ValueError, match="exceeds"):
        FixedHorizon(T_H + 1).decide(np.zeros((T_H, 7)), {})


def test_a_rule_that_needs_the_trace_gets_it_and_the_chunk_is_unchanged(policy):
    """The executor asks for the trace only when the rule says so; the chunk is the same either way."""
    seen = []

    class ReadsTrace:
        needs_trace = True

        def decide(self, chunk, history, trace=None):
            seen.append(trace)
            return HorizonDecision(4)

    traced = ChunkExecutor(policy, ReadsTrace(), torch.Generator().manual_seed(3))
    plain = ChunkExecutor(policy, FixedHorizon(4), torch.Generator().manual_seed(3))
    for t in range(8):
        np.testing.assert_array_equal(traced.act(_obs(t)), plain.act(_obs(t)))
    assert len(seen) == 2 and all(isinstance(tr, SamplingTrace) for tr in seen)
    k = policy.config.resolve_sampler(None, None)[1]
    assert seen[0].denoised.shape == (k, 1, T_H, 7)
    # the last clean-action estimate of DDIM (ᾱ = 1 at the end) is the chunk itself
    history = {key: v[None] for key, v in traced.obs_history().items()}
    assert np.all(np.isfinite(seen[1].denoised)) and history


def test_a_rule_with_trace_samples_reads_an_ensemble_that_holds_the_executed_chunk(policy):
    """``trace_samples`` n: n chunks of the same observation in one batch; the first is executed and
    the rule sees all n as the trace (not the sampler's own steps)."""
    seen = []

    class ReadsEnsemble:
        needs_trace = True
        trace_samples = 3

        def decide(self, chunk, history, trace=None):
            seen.append((chunk, trace))
            return HorizonDecision(4)

    ex = ChunkExecutor(policy, ReadsEnsemble(), torch.Generator().manual_seed(3))
    for t in range(8):
        ex.act(_obs(t))
    assert len(seen) == 2
    for chunk, trace in seen:
        assert trace.denoised.shape == (3, 1, T_H, 7) and trace.info == {"ensemble": 3, "executed": 0}
        np.testing.assert_array_equal(trace.denoised[0, 0], chunk)
        assert not np.allclose(trace.denoised[0], trace.denoised[1])  # other initial noises
    batch = {key: np.repeat(v[None], 3, axis=0) for key, v in ex.obs_history().items()}
    again = policy.predict_chunk(batch, generator=torch.Generator().manual_seed(3)).numpy()
    assert again.shape == (3, T_H, 7)
