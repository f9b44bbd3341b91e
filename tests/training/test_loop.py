"""The one training loop on a real (tiny) score network: schedules, weight averages, resume and Ctrl-C."""

import json
import math
import os
import signal

import pytest
import torch

from sahorizon.attention.score import ScoreNet, ScoreNetConfig
from sahorizon.training.loop import (
    LoopConfig,
    ScoreEMA,
    TrainLoop,
    WarmupEMA,
    forecaster_legacy,
    warmup_cosine,
)
from sahorizon.training.state import load_train_state

torch.set_num_threads(1)
X = torch.rand(256, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1  # (N, D_o) observations
C = X[:, :1] ** 2  # (N, 1) conditions


def tiny(config: LoopConfig, state_dir=None, log=None, on_loss=None) -> TrainLoop:
    torch.manual_seed(0)
    net = ScoreNet(ScoreNetConfig(obs_dim=3, cond_dim=1, hidden=16, depth=1, sigma_min=0.02, sigma_max=10.0))

    def loss(step, generator):
        if on_loss is not None:
            on_loss(step)
        idx = torch.randint(0, len(X), (32,), generator=generator)
        sigma = net.sample_sigma(32, generator)
        noise = torch.randn(32, 3, generator=generator)
        return net.dsm_loss(X[idx], sigma, noise, C[idx])

    return TrainLoop(config, net, loss, torch.Generator().manual_seed(0), state_dir=state_dir, log=log)


def state_of(loop: TrainLoop) -> dict[str, torch.Tensor]:
    out = {f"model.{k}": v.clone() for k, v in loop.model.state_dict().items()}
    out |= {f"ema.{k}": v.clone() for k, v in loop.averaged.state_dict().items()}
    for idx, slot in loop.optimizer.state_dict()["state"].items():
        out |= {f"optim.{idx}.{k}": v.clone() for k, v in slot.items() if isinstance(v, torch.Tensor)}
    return out | {"generator": loop.generator.get_state()}


def assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key, value in a.items():
        assert torch.equal(value, b[key]), key


def test_schedules_match_their_formulas():
    cfg = LoopConfig(steps=100, lr=1e-3, warmup_steps=10)
    assert cfg.lr_at(0) == 1e-4 and cfg.lr_at(9) == 1e-3  # warm-up from lr/W, not from 0 (diffusers)
    assert abs(cfg.lr_at(55) - 5e-4) < 1e-12 and cfg.lr_at(100) < 1e-18 and cfg.lr_at(150) < 1e-18
    for s in (10, 37, 99):
        want = 1e-3 * 0.5 * (1 + math.cos(math.pi * (s - 10) / 90))
        assert abs(cfg.lr_at(s) - want) < 1e-18
    assert warmup_cosine(0, 0, 5) == 1.0  # no warm-up: the cosine from the first step
    legacy = LoopConfig(steps=100, lr=1e-3, warmup_steps=10, schedule="forecaster-legacy", ema="none")
    for s in (0, 4, 9, 50, 99):
        want = 1e-3 * min(1.0, (s + 1) / 10) * 0.5 * (1 + math.cos(math.pi * s / 100))
        assert abs(legacy.lr_at(s) - want) < 1e-18
    assert forecaster_legacy(0, 0, 10) == 1.0

    seen = []
    loop = tiny(LoopConfig(steps=12, lr=1e-3, warmup_steps=4), on_loss=lambda s: seen.append(
        (s, loop.optimizer.param_groups[0]["lr"])))
    loop.run()
    assert seen == [(s, loop.config.lr_at(s)) for s in range(12)]  # the update from s uses lr_at(s)


def test_dp_warmup_decay_is_diffusion_policys():
    net = torch.nn.Linear(2, 1)
    ema = WarmupEMA(net, decay=0.9999, power=0.75)
    for k in range(1, 6):
        ema.update(net, k)
        assert ema.ema.cur_decay_value == pytest.approx(min(0.9999, 1 - (1 + k) ** -0.75), abs=1e-15)
    assert ema.ema.get_decay(10**7) == 0.9999
    with torch.no_grad():
        net.weight.fill_(1.0)
    start = ema.module().weight.clone()
    ema.update(net, 6)  # d_6 = 1 - 7^-0.75
    d = 1 - 7**-0.75
    assert torch.allclose(ema.module().weight, d * start + (1 - d) * 1.0, atol=1e-6)
    assert not ema.module().weight.requires_grad


def test_score_decay_is_the_score_models():
    net = torch.nn.Linear(2, 1)
    ema = ScoreEMA(net, decay=0.999)
    assert [ema.decay_at(k) for k in (1, 2, 11)] == [0.1, 2 / 11, 0.55]  # (1+s)/(10+s), s = k-1
    assert ema.decay_at(10**6) == 0.999
    with torch.no_grad():
        net.weight.fill_(3.0)
    before = ema.module().weight.clone()
    ema.update(net, 1)
    assert torch.equal(ema.module().weight, before.mul(0.1).add(net.weight, alpha=0.9))


@pytest.mark.parametrize("ema", ["dp-warmup", "score", "none"])
def test_resume_after_ctrl_c_in_a_hook_equals_an_uninterrupted_run(tmp_path, ema):
    cfg = LoopConfig(steps=20, lr=2e-3, weight_decay=1e-4, warmup_steps=3, ema=ema, ema_decay=0.99,
                     save_every=6, log_every=4, eval_every=5)
    whole = tiny(cfg)
    whole.run()

    def evaluate(step, loss, averaged):
        if step == 10:
            raise KeyboardInterrupt
        return {"step": step, "eval": loss}

    first = tiny(cfg, state_dir=tmp_path / "state", log=tmp_path / "log.jsonl")
    with pytest.raises(KeyboardInterrupt):
        first.run(evaluate=evaluate)
    info = json.loads((tmp_path / "state" / "state.json").read_text())
    assert info["step"] == 10 and math.isfinite(info["loss"])  # saved at the interrupt, not at the last save (6)

    resumed = tiny(cfg, state_dir=tmp_path / "state", log=tmp_path / "log.jsonl")
    assert resumed.resume()["step"] == 10
    result = resumed.run(evaluate=evaluate, state_info=lambda: {"note": "mine"})
    assert result.steps == 20 and result.final_loss == whole.last_loss
    assert_same(state_of(resumed), state_of(whole))
    if ema == "none":
        assert resumed.averaged is resumed.model
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if "loss" in r] == [4, 8, 12, 16, 20]
    assert [r["step"] for r in rows if "eval" in r] == [5, 15, 20]  # 10 raised
    assert json.loads((tmp_path / "state" / "state.json").read_text())["note"] == "mine"


