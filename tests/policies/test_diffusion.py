from __future__ import annotations

import json
import threading

import numpy as np
import pytest
import torch

from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.policies import DiffusionPolicy, DiffusionPolicyConfig, UNetConfig

from .conftest import OBS_DIMS, fit_normalizer, gen, random_batch, random_obs, tiny_config, tiny_diffusion

# ---------------------------------------------------------------------- config


def test_config_json_round_trip_and_derived_values():
    config = tiny_config(sampler="ddpm", rot6d=False)
    data = json.loads(json.dumps(config.to_dict()))
    assert DiffusionPolicyConfig.from_dict(data) == config
    assert config.obs_dims == tuple(OBS_DIMS.items())
    assert config.inference_steps == 100  # DDPM runs every training step
    assert tiny_config().inference_steps == 16
    assert config.action_dim == 7 and tiny_config().action_dim == 10
    assert config.global_cond_dim == 2 * sum(OBS_DIMS.values())


@pytest.mark.parametrize(
    "overrides, match",
    [
        (dict(sampler="ddimm"), "did you mean 'ddim'"),
        (dict(beta_schedule="cosine"), "beta_schedule"),
        (dict(prediction_type="v"), "prediction_type"),
        (dict(num_inference_steps=101), "exceeds"),
        (dict(obs_dims={"object": 5}), "missing"),
        (dict(obs_horizon=0), "obs_horizon"),
    ],
)
def test_config_validation(overrides, match):
    with pytest.raises(ValueError, match=match):
        tiny_config(**overrides)


def test_from_dict_rejects_unknown_fields():
    data = tiny_config().to_dict()
    data["pred_horizont"] = 8
    with pytest.raises(ValueError, match="did you mean 'pred_horizon'"):
        DiffusionPolicyConfig.from_dict(data)


def test_sampler_overrides_are_validated():
    config = tiny_config()
    assert config.resolve_sampler("ddpm") == ("ddpm", 100)
    assert config.resolve_sampler("ddim", 4) == ("ddim", 4)
    with pytest.raises(ValueError, match="DDPM always runs all"):
        config.resolve_sampler("ddpm", 16)
    with pytest.raises(ValueError, match=r"\[1, 100\]"):
        config.resolve_sampler("ddim", 0)


# ---------------------------------------------------------------------- normaliser


def test_normaliser_must_cover_every_field_with_matching_widths():
    config = tiny_config()
    norm = fit_normalizer()
    with pytest.raises(KeyError, match="action"):
        DiffusionPolicy(config, MinMaxNormalizer({k: norm.bounds(k) for k in OBS_DIMS}))
    with pytest.raises(KeyError, match="object"):
        DiffusionPolicy(config, MinMaxNormalizer({k: norm.bounds(k) for k in ("robot0_eef_pos", "action")}))
    with pytest.raises(ValueError, match=r"'action' has 7 dims, the policy expects 10"):
        DiffusionPolicy(config, fit_normalizer(rot6d=False))
    with pytest.raises(ValueError, match=r"'object' has 4 dims"):
        DiffusionPolicy(config, fit_normalizer({"robot0_eef_pos": 3, "object": 4}))
    # Extra fields are fine and are not carried along.
    wide = fit_normalizer({**OBS_DIMS, "robot0_eef_quat": 4})
    assert set(DiffusionPolicy(config, wide).normalizer.keys) == {*OBS_DIMS, "action"}


# ---------------------------------------------------------------------- training


