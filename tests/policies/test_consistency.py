"""The consistency student: its jump against diffusers' DDIM step, its warm start, its loss and sampling."""

from __future__ import annotations

import runpy
import sys
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from diffusers import DDIMScheduler

from sahorizon.policies import ConsistencyPolicy, ConsistencyPolicyConfig, UNetConfig, load_policy, save_policy
from sahorizon.policies.consistency import CLEAN, SIGMA_DATA

from .conftest import gen, random_batch, random_obs, tempered_student, tiny_config, tiny_consistency, tiny_diffusion


def _perturbed(policy: ConsistencyPolicy, seed: int = 0) -> ConsistencyPolicy:
    """Weights off the warm start, the zero columns of the target level's embedding included."""
    g = gen(seed)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    return policy


def _boundary_and_output(policy: ConsistencyPolicy, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
    """Checks the boundary conditions whatever the output read (a jump to its own level is the
    identity; from clean it is ``x``, and so is its clean estimate) and returns the network's output
    for the jumps ``t -> clean``."""
    clean = torch.full_like(t, CLEAN)
    with torch.no_grad():
        same, _ = policy.jump(x, t, t, cond)
        from_clean, x0 = policy.jump(x, clean, clean, cond)
        out = policy.net(x, t, clean, cond)
    torch.testing.assert_close(same, x, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(from_clean, x)
    torch.testing.assert_close(x0, x)
    return out


def test_config_round_trip_chain_and_sampler_checks():
    config = ConsistencyPolicyConfig(tiny_config(), num_inference_steps=3)
    assert ConsistencyPolicyConfig.from_dict(config.to_dict()) == config
    assert config.ddim16_spacing == 6 and config.top == 90 and config.chain(1) == [90] and config.chain(3) == [90, 60, 30]  # DDIM-16's first: 90
    assert ConsistencyPolicyConfig(tiny_config(), top_level=99).chain(3) == [99, 66, 33]
    assert config.resolve_sampler() == ("cp", 3) and config.resolve_sampler("cp", 1) == ("cp", 1)
    with pytest.raises(ValueError, match="'cp', not 'ddim'"):
        config.resolve_sampler("ddim")
    with pytest.raises(ValueError, match=r"in \[1, 90\], got 0"):
        config.resolve_sampler(None, 0)
    with pytest.raises(ValueError, match=r"top_level must be an int in \[0, 99\], got 100"):
        ConsistencyPolicyConfig(tiny_config(), top_level=100)
    with pytest.raises(ValueError, match="prediction_type must be 'epsilon' or 'v_prediction'"):
        ConsistencyPolicyConfig(tiny_config(prediction_type="sample"))
    v_teacher = tiny_config(prediction_type="v_prediction")
    with pytest.raises(ValueError, match="reads the teacher's weights as its epsilon, but the teacher predicts "
                                         "'v_prediction' \\(use output v\\)"):
        ConsistencyPolicyConfig(v_teacher)
    with pytest.raises(ValueError, match="output 'v' reads the teacher's weights as its v_prediction, but the teacher "
                                         "predicts 'epsilon'"):
        ConsistencyPolicyConfig(tiny_config(), output="v")
    v = ConsistencyPolicyConfig(v_teacher, output="v")
    assert ConsistencyPolicyConfig.from_dict(v.to_dict()) == v
    assert ConsistencyPolicyConfig(v_teacher, output="edm").output == "edm"  # edm's read starts afresh anyway
    with pytest.raises(TypeError, match="distilled from a diffusion policy"):
        ConsistencyPolicy.from_teacher(tiny_consistency())
    edm = ConsistencyPolicyConfig(tiny_config(), output="edm")
    assert ConsistencyPolicyConfig.from_dict(edm.to_dict()) == edm
    old = {k: v for k, v in config.to_dict().items() if k != "output"}  # a checkpoint from before the option
    assert ConsistencyPolicyConfig.from_dict(old).output == "epsilon"
    with pytest.raises(ValueError, match="output must be one of epsilon, edm, hybrid, v"):
        ConsistencyPolicyConfig(tiny_config(), output="sample")
    hybrid = ConsistencyPolicyConfig(tiny_config(), output="hybrid", hybrid_sigma=1.5)
    assert ConsistencyPolicyConfig.from_dict(hybrid.to_dict()) == hybrid and "hybrid_sigma" not in edm.to_dict()
    with pytest.raises(ValueError, match="hybrid_sigma must be a number > 0, got 0"):
        ConsistencyPolicyConfig(tiny_config(), output="hybrid", hybrid_sigma=0)


def test_the_jump_is_diffusers_ddim_step_with_the_students_epsilon():
    """G(x, t, s) = DDIM (η = 0, unclipped) from t to s with ε_θ(x, t, s): against diffusers' step."""
    policy = _perturbed(tiny_consistency())
    x = torch.randn(2, 8, policy.config.action_dim, generator=gen(1))
    cond = torch.randn(2, policy.config.teacher.global_cond_dim, generator=gen(2))
    scheduler = DDIMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=False,
                              set_alpha_to_one=True, steps_offset=0)
    scheduler.set_timesteps(100)  # one level per step: from t to t - 1
    t = torch.tensor([57, 57])
    with torch.no_grad():
        jumped, _ = policy.jump(x, t, t - 1, cond)
        eps = policy.net(x, t, t - 1, cond)
    torch.testing.assert_close(jumped, scheduler.step(eps, 57, x).prev_sample, rtol=1e-5, atol=1e-5)


def test_a_jump_to_its_own_level_is_the_identity_and_to_clean_is_the_estimate():
    policy = _perturbed(tiny_consistency())
    x = torch.randn(3, 8, policy.config.action_dim, generator=gen(3))
    cond = torch.randn(3, policy.config.teacher.global_cond_dim, generator=gen(4))
    t = torch.tensor([99, 40, 0])
    with torch.no_grad():
        same, _ = policy.jump(x, t, t, cond)
        to_clean, x0 = policy.jump(x, t, torch.full_like(t, CLEAN), cond)
        from_clean, _ = policy.jump(x, torch.full_like(t, CLEAN), torch.full_like(t, CLEAN), cond)
    torch.testing.assert_close(same, x, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(to_clean, x0)
    torch.testing.assert_close(from_clean, x, rtol=1e-6, atol=1e-6)


def test_edm_output_keeps_the_boundary_and_does_not_amplify_the_networks_error_at_the_top():
    """With ``output="edm"`` a jump to its own level is still the identity, from clean it is x, and at
    the top level a change δ of the network's output moves the clean estimate by c_out δ ≈ σ_d δ,
    where the ε output moves it by √(1 − ᾱ) / √ᾱ · δ (7 at level 90)."""
    eps_student = _perturbed(tiny_consistency())
    edm = ConsistencyPolicy(ConsistencyPolicyConfig(eps_student.config.teacher, output="edm"), eps_student.normalizer)
    edm.load_state_dict(eps_student.state_dict())
    x = torch.randn(3, 8, edm.config.action_dim, generator=gen(3))
    cond = torch.randn(3, edm.config.teacher.global_cond_dim, generator=gen(4))
    t = torch.tensor([90, 40, 0])
    out = _boundary_and_output(edm, x, t, cond)
    top = torch.tensor([90])
    delta = 1e-2 * torch.randn(1, 8, edm.config.action_dim, generator=gen(5))
    gains = []
    for policy in (edm, eps_student):
        _, base = policy._read(x[:1], out[:1], top)
        _, moved = policy._read(x[:1], out[:1] + delta, top)
        gains.append(float((moved - base).norm() / delta.norm()))
    a = float(edm._alpha_bar[91])
    assert gains[0] == pytest.approx(SIGMA_DATA * ((1 - a) / a) ** 0.5 / ((1 - a) / a + SIGMA_DATA ** 2) ** 0.5, rel=1e-4)
    assert gains[0] < 0.51 and gains[1] == pytest.approx(((1 - a) / a) ** 0.5, rel=1e-4) and gains[1] > 7
    # the DSM term's target is the output whose clean estimate is the demonstration
    x0_true = torch.rand(3, 8, edm.config.action_dim, generator=gen(6)) * 2 - 1
    noise = torch.randn(3, 8, edm.config.action_dim, generator=gen(7))
    x_t = edm._noised(x0_true, t, noise)
    for policy in (edm, eps_student):
        eps, got = policy._read(x_t, policy._output_target(x_t, x0_true, noise, t), t)
        torch.testing.assert_close(got, x0_true, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(eps, noise, rtol=1e-3, atol=1e-3)


def test_hybrid_output_reads_edm_above_its_sigma_and_epsilon_below():
    """Level 90 (σ 7) is read as edm, 60 (σ 1.4) and 30 as ε: the same outputs give edm's clean
    estimate at 90 and the ε student's at 60 and 30, and the DSM target follows the read."""
    eps_student = _perturbed(tiny_consistency())
    reads = {}
    for output in ("epsilon", "edm", "hybrid"):
        policy = ConsistencyPolicy(ConsistencyPolicyConfig(eps_student.config.teacher, output=output),
                                   eps_student.normalizer)
        policy.load_state_dict(eps_student.state_dict())
        reads[output] = policy
    x = torch.randn(3, 8, eps_student.config.action_dim, generator=gen(3))
    out = torch.randn(3, 8, eps_student.config.action_dim, generator=gen(4))
    t = torch.tensor([90, 60, 30])
    read = {name: p._read(x, out, t) for name, p in reads.items()}
    for i, want in enumerate(("edm", "epsilon", "epsilon")):
        for got, expected in zip(read["hybrid"], read[want]):
            torch.testing.assert_close(got[i], expected[i])
    assert not torch.allclose(read["edm"][1][1], read["epsilon"][1][1])  # the reads differ at 60
    x0 = torch.rand(3, 8, eps_student.config.action_dim, generator=gen(6)) * 2 - 1
    noise = torch.randn(3, 8, eps_student.config.action_dim, generator=gen(7))
    x_t = reads["hybrid"]._noised(x0, t, noise)
    _, back = reads["hybrid"]._read(x_t, reads["hybrid"]._output_target(x_t, x0, noise, t), t)
    torch.testing.assert_close(back, x0, rtol=1e-4, atol=1e-4)
    cond = torch.randn(3, eps_student.config.teacher.global_cond_dim, generator=gen(5))
    with torch.no_grad():
        same, _ = reads["hybrid"].jump(x, t, t, cond)
    torch.testing.assert_close(same, x, rtol=1e-5, atol=1e-5)  # the boundary holds either way


def test_the_warm_start_is_the_teachers_single_jump():
    teacher = tiny_diffusion()
    student = ConsistencyPolicy.from_teacher(teacher)
    x = torch.randn(2, 8, student.config.action_dim, generator=gen(5))
    cond = torch.randn(2, teacher.config.global_cond_dim, generator=gen(6))
    t = torch.tensor([80, 20])
    for s in (torch.tensor([CLEAN, CLEAN]), torch.tensor([30, 5])):
        with torch.no_grad():
            torch.testing.assert_close(student.net(x, t, s, cond), teacher.net(x, t, cond))


def test_level_probe_compares_one_jump_with_the_teachers_whole_ode_from_the_same_input():
    teacher = tiny_diffusion(clip_sample=False)
    warm = ConsistencyPolicy.from_teacher(teacher)  # its jump is the teacher's single DDIM step to clean
    batch = random_batch(teacher, batch=3)
    jumped, solved = warm.level_probe(batch, teacher, 5, gen(3))  # below DDIM-16's spacing: one step either way
    assert jumped.shape == solved.shape == (3, 8, 7)
    torch.testing.assert_close(jumped, solved)
    jumped, solved = warm.level_probe(batch, teacher, 90, gen(3))  # one jump against 16 steps from pure noise
    assert not torch.allclose(jumped, solved)
    again = warm.level_probe(batch, teacher, 90, gen(3))
    torch.testing.assert_close(again[1], solved)  # seeded
    with pytest.raises(ValueError, match=r"level must lie in \[0, 90\], got 91"):
        warm.level_probe(batch, teacher, 91)


def test_the_loss_is_seeded_reaches_only_the_student_and_falls_on_a_fixed_batch():
    # as the diffusion loss test: a wider UNet and two windows repeated 8 times
    teacher = tiny_diffusion(unet=UNetConfig(down_dims=(64, 64), kernel_size=3, step_embed_dim=32))
    student = _perturbed(ConsistencyPolicy.from_teacher(teacher)).train()
    fixed = random_batch(teacher, batch=2)
    batch = {"obs": {k: v.repeat(8, 1, 1) for k, v in fixed["obs"].items()}, "action": fixed["action"].repeat(8, 1, 1)}
    first, terms = student.distillation_loss(batch, teacher, gen(7))
    assert set(terms) == {"ctm", "dsm"} and all(np.isfinite(v) for v in terms.values())
    assert student.distillation_loss(batch, teacher, gen(7))[0].item() == first.item()
    first.backward()
    assert all(p.grad is None for p in teacher.parameters())
    assert all(p.grad is not None for p in student.parameters())

    def held_out() -> float:
        with torch.no_grad():
            return sum(student.distillation_loss(batch, teacher, gen(s), ode_steps=2)[0].item() for s in range(4)) / 4

    initial = held_out()
    cm = student.distillation_loss(batch, teacher, gen(7), target="cm")[1]
    assert cm["dsm"] == terms["dsm"] and cm["ctm"] != terms["ctm"]
    with pytest.raises(ValueError, match="target must be one of ctm, cm"):
        student.distillation_loss(batch, teacher, gen(7), target="ddim")
    edm = ConsistencyPolicy(ConsistencyPolicyConfig(teacher.config, output="edm"), teacher.normalizer)
    edm.load_state_dict(student.state_dict())
    edm_terms = edm.train().distillation_loss(batch, teacher, gen(7))[1]
    assert all(np.isfinite(v) for v in edm_terms.values()) and edm_terms != terms
    same = student.distillation_loss(batch, teacher, gen(7), dsm_level="same")[1]
    assert same["ctm"] == terms["ctm"] and same["dsm"] != terms["dsm"]
    with pytest.raises(ValueError, match="need skip >= 1"):
        student.distillation_loss(batch, teacher, gen(7), skip=0)
    opt = torch.optim.Adam(student.parameters(), lr=1e-3)
    g = gen(100)
    for _ in range(80):
        loss, _ = student.distillation_loss(batch, teacher, g, ode_steps=2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    final = held_out()
    assert final < 0.7 * initial, (initial, final)


def test_chain_steps_start_the_jumps_only_from_the_samplers_levels():
    teacher = tiny_diffusion()
    student = ConsistencyPolicy.from_teacher(teacher).train()
    batch = random_batch(teacher, batch=16)
    seen = []
    hook = student.net.register_forward_pre_hook(lambda _, args: seen.append((args[0], args[1])))
    for chain_steps in (0, 3, 1):
        seen.clear()
        student.distillation_loss(batch, teacher, gen(3), target="cm", chain_steps=chain_steps)
        x, levels = seen[0]  # the student's first pass: the 16 jumps t -> s, then the DSM half
        starts = set(levels[:16].tolist())
        if chain_steps:
            assert starts <= set(student.config.chain(chain_steps)) and student.config.top in starts
        else:
            assert len(starts) > 3
    hook.remove()
    with pytest.raises(ValueError, match="chain_steps must lie in"):
        student.distillation_loss(batch, teacher, gen(3), chain_steps=student.config.top + 1)


@pytest.mark.parametrize("steps", [1, 3])
def test_sampling_is_seeded_runs_its_jumps_and_traces_each(steps):
    policy = tiny_consistency(num_inference_steps=steps)
    obs = random_obs(policy.spec)
    calls = []
    handle = policy.net.register_forward_hook(lambda *_: calls.append(1))
    try:
        traced = policy.predict_chunk(obs, gen(0), trace=True)
    finally:
        handle.remove()
    assert len(calls) == steps
    assert traced.trace.denoised.shape == (steps, 2, 8, 7) and traced.trace.info["timesteps"] == policy.config.chain(steps)
    assert torch.equal(traced.actions, policy.predict_chunk(obs, gen(0)))
    assert not torch.allclose(policy.predict_chunk(obs, gen(1)), traced.actions)
    other = 4 - steps  # the other count, from the same checkpoint
    assert not torch.allclose(policy.predict_chunk(obs, gen(0), num_inference_steps=other), traced.actions)


def test_noise_scale_tempers_the_draws_and_zero_makes_sampling_deterministic():
    config = ConsistencyPolicyConfig(tiny_config(), num_inference_steps=3, noise_scale=0.5)
    assert ConsistencyPolicyConfig.from_dict(config.to_dict()) == config
    assert "noise_scale" not in ConsistencyPolicyConfig(tiny_config()).to_dict()  # CP's draws: configs as before
    with pytest.raises(ValueError, match=r"noise_scale must be a number in \[0, 1\], got 1.5"):
        ConsistencyPolicyConfig(tiny_config(), noise_scale=1.5)
    policy = _perturbed(tiny_consistency())
    obs = random_obs(policy.spec)
    chunks = {}
    for scale in (1.0, 0.5, 0.0):
        tempered = tempered_student(policy, scale)
        chunks[scale] = [tempered.predict_chunk(obs, gen(s), num_inference_steps=n) for s in (0, 1) for n in (1, 3)]
    assert all(torch.equal(a, b) for a, b in zip(chunks[1.0], [policy.predict_chunk(obs, gen(s), num_inference_steps=n)
                                                                  for s in (0, 1) for n in (1, 3)]))
    assert not torch.allclose(chunks[0.5][0], chunks[1.0][0]) and not torch.allclose(chunks[0.5][0], chunks[0.5][2])
    cp1_seed0, cp3_seed0, cp1_seed1, cp3_seed1 = chunks[0.0]
    assert torch.equal(cp1_seed0, cp1_seed1) and torch.equal(cp3_seed0, cp3_seed1)  # no noise left to seed


def test_tempered_copy_keeps_the_weights_sets_the_scale_and_refuses_other_checkpoints(tmp_path, monkeypatch, capsys):
    script = str(Path(__file__).resolve().parents[2] / "benchmarks" / "tempered_copy.py")

    def run(*argv: str) -> None:
        monkeypatch.setattr(sys, "argv", ["tempered_copy.py", *argv])
        runpy.run_path(script, run_name="__main__")

    policy = _perturbed(tiny_consistency())
    source = save_policy(policy, tmp_path / "student")
    run(str(source), str(tmp_path / "tempered"), "--noise-scale", "0")
    copy = load_policy(tmp_path / "tempered")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["student", "tempered"]  # no partial copy left beside it
    assert copy.config == replace(policy.config, noise_scale=0.0) and "noise_scale 0.0" in capsys.readouterr().out
    assert all(torch.equal(a, b) for a, b in zip(copy.state_dict().values(), policy.state_dict().values()))
    obs = random_obs(policy.spec)
    assert torch.equal(copy.predict_chunk(obs, gen(0)), copy.predict_chunk(obs, gen(1)))
    with pytest.raises(SystemExit, match="exists; choose a new folder"):
        run(str(source), str(tmp_path / "tempered"), "--noise-scale", "0.5")
    with pytest.raises(SystemExit, match=r"--noise-scale 2.0: .*noise_scale must be a number in \[0, 1\]"):
        run(str(source), str(tmp_path / "other"), "--noise-scale", "2")
    teacher = save_policy(tiny_diffusion(), tmp_path / "teacher")
    with pytest.raises(SystemExit, match="is a DiffusionPolicy, not a consistency student"):
        run(str(teacher), str(tmp_path / "other"), "--noise-scale", "0")
    assert not (tmp_path / "other").exists()


def test_concurrent_sampling_matches_sequential():
    policy = tiny_consistency(num_inference_steps=3)
    obs = random_obs(policy.spec)
    seeds = [10, 11]
    sequential = [policy.predict_chunk(obs, gen(s)) for s in seeds]
    results: dict[int, torch.Tensor] = {}
    barrier = threading.Barrier(len(seeds))

    def work(seed: int) -> None:
        barrier.wait()
        results[seed] = policy.predict_chunk(obs, gen(seed))

    threads = [threading.Thread(target=work, args=(s,)) for s in seeds]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for seed, expected in zip(seeds, sequential):
        assert torch.equal(results[seed], expected)


def test_a_prefix_tied_to_the_end_is_copied_into_the_chunk():
    policy = tiny_consistency(num_inference_steps=3)
    obs = random_obs(policy.spec, batch=1)
    free = policy.predict_chunk(obs, gen(0)).numpy()
    prefix = free[:, 2:5]
    tied = policy.predict_chunk(obs, gen(1), prefix=prefix).numpy()
    np.testing.assert_allclose(tied[:, :3], prefix, atol=1e-5)
    assert np.abs(tied[:, 3:] - free[:, 3:]).max() > 1e-4
    loose = policy.predict_chunk(obs, gen(1), prefix=prefix, prefix_until=0.34).numpy()  # tied for 1 of 3 jumps
    assert np.abs(loose[:, :3] - prefix).max() > 1e-5


def test_v_output_is_the_v_teachers_own_jump_keeps_the_boundary_and_does_not_amplify_at_the_top():
    """A v teacher's student (``output="v"``): its warm start is the teacher's DDIM step at any level
    (against diffusers' v_prediction step), a jump to its own level is the identity, from clean it
    is x, a change δ of the output moves the clean estimate by √(1 − ᾱ) δ (≤ δ), and the DSM target
    is the velocity."""
    teacher = tiny_diffusion(prediction_type="v_prediction", clip_sample=False)
    student = ConsistencyPolicy.from_teacher(teacher, output="v")
    x = torch.randn(2, 8, student.config.action_dim, generator=gen(1))
    cond = torch.randn(2, teacher.config.global_cond_dim, generator=gen(2))
    scheduler = DDIMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=False,
                              set_alpha_to_one=True, steps_offset=0, prediction_type="v_prediction")
    scheduler.set_timesteps(100)
    for level in (90, 57, 3):
        t = torch.tensor([level, level])
        with torch.no_grad():
            jumped, _ = student.jump(x, t, t - 1, cond)
            want = scheduler.step(teacher.net(x, t, cond), level, x).prev_sample
        torch.testing.assert_close(jumped, want, rtol=1e-5, atol=1e-5)
        solved = student.teacher_solve(teacher, x, t, cond, 1, 1)  # the teacher's ODE reads its v too
        torch.testing.assert_close(solved, want, rtol=1e-5, atol=1e-5)
    _perturbed(student)
    t = torch.tensor([90, 0])
    out = _boundary_and_output(student, x, t, cond)
    delta = 1e-2 * torch.randn(1, 8, student.config.action_dim, generator=gen(5))
    _, base = student._read(x[:1], out[:1], t[:1])
    _, moved = student._read(x[:1], out[:1] + delta, t[:1])
    a = float(student._alpha_bar[91])
    assert float((moved - base).norm() / delta.norm()) == pytest.approx((1 - a) ** 0.5, rel=1e-4)
    x0_true = torch.rand(2, 8, student.config.action_dim, generator=gen(6)) * 2 - 1
    noise = torch.randn(2, 8, student.config.action_dim, generator=gen(7))
    x_t = student._noised(x0_true, t, noise)
    target = student._output_target(x_t, x0_true, noise, t)
    torch.testing.assert_close(target, teacher._train_scheduler.get_velocity(x0_true, noise, t))
    eps, got = student._read(x_t, target, t)
    torch.testing.assert_close(got, x0_true, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(eps, noise, rtol=1e-4, atol=1e-4)
