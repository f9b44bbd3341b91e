"""Tiny real policies for fast tests: a 2-level UNet (16, 32 channels), T_H = 8, two small obs keys."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
import torch

from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.data.rotation import actions_to_rot6d
from sahorizon.policies import ConsistencyPolicy, DiffusionPolicy, DiffusionPolicyConfig, UNetConfig

OBS_DIMS = {"robot0_eef_pos": 3, "object": 5}
TINY_UNET = UNetConfig(down_dims=(16, 32), kernel_size=3, n_groups=8, step_embed_dim=16)


def tiny_config(**overrides) -> DiffusionPolicyConfig:
    kwargs = dict(obs_keys=tuple(OBS_DIMS), obs_dims=OBS_DIMS, obs_horizon=2, pred_horizon=8, unet=TINY_UNET)
    return DiffusionPolicyConfig(**{**kwargs, **overrides})


def fit_normalizer(obs_dims: dict[str, int] = OBS_DIMS, rot6d: bool = True, seed: int = 0) -> MinMaxNormalizer:
    rng = np.random.default_rng(seed)
    data = {k: rng.normal(size=(64, d)) for k, d in obs_dims.items()}
    actions = np.concatenate(
        [rng.uniform(-0.5, 0.5, (64, 3)), rng.uniform(-2.0, 2.0, (64, 3)), rng.choice([-1.0, 1.0], (64, 1))], axis=1
    )
    data["action"] = actions_to_rot6d(actions) if rot6d else actions
    return MinMaxNormalizer.fit(data)


def tiny_diffusion(**overrides) -> DiffusionPolicy:
    torch.manual_seed(0)
    config = tiny_config(**overrides)
    return DiffusionPolicy(config, fit_normalizer(dict(config.obs_dims), rot6d=config.rot6d)).eval()


def random_obs(spec, batch: int = 2, seed: int = 1) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.normal(size=(batch, spec.obs_horizon, d)).astype(np.float32) for k, d in spec.obs_dims}


def random_batch(policy: DiffusionPolicy, batch: int = 4, seed: int = 2) -> dict:
    rng = np.random.default_rng(seed)
    c = policy.config
    obs = {k: torch.from_numpy(v) for k, v in random_obs(c.spec, batch, seed).items()}
    lo, hi = policy.normalizer.bounds("action")
    u = torch.from_numpy(rng.uniform(size=(batch, c.pred_horizon, c.action_dim)))
    return {"obs": obs, "action": (lo + u * (hi - lo)).float()}


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def tiny_consistency(num_inference_steps: int = 1, **overrides) -> ConsistencyPolicy:
    """A student of :func:`tiny_diffusion` (its weights, zeros on the target level's embedding)."""
    return ConsistencyPolicy.from_teacher(tiny_diffusion(**overrides), num_inference_steps).eval()


# One tiny instance per registered policy; the conformance suite checks this covers POLICIES.
TINY_POLICIES: dict[str, Callable[[], torch.nn.Module]] = {"diffusion": tiny_diffusion, "consistency": tiny_consistency}
# Settings of a registered policy that change how it samples, run through the same suite: "<name> (<what>)".
TINY_VARIANTS: dict[str, Callable[[], torch.nn.Module]] = {
    "consistency (edm output)": lambda: ConsistencyPolicy.from_teacher(tiny_diffusion(), output="edm").eval(),
    "consistency (hybrid output)": lambda: ConsistencyPolicy.from_teacher(tiny_diffusion(), output="hybrid").eval(),
    "diffusion (v prediction)": lambda: tiny_diffusion(prediction_type="v_prediction"),
    "consistency (v output)": lambda: ConsistencyPolicy.from_teacher(tiny_diffusion(prediction_type="v_prediction"),
                                                                     output="v").eval(),
    "consistency (noise scale 0)": lambda: tempered_student(tiny_consistency(), 0.0)}


def tempered_student(student: ConsistencyPolicy, scale: float) -> ConsistencyPolicy:
    """The same weights sampled with their Gaussian draws times ``scale`` (``noise_scale``)."""
    tempered = ConsistencyPolicy(replace(student.config, noise_scale=scale), student.normalizer)
    tempered.load_state_dict(student.state_dict())
    return tempered.eval()


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """The test machine's cores are shared; tiny ops on contended intra-op threads run ~100x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def policy() -> DiffusionPolicy:
    return tiny_diffusion()
