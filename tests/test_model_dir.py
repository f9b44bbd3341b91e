"""The model folder every trained network is saved as (policies, score models, forecasters)."""

from __future__ import annotations

import json

import pytest
import torch

from sahorizon.model_dir import CheckpointError, load_model_dir, save_model_dir


def _save(tmp_path, **meta):
    weights = {"layer.weight": torch.arange(6.0).reshape(2, 3)}
    norm = {"obs.min": torch.zeros(3), "obs.max": torch.ones(3)}
    return save_model_dir(tmp_path / "m", weights, norm, meta or {"config": {"width": 3}}), weights, norm


def test_round_trip_and_layout(tmp_path):
    directory, weights, norm = _save(tmp_path)
    assert sorted(p.name for p in directory.iterdir()) == ["config.json", "model.safetensors"]  # no temporaries left
    meta, w, n = load_model_dir(directory, "thing", required=("config",))
    assert meta == {"config": {"width": 3}, "format_version": 1}
    assert w.keys() == weights.keys() and torch.equal(w["layer.weight"], weights["layer.weight"])
    assert n.keys() == norm.keys() and torch.equal(n["obs.max"], norm["obs.max"])


def test_reserved_prefix_is_refused(tmp_path):
    with pytest.raises(ValueError, match="reserved prefix"):
        save_model_dir(tmp_path / "m", {"normalizer.x": torch.zeros(1)}, {"a.min": torch.zeros(1)}, {})


def test_missing_key_and_other_version_are_named(tmp_path):
    directory, _, _ = _save(tmp_path)
    with pytest.raises(CheckpointError, match="lacks features"):
        load_model_dir(directory, "forecaster", required=("config", "features"))
    meta = json.loads((directory / "config.json").read_text())
    (directory / "config.json").write_text(json.dumps({**meta, "format_version": 7}))
    with pytest.raises(CheckpointError, match="format_version 7"):
        load_model_dir(directory, "forecaster")


def test_missing_file_names_the_kind_and_the_hint(tmp_path):
    directory, _, _ = _save(tmp_path)
    (directory / "model.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match=r"forecaster .* lacks model.safetensors .*train it"):
        load_model_dir(directory, "forecaster", hint=" (train it first)")


def test_unreadable_weights_and_no_statistics(tmp_path):
    directory, _, _ = _save(tmp_path)
    (directory / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        load_model_dir(directory, "thing")
    save_model_dir(directory, {"w": torch.zeros(1)}, {}, {})
    with pytest.raises(CheckpointError, match="no normaliser statistics"):
        load_model_dir(directory, "thing")
