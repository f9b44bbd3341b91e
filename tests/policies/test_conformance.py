"""Every entry of POLICIES satisfies the ChunkPolicy contract (DESIGN.md, style 10)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sahorizon.policies import POLICIES, ChunkPolicy, PolicySpec, get_policy_class, load_policy, save_policy

from .conftest import TINY_POLICIES, TINY_VARIANTS, gen, random_obs


def test_every_registered_policy_has_a_tiny_instance():
    assert set(TINY_POLICIES) == set(POLICIES), "add a tiny factory to tests/policies/conftest.py"


@pytest.fixture(params=sorted(POLICIES) + sorted(TINY_VARIANTS))
def any_policy(request):
    policy = (TINY_POLICIES | TINY_VARIANTS)[request.param]()
    assert type(policy) is get_policy_class(request.param.split(" (")[0])
    return policy


def test_spec_fields(any_policy):
    assert isinstance(any_policy, ChunkPolicy)
    spec = any_policy.spec
    assert isinstance(spec, PolicySpec)
    assert spec.action_dim == 7
    assert spec.obs_keys == tuple(k for k, _ in spec.obs_dims)
    assert all(isinstance(d, int) and d > 0 for _, d in spec.obs_dims)
    assert spec.obs_horizon >= 1 and spec.pred_horizon >= 1
    hash(spec)  # frozen and hashable


def test_chunk_shape_dtype_and_values(any_policy):
    spec = any_policy.spec
    obs = random_obs(spec, batch=3)
    chunk = any_policy.predict_chunk(obs, gen(0))
    assert chunk.shape == (3, spec.pred_horizon, 7)
    assert chunk.dtype == torch.float32
    assert torch.isfinite(chunk).all()
    # Axis-angle part is a rotation vector with angle in [0, π].
    assert (chunk[..., 3:6].norm(dim=-1) <= np.pi + 1e-5).all()


def test_numpy_and_torch_inputs_agree_and_extra_keys_are_ignored(any_policy):
    obs = random_obs(any_policy.spec)
    from_numpy = any_policy.predict_chunk(obs, gen(3))
    as_torch = {k: torch.from_numpy(v) for k, v in obs.items()}
    as_torch["unused_camera"] = torch.zeros(2, 2, 84)
    torch.testing.assert_close(any_policy.predict_chunk(as_torch, gen(3)), from_numpy, rtol=0, atol=0)


def test_bad_observations_fail_loudly(any_policy):
    spec = any_policy.spec
    obs = random_obs(spec)
    with pytest.raises(KeyError, match=spec.obs_keys[0]):
        any_policy.predict_chunk({k: v for k, v in obs.items() if k != spec.obs_keys[0]})
    key = spec.obs_keys[-1]
    with pytest.raises(ValueError, match=key):
        any_policy.predict_chunk({**obs, key: obs[key][:, :, :-1]})
    with pytest.raises(ValueError, match=key):
        any_policy.predict_chunk({**obs, key: obs[key][0]})  # no batch axis


def test_same_seed_same_chunk_and_checkpoint_round_trip(any_policy, tmp_path):
    obs = random_obs(any_policy.spec)
    first = any_policy.predict_chunk(obs, gen(5))
    assert torch.equal(any_policy.predict_chunk(obs, gen(5)), first)
    loaded = load_policy(save_policy(any_policy, tmp_path / "ckpt"))
    assert type(loaded) is type(any_policy)
    assert loaded.spec == any_policy.spec
    assert torch.equal(loaded.predict_chunk(obs, gen(5)), first)
