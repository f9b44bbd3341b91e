from __future__ import annotations

import numpy as np
import pytest
import torch

from sahorizon.data.normalizer import MinMaxNormalizer


@pytest.fixture
def data():
    rng = np.random.default_rng(0)
    action = rng.uniform(-3, 5, size=(200, 10))
    obj = rng.normal(size=(200, 4))
    obj[:, 2] = 0.82  # a cube height that never changes
    obj[:, 3] = 0.5 + rng.normal(scale=1e-7, size=200)  # sensor noise only
    return {"action": action, "object": obj}


def test_fit_maps_data_into_unit_box(data):
    norm = MinMaxNormalizer.fit(data)
    for key, x in data.items():
        y = norm.normalize(key, x)
        assert isinstance(y, np.ndarray) and y.shape == x.shape
        assert y.min() >= -1 - 1e-12 and y.max() <= 1 + 1e-12
    y = norm.normalize("action", data["action"])
    np.testing.assert_allclose(y.min(axis=0), -1, atol=1e-12)
    np.testing.assert_allclose(y.max(axis=0), 1, atol=1e-12)


def test_round_trip_numpy_and_torch(data):
    norm = MinMaxNormalizer.fit(data)
    x = data["action"][:7]
    np.testing.assert_allclose(norm.unnormalize("action", norm.normalize("action", x)), x, atol=1e-12)
    t = torch.tensor(x, dtype=torch.float32).reshape(7, 1, 10)  # (B, T, D)
    y = norm.normalize("action", t)
    assert isinstance(y, torch.Tensor) and y.dtype == torch.float32 and y.shape == (7, 1, 10)
    torch.testing.assert_close(norm.unnormalize("action", y), t, atol=1e-5, rtol=0)
    np.testing.assert_allclose(y.reshape(7, 10).numpy(), norm.normalize("action", x), atol=1e-6)


def test_constant_dimension_not_blown_up(data):
    norm = MinMaxNormalizer.fit(data, min_range=0.02)
    lo, hi = norm.bounds("object")
    np.testing.assert_allclose((hi - lo)[2:].numpy(), 0.02)
    np.testing.assert_allclose(((hi + lo) / 2)[2].item(), 0.82)
    y = norm.normalize("object", data["object"])
    np.testing.assert_allclose(y[:, 2], 0.0, atol=1e-9)
    assert np.abs(y[:, 3]).max() < 1e-4  # noise stays noise-sized
    # a 1 cm move of the constant dim is 1 unit, not infinity
    moved = data["object"][:1].copy()
    moved[0, 2] += 0.01
    assert norm.normalize("object", moved)[0, 2] == pytest.approx(1.0)
    assert torch.all(torch.isfinite(norm.normalize("object", torch.zeros(3, 4))))


def test_per_key_min_range(data):
    norm = MinMaxNormalizer.fit(data, min_range={"object": np.array([1e-4, 1e-4, 1.0, 2.0])})
    lo, hi = norm.bounds("object")
    np.testing.assert_allclose((hi - lo)[2:].numpy(), [1.0, 2.0])


def test_state_dict_round_trip(data):
    norm = MinMaxNormalizer.fit(data)
    state = norm.state_dict()
    assert set(state) == {"action.min", "action.max", "object.min", "object.max"}
    assert all(isinstance(v, torch.Tensor) and v.is_contiguous() for v in state.values())
    assert state["action.min"].shape == (10,)
    again = MinMaxNormalizer.from_state_dict(state)
    for key, x in data.items():
        np.testing.assert_array_equal(again.normalize(key, x), norm.normalize(key, x))
    fresh = MinMaxNormalizer.fit({k: v + 100 for k, v in data.items()})
    fresh.load_state_dict(state)
    np.testing.assert_array_equal(fresh.normalize("action", data["action"]), norm.normalize("action", data["action"]))
    assert fresh.dims == {"action": 10, "object": 4}


def test_mismatch_fails_loudly(data):
    norm = MinMaxNormalizer.fit(data)
    state = norm.state_dict()
    with pytest.raises(KeyError, match="missing \\['object'\\]"):
        norm.load_state_dict({"action.min": state["action.min"], "action.max": state["action.max"]})
    wide = dict(state, **{"action.min": torch.zeros(7), "action.max": torch.ones(7)})
    with pytest.raises(ValueError, match=r"'action'.*\(10,\).*\(7,\)"):
        norm.load_state_dict(wide)
    with pytest.raises(ValueError, match=r"action.min and action.max.*\(7,\) and \(10,\)"):
        MinMaxNormalizer.from_state_dict(dict(state, **{"action.min": torch.zeros(7)}))
    with pytest.raises(KeyError, match="object.max"):
        MinMaxNormalizer.from_state_dict({k: v for k, v in state.items() if k != "object.max"})
    with pytest.raises(KeyError, match="action.mean"):
        MinMaxNormalizer.from_state_dict(dict(state, **{"action.mean": torch.zeros(10)}))
    with pytest.raises(ValueError, match=r"'action' expects shape \(\.\.\., 10\), got \(2, 7\)"):
        norm.normalize("action", torch.zeros(2, 7))
    with pytest.raises(KeyError, match="fields: action, object"):
        norm.normalize("robot0_eef_pos", np.zeros((2, 3)))


def test_fit_rejects_bad_data():
    with pytest.raises(ValueError, match="non-finite.*row 1, dim 0"):
        MinMaxNormalizer.fit({"action": np.array([[0.0], [np.nan]])})
    with pytest.raises(ValueError, match=r"\(N >= 1, D\)"):
        MinMaxNormalizer.fit({"action": np.zeros(5)})