def test_loss_decreases_when_overfitting_a_fixed_batch():
    # Wider than the other tests' UNet: 16/32 channels memorise ε too slowly for 150 steps.
    policy = tiny_diffusion(unet=UNetConfig(down_dims=(64, 64), kernel_size=3, step_embed_dim=32)).train()
    fixed = random_batch(policy, batch=2)
    # Two windows, each repeated 8 times, so every step sees several noise levels per window.
    batch = {
        "obs": {k: v.repeat(8, 1, 1) for k, v in fixed["obs"].items()},
        "action": fixed["action"].repeat(8, 1, 1),
    }

    def held_out_loss() -> float:  # same noise and steps before and after
        with torch.no_grad():
            return sum(policy.compute_loss(batch, gen(s)).item() for s in range(4)) / 4

    initial = held_out_loss()
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    g = gen(100)
    for _ in range(150):
        loss = policy.compute_loss(batch, g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    final = held_out_loss()
    assert final < 0.5 * initial, (initial, final)


def test_loss_is_seeded_and_checks_the_action_width(policy):
    batch = random_batch(policy)
    assert policy.compute_loss(batch, gen(4)).item() == policy.compute_loss(batch, gen(4)).item()
    with pytest.raises(ValueError, match="rot6d"):
        policy.compute_loss({**batch, "action": batch["action"][..., :7]})


@pytest.mark.parametrize("kind", ["epsilon", "sample", "v_prediction"])
def test_the_loss_regresses_the_prediction_types_target(kind):
    """ε, the clean chunk or the velocity √ᾱ ε − √(1 − ᾱ) x0, on the same draws as the loss's own."""
    import torch.nn.functional as F

    from sahorizon.policies.chunk_module import randint, randn

    policy = tiny_diffusion(prediction_type=kind)
    batch = random_batch(policy)
    g = gen(4)
    cond = policy._encode_obs(batch["obs"])
    x0 = policy._normalized_actions(batch, cond.shape[0])
    noise = randn(x0.shape, g, x0.device, x0.dtype)
    steps = randint(100, x0.shape[0], g, x0.device)
    a = policy._train_scheduler.alphas_cumprod[steps].reshape(-1, 1, 1).float()
    target = {"epsilon": noise, "sample": x0, "v_prediction": a.sqrt() * noise - (1 - a).sqrt() * x0}[kind]
    with torch.no_grad():
        pred = policy.net(a.sqrt() * x0 + (1 - a).sqrt() * noise, steps, cond)
        assert policy.compute_loss(batch, gen(4)).item() == pytest.approx(F.mse_loss(pred, target).item(), rel=1e-5)


# ---------------------------------------------------------------------- sampling


@pytest.mark.parametrize("sampler", ["ddim", "ddpm"])
def test_sampling_is_deterministic_per_seed_and_differs_across_seeds(policy, sampler):
    obs = random_obs(policy.spec)
    a = policy.predict_chunk(obs, gen(0), sampler=sampler)
    assert torch.equal(policy.predict_chunk(obs, gen(0), sampler=sampler), a)
    assert not torch.allclose(policy.predict_chunk(obs, gen(1), sampler=sampler), a)


def test_sampler_override_runs_the_expected_number_of_steps(policy):
    calls = []
    handle = policy.net.register_forward_hook(lambda *_: calls.append(1))
    obs = random_obs(policy.spec, batch=1)
    try:
        ddim = policy.predict_chunk(obs, gen(0))
        assert len(calls) == 16
        calls.clear()
        ddpm = policy.predict_chunk(obs, gen(0), sampler="ddpm")
        assert len(calls) == 100
        calls.clear()
        policy.predict_chunk(obs, gen(0), num_inference_steps=4)
        assert len(calls) == 4
    finally:
        handle.remove()
    assert not torch.allclose(ddim, ddpm)


def test_train_and_eval_mode_sample_the_same(policy):
    obs = random_obs(policy.spec)
    in_eval = policy.eval().predict_chunk(obs, gen(2))
    assert torch.equal(policy.train().predict_chunk(obs, gen(2)), in_eval)
    assert policy.training  # predict_chunk left the mode alone


def test_no_autograd_graph_is_built(policy):
    assert not policy.predict_chunk(random_obs(policy.spec), gen(0)).requires_grad


def test_without_rot6d_the_network_learns_env_actions():
    policy = tiny_diffusion(rot6d=False)
    assert policy.net.action_dim == 7
    chunk = policy.predict_chunk(random_obs(policy.spec), gen(0))
    assert chunk.shape == (2, 8, 7) and torch.isfinite(chunk).all()


@pytest.mark.parametrize("sampler", ["ddim", "ddpm"])
def test_concurrent_sampling_matches_sequential(policy, sampler):
    obs = random_obs(policy.spec)
    seeds = [10, 11]
    sequential = [policy.predict_chunk(obs, gen(s), sampler=sampler) for s in seeds]
    results: dict[int, torch.Tensor] = {}
    errors: list[BaseException] = []
    barrier = threading.Barrier(len(seeds))

    def work(seed: int) -> None:
        try:
            barrier.wait()
            results[seed] = policy.predict_chunk(obs, gen(seed), sampler=sampler)
        except BaseException as e:  # surfaced below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(s,)) for s in seeds]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for seed, expected in zip(seeds, sequential):
        assert torch.equal(results[seed], expected)


# ---------------------------------------------------------------------- prefix inpainting (coherence)


@pytest.mark.parametrize("sampler", ["ddim", "ddpm"])
def test_a_prefix_tied_to_the_end_is_copied_into_the_chunk(policy, sampler):
    """``prefix_until=1``: the chunk's first P actions are the prefix (to float32 and rot6d round-trip);
    the rest is sampled; a shorter tie lets the last steps move the prefix."""
    obs = random_obs(policy.spec, batch=1)
    steps = 4 if sampler == "ddim" else None
    free = policy.predict_chunk(obs, generator=gen(0), sampler=sampler, num_inference_steps=steps).numpy()
    prefix = free[:, 2:5]  # (1, 3, 7): a plan the sampler could have made
    tied = policy.predict_chunk(obs, generator=gen(1), sampler=sampler, num_inference_steps=steps, prefix=prefix).numpy()
    assert tied.shape == free.shape
    np.testing.assert_allclose(tied[:, :3], prefix, atol=1e-5)
    assert np.abs(tied[:, 3:] - free[:, 3:]).max() > 1e-4
    loose = policy.predict_chunk(obs, generator=gen(1), sampler=sampler, num_inference_steps=steps, prefix=prefix,
                                 prefix_until=0.5).numpy()
    assert np.abs(loose[:, :3] - prefix).max() > 1e-5


def test_a_bad_prefix_is_refused_with_its_shape(policy):
    obs = random_obs(policy.spec, batch=1)
    with pytest.raises(ValueError, match=r"prefix must have shape \(1, P <= 8, 7\), got \(1, 9, 7\)"):
        policy.predict_chunk(obs, generator=gen(0), prefix=np.zeros((1, 9, 7)))
    with pytest.raises(ValueError, match="prefix must have shape"):
        policy.predict_chunk(obs, generator=gen(0), prefix=np.zeros((2, 3, 7)))


def test_canonical_quats_make_the_policy_blind_to_a_quaternions_sign():
    # object (5-D) holds a quaternion at 1..4; with quat_refs its sign no longer changes the chunk.
    refs = (("object", 1, (1.0, 0.0, 0.0, 0.0)),)
    config = tiny_config(quat_refs=refs)
    assert DiffusionPolicyConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    assert "quat_refs" not in tiny_config().to_dict()  # configs without it read as before
    torch.manual_seed(0)
    with_refs = DiffusionPolicy(config, fit_normalizer()).eval()
    plain = tiny_diffusion()
    obs = random_obs(config.spec)
    obs["object"][..., 1:5] = [0.9, 0.1, 0.0, 0.1]
    flipped = {k: v.copy() for k, v in obs.items()}
    flipped["object"][:, 1, 1:5] *= -1  # one frame of the history changes sign
    a, b = (with_refs.predict_chunk(o, generator=gen(3)) for o in (obs, flipped))
    assert torch.equal(a, b)
    assert not torch.equal(plain.predict_chunk(obs, generator=gen(3)), plain.predict_chunk(flipped, generator=gen(3)))


@pytest.mark.parametrize(
    "refs, match",
    [
        ((("gripper", 0, (1, 0, 0, 0)),), "not among the observation keys"),
        ((("object", 2, (1, 0, 0, 0)),), "does not fit in 'object'"),
        ((("object", 0, (0, 0, 0, 0)),), "unit 4-vector"),
    ],
)
def test_quat_refs_are_checked(refs, match):
    with pytest.raises(ValueError, match=match):
        tiny_config(quat_refs=refs)
