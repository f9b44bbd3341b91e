from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import load_file, save_file

from sahorizon.policies import CheckpointError, get_policy_class, load_policy, save_policy

from .conftest import gen, random_obs, tiny_diffusion


@pytest.fixture
def ckpt(policy, tmp_path):
    return save_policy(policy, tmp_path / "ckpt")


def _edit_config(ckpt, edit):
    meta = json.loads((ckpt / "config.json").read_text())
    edit(meta)
    (ckpt / "config.json").write_text(json.dumps(meta))


def test_layout(ckpt, policy):
    meta = json.loads((ckpt / "config.json").read_text())
    assert meta["policy"] == "diffusion" and meta["format_version"] == 1
    assert meta["config"] == policy.config.to_dict()
    tensors = load_file(ckpt / "model.safetensors")
    assert {"normalizer.action.min", "normalizer.action.max", "normalizer.object.min"} <= set(tensors)
    assert {k for k in tensors if not k.startswith("normalizer.")} == set(policy.state_dict())
    assert sorted(p.name for p in ckpt.iterdir()) == ["config.json", "model.safetensors"]


@pytest.mark.parametrize("sampler", ["ddim", "ddpm"])
def test_round_trip_gives_bit_identical_chunks(policy, ckpt, sampler):
    loaded = load_policy(ckpt)
    assert not loaded.training
    assert loaded.config == policy.config
    for key in policy.normalizer.keys:
        for a, b in zip(policy.normalizer.bounds(key), loaded.normalizer.bounds(key)):
            assert torch.equal(a, b)
    obs = random_obs(policy.spec, batch=3)
    assert torch.equal(
        loaded.predict_chunk(obs, gen(7), sampler=sampler), policy.predict_chunk(obs, gen(7), sampler=sampler)
    )


@pytest.mark.parametrize("name", ["config.json", "model.safetensors"])
def test_missing_file_is_named(ckpt, name):
    (ckpt / name).unlink()
    with pytest.raises(FileNotFoundError, match=name):
        load_policy(ckpt)


def test_missing_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_policy(tmp_path / "nope")


def test_unknown_policy_suggests_a_name(ckpt):
    _edit_config(ckpt, lambda m: m.update(policy="difusion"))
    with pytest.raises(CheckpointError, match="did you mean 'diffusion'"):
        load_policy(ckpt)
    with pytest.raises(ValueError, match="did you mean 'diffusion'"):
        get_policy_class("difusion")


def test_weight_shape_mismatch_names_the_weight(ckpt):
    _edit_config(ckpt, lambda m: m["config"]["unet"].update(down_dims=[16, 48]))
    with pytest.raises(CheckpointError, match=r"weight 'net\.[\w.]+' has shape"):
        load_policy(ckpt)


def test_missing_and_unexpected_weights_are_named(ckpt):
    path = ckpt / "model.safetensors"
    tensors = load_file(path)
    key = "net.head.1.weight"
    dropped = {k: v for k, v in tensors.items() if k != key}
    save_file(dropped, path)
    with pytest.raises(CheckpointError, match=r"weight 'net\.head\.1\.weight' is missing"):
        load_policy(ckpt)
    save_file({**tensors, "net.extra": torch.zeros(2)}, path)
    with pytest.raises(CheckpointError, match=r"unexpected weight 'net\.extra'"):
        load_policy(ckpt)


def test_normaliser_that_does_not_fit_the_config(ckpt):
    _edit_config(ckpt, lambda m: m["config"].update(rot6d=False))  # expects 7-D action statistics
    with pytest.raises(CheckpointError, match="'action' has 10 dims, the policy expects 7"):
        load_policy(ckpt)


def test_bad_format_version_and_bad_config(ckpt):
    _edit_config(ckpt, lambda m: m.update(format_version=2))
    with pytest.raises(CheckpointError, match="format_version"):
        load_policy(ckpt)
    _edit_config(ckpt, lambda m: m.update(format_version=1, config={**m["config"], "sampler": "euler"}))
    with pytest.raises(CheckpointError, match="sampler"):
        load_policy(ckpt)
    (ckpt / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_policy(ckpt)


def test_unregistered_class_cannot_be_saved(tmp_path):
    class Unregistered(type(tiny_diffusion())):
        pass

    base = tiny_diffusion()
    policy = Unregistered(base.config, base.normalizer)
    with pytest.raises(TypeError, match="not registered"):
        save_policy(policy, tmp_path / "x")
    assert not (tmp_path / "x").exists()
