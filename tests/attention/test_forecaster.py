import numpy as np
import pytest
import torch

from sahorizon.attention.features import FeatureMap
from sahorizon.attention.forecaster import Forecaster, ForecasterConfig
from sahorizon.data.normalizer import MinMaxNormalizer

DIMS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}


def make(horizon=8, seed=0):
    rng = np.random.default_rng(seed)
    features = FeatureMap.fit({k: rng.normal(size=(30, d)) for k, d in DIMS.items()}, task="lift")
    norm = MinMaxNormalizer.fit({"obs": rng.normal(size=(30, features.dim)), "action": rng.normal(size=(30, 10))})
    torch.manual_seed(seed)
    cfg = ForecasterConfig(features.dim, horizon, d_model=16, n_layers=1, n_heads=2)
    return Forecaster(cfg, features, norm, torch.tensor([1.0, 2.0, 0.01])).eval(), rng


def test_predict_shapes_and_alignment():
    model, rng = make()
    x = rng.normal(size=(3, model.config.obs_dim))
    chunk = np.concatenate([rng.normal(size=(3, 8, 3)), rng.normal(0, 0.3, (3, 8, 3)), np.ones((3, 8, 1))], axis=-1)
    att = model.predict(x, chunk)
    assert att.shape == (3, 8) and np.all(att >= 0)
    # the output at token i depends on the whole chunk, but a batch row only on its own inputs
    np.testing.assert_allclose(model.predict(x[:1], chunk[:1]), att[:1], rtol=1e-5)
    with pytest.raises(ValueError, match=r"\(B, 8, 7\)"):
        model.predict(x, chunk[:, :4])


def test_traced_run_time_path_matches_the_eager_network_and_follows_its_weights():
    import copy
    import pickle

    from sahorizon.data.rotation import actions_to_rot6d

    model, rng = make()
    x = rng.normal(size=(4, model.config.obs_dim))
    chunk = np.concatenate([rng.normal(size=(4, 8, 3)), rng.normal(0, 0.3, (4, 8, 3)), np.ones((4, 8, 1))], axis=-1)

    def eager():
        with torch.no_grad():
            xn, an = model.inputs(x, actions_to_rot6d(chunk))
            return model.decode_targets(model(xn, an)).double().numpy()

    np.testing.assert_allclose(model.predict(x, chunk), eager(), rtol=1e-6)  # the trace is made on batch 1
    assert "_traced" in model.__dict__ and not any("_traced" in k for k in model.state_dict())
    with torch.no_grad():  # an in-place weight change (an EMA update, a load) reaches the trace
        model.head[1].bias.add_(0.5)
    np.testing.assert_allclose(model.predict(x, chunk), eager(), rtol=1e-6)
    twin = copy.deepcopy(model)  # the EMA copy, a pickle: no trace travels
    assert "_traced" not in twin.__dict__ and "_traced" not in pickle.loads(pickle.dumps(model)).__dict__
    np.testing.assert_allclose(twin.predict(x, chunk), eager(), rtol=1e-6)
    with pytest.raises(ValueError, match=r"features must have shape \(B, \d+\)"):
        model.predict(x[:, :3], chunk)


def test_target_encoding_roundtrip():
    model, _ = make()
    att = torch.tensor([0.0, 0.5, 3.0, 1e4])
    np.testing.assert_allclose(model.decode_targets(model.encode_targets(att)), att, rtol=1e-4, atol=1e-5)


def test_save_load_gives_identical_forecasts(tmp_path):
    model, rng = make()
    x = rng.normal(size=(2, model.config.obs_dim))
    chunk = np.concatenate([rng.normal(size=(2, 8, 6)), np.ones((2, 8, 1))], axis=-1)
    model.save(tmp_path / "f")
    loaded = Forecaster.load(tmp_path / "f")
    np.testing.assert_array_equal(loaded.predict(x, chunk), model.predict(x, chunk))
    assert loaded.features == model.features


def test_missing_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json"):
        Forecaster.load(tmp_path)
