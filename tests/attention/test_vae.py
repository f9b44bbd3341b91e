"""The frame VAE: shapes, its loss, a short training run on real rendered frames, save/load, refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sahorizon.attention.vae import FrameVAE, FrameVAEConfig
from sahorizon.tasks import PROPRIO_KEYS
from tests.conftest import IMAGE_KEYS, IMAGE_SIZE


@pytest.mark.parametrize("size", [84, 48, 37])
def test_decoder_restores_the_frame_size(size: int) -> None:
    torch.manual_seed(0)
    model = FrameVAE(FrameVAEConfig(cameras=("agentview",), image_size=size, latent_dim=4, channels=(8, 8, 8, 8)))
    frames = {"agentview_image": np.random.default_rng(0).integers(0, 256, (3, size, size, 3), dtype=np.uint8)}
    assert model.latent(frames).shape == (3, 4)
    assert model.reconstruct(frames)["agentview_image"].shape == (3, size, size, 3)
    total, parts = model.loss(frames, torch.Generator().manual_seed(0))
    assert total.ndim == 0 and parts["recon"] > 0 and parts["kl"] >= 0


def test_wrong_frames_are_named() -> None:
    model = FrameVAE(FrameVAEConfig(image_size=48, latent_dim=2, channels=(4, 4, 4, 4)))
    good = np.zeros((2, 48, 48, 3), dtype=np.uint8)
    with pytest.raises(KeyError, match="frames lack 'robot0_eye_in_hand_image'"):
        model.latent({"agentview_image": good})
    with pytest.raises(ValueError, match=r"'agentview_image' must hold \(N, 48, 48, 3\) frames, got shape \(2, 40, 48, 3\)"):
        model.latent({"agentview_image": good[:, :40], "robot0_eye_in_hand_image": good})
    with pytest.raises(ValueError, match="need image_size >= 2\\^4"):
        FrameVAEConfig(image_size=8)


def test_training_lowers_the_held_out_loss_and_saves_a_loadable_vae(rendered, tmp_path) -> None:
    from sahorizon.training.vae import VAETrainConfig, train_vae

    cfg = VAETrainConfig(str(rendered), str(tmp_path / "vae"), latent_dim=4, steps=30, batch_size=4, lr=3e-3,
                         warmup_steps=2, eval_every=10, threads=1)
    model, summary = train_vae(cfg)
    log = [json.loads(line) for line in (tmp_path / "vae" / "log.jsonl").read_text().splitlines()]
    valid = [row["valid_loss"] for row in log if "valid_loss" in row]
    assert len(valid) == 3 and min(valid) < valid[0] and summary["valid_loss"] == min(valid)
    assert summary["image_size"] == IMAGE_SIZE and summary["train_frames"] > 0
    from sahorizon.outputs import VAE, kind_of

    assert kind_of(tmp_path / "vae") == VAE
    loaded = FrameVAE.load(tmp_path / "vae")
    frames = {k: np.zeros((2, IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8) for k in IMAGE_KEYS}
    with torch.no_grad():
        torch.testing.assert_close(loaded.latent(frames), model.latent(frames))
    assert loaded.latent(frames).shape == (2, 8)  # two cameras x 4
    with pytest.raises(FileExistsError, match="already holds a training state"):
        train_vae(cfg)
    with pytest.raises(ValueError, match="saved state is of another configuration"):
        train_vae(VAETrainConfig(**{**cfg.to_dict(), "cameras": tuple(cfg.cameras), "steps": 40}), resume=True)


def test_cli_refuses_a_low_dim_file_and_other_outputs(short_source, rendered, tmp_path) -> None:
    from sahorizon.cli.main import app

    runner = CliRunner()
    result = runner.invoke(app, ["train", "vae", "--data", str(short_source), "--out", str(tmp_path / "v"),
                                 "--steps", "1"])
    assert result.exit_code == 2 and "missing: a low-dim file, without frames" in result.output
    result = runner.invoke(app, ["train", "vae", "--data", str(rendered), "--out", str(rendered), "--steps", "1"])
    assert result.exit_code == 2 and "also an input of this command" in result.output


def test_latents_are_written_as_a_low_dim_observation(rendered, tmp_path) -> None:
    from sahorizon.attention.vae import LATENT_KEY, encode_demos
    from sahorizon.cli.main import app
    from sahorizon.data.hdf5 import DemoFile

    torch.manual_seed(0)
    FrameVAE(FrameVAEConfig(image_size=IMAGE_SIZE, latent_dim=3, channels=(8, 8, 8, 8))).save(tmp_path / "vae")
    data = tmp_path / "demos.hdf5"
    data.write_bytes(rendered.read_bytes())
    assert encode_demos(data, tmp_path / "vae", batch=2) == 8  # batches smaller than a demo
    model = FrameVAE.load(tmp_path / "vae")
    with DemoFile(data, obs_keys=(LATENT_KEY, *IMAGE_KEYS)) as f:
        ep = f.load("demo_2")
        assert ep.obs[LATENT_KEY].shape == (3, 6)
        with torch.no_grad():
            expected = model.latent({k: ep.obs[k] for k in IMAGE_KEYS}).numpy()
        np.testing.assert_allclose(ep.obs[LATENT_KEY], expected, rtol=1e-5, atol=1e-6)
    with pytest.raises(FileExistsError, match="obs/vae_latent exists .*pass --overwrite"):
        encode_demos(data, tmp_path / "vae")
    assert encode_demos(data, tmp_path / "vae", overwrite=True) == 8
    with pytest.raises(ValueError, match="names a recorded observation"):
        encode_demos(data, tmp_path / "vae", key="object", overwrite=True)
    result = CliRunner().invoke(app, ["attention", "encode", "--data", str(data), "--vae", str(tmp_path / "vae"),
                                      "--key", "z2"])
    assert result.exit_code == 0 and "obs/z2 written for 8 frames" in result.output


def test_sa_in_the_latent_runs_through_scores_labels_and_forecaster(rendered, tmp_path) -> None:
    """The latent joins the proprioception as the observation SA is read in: score model, labels and
    forecaster take it as they take the state keys (tiny sizes; real rendered frames)."""
    from sahorizon.attention.estimator import EstimatorConfig
    from sahorizon.attention.features import FeatureConfig
    from sahorizon.attention.labels import label_demos, read_labels
    from sahorizon.attention.vae import LATENT_KEY, encode_demos
    from sahorizon.data.hdf5 import DemoFile
    from sahorizon.training.forecaster import ForecasterTrainConfig, train_forecaster
    from sahorizon.training.scores import ScoreTrainConfig, train_scores

    torch.manual_seed(0)
    FrameVAE(FrameVAEConfig(image_size=IMAGE_SIZE, latent_dim=3, channels=(8, 8, 8, 8))).save(tmp_path / "vae")
    data = tmp_path / "demos.hdf5"
    data.write_bytes(rendered.read_bytes())
    encode_demos(data, tmp_path / "vae")
    keys = (LATENT_KEY, *PROPRIO_KEYS)
    est = EstimatorConfig(hidden=16, depth=1, steps=10, batch_size=8, threads=1)
    scores = train_scores(ScoreTrainConfig(str(data), str(tmp_path / "scores"), estimator=est,
                                           features=FeatureConfig(keys=keys)))
    assert scores.features.config.keys == keys and scores.features.dim == 2 * (6 + 3 + 4 + 2)
    labels = read_labels(label_demos(data, tmp_path / "scores", tmp_path / "demos.sa.hdf5"))
    with DemoFile(data) as f:
        assert {n: len(v) for n, v in labels.items()} == f.lengths
    model, summary = train_forecaster(ForecasterTrainConfig(
        str(data), str(tmp_path / "forecaster"), labels=str(tmp_path / "demos.sa.hdf5"), pred_horizon=8, steps=5,
        batch_size=4, d_model=8, n_layers=1, n_heads=2, eval_every=5, threads=1, obs_keys=keys))
    assert model.features.config.keys == keys and np.isfinite(summary["valid_loss"])