def test_a_saved_state_reloads_into_the_same_tensors(tmp_path):
    loop = tiny(LoopConfig(steps=7, lr=1e-3, save_every=3), state_dir=tmp_path / "s")
    loop.run()
    again = tiny(LoopConfig(steps=7, lr=1e-3, save_every=3), state_dir=tmp_path / "s")
    assert again.resume()["step"] == 7 and again.step == 7
    assert_same(state_of(again), state_of(loop))
    # training/state.py's layout: model.*, ema.* (the averaged weights), optimizer, generator
    fresh = tiny(LoopConfig(steps=1, lr=1e-3))
    net, avg = fresh.model, fresh.averaged
    info = load_train_state(tmp_path / "s", net, avg, fresh.optimizer, fresh.generator)
    assert info["step"] == 7
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), loop.model.state_dict().values()))
    assert all(torch.equal(a, b) for a, b in zip(avg.state_dict().values(), loop.averaged.state_dict().values()))


@pytest.mark.skipif(signal.getsignal(signal.SIGINT) is not signal.default_int_handler,
                    reason="needs Python's default SIGINT handler")
def test_ctrl_c_during_an_update_is_held_until_the_update_is_done(tmp_path):
    cfg = LoopConfig(steps=10, lr=1e-3, save_every=100)
    whole = tiny(cfg)
    whole.run()
    def ctrl_c_at_4(step):
        if step == 4:
            os.kill(os.getpid(), signal.SIGINT)

    first = tiny(cfg, state_dir=tmp_path / "s", on_loss=ctrl_c_at_4)
    with pytest.raises(KeyboardInterrupt):
        first.run()
    assert first.step == 5  # update 4 -> 5 finished, then the interrupt
    assert json.loads((tmp_path / "s" / "state.json").read_text())["step"] == 5
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    resumed = tiny(cfg, state_dir=tmp_path / "s")
    resumed.resume()
    resumed.run()
    assert_same(state_of(resumed), state_of(whole))


def test_an_interrupt_raised_inside_an_update_keeps_the_last_save(tmp_path):
    def boom(step):
        if step == 5:
            raise KeyboardInterrupt

    loop = tiny(LoopConfig(steps=10, lr=1e-3, save_every=3), state_dir=tmp_path / "s", on_loss=boom)
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    assert json.loads((tmp_path / "s" / "state.json").read_text())["step"] == 3


def test_config_is_checked():
    with pytest.raises(ValueError, match="did you mean 'warmup-cosine'"):
        LoopConfig(steps=1, lr=1e-3, schedule="warmup_cosine")
    with pytest.raises(ValueError, match="did you mean 'score'"):
        LoopConfig(steps=1, lr=1e-3, ema="scores")
    for bad in ({"steps": 0}, {"lr": 0.0}, {"warmup_steps": -1}, {"ema_decay": 1.0}, {"betas": (0.9, 1.0)},
                {"save_every": 0}, {"log_every": -1}):
        with pytest.raises(ValueError):
            LoopConfig(**({"steps": 1, "lr": 1e-3} | bad))
    with pytest.raises(ValueError, match="no state_dir"):
        tiny(LoopConfig(steps=1, lr=1e-3)).resume()
