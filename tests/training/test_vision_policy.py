"""A tiny vision Diffusion Policy end to end on real rendered frames: a few training steps, the
checkpoint, a chunk, and closed-loop steps in a robosuite env that renders the policy's cameras."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sahorizon.tasks import LOW_DIM_KEYS, PROPRIO_KEYS
from tests.conftest import IMAGE_KEYS, IMAGE_SIZE

CAMERAS = ("agentview", "robot0_eye_in_hand")


@pytest.fixture(scope="module")
def vision_run(rendered, tmp_path_factory):
    from sahorizon.training.policy import TrainConfig, train_policy

    out = tmp_path_factory.mktemp("vision") / "policy"
    result = train_policy(TrainConfig(str(rendered), str(out), steps=2, batch_size=4, warmup_steps=1, pred_horizon=8,
                                      down_dims=(16, 32), cameras=CAMERAS, vision_width=16, threads=1))
    assert result.steps == 2 and np.isfinite(result.final_loss)
    return out


def test_checkpoint_holds_the_encoder(vision_run) -> None:
    from sahorizon.policies import load_policy

    policy = load_policy(vision_run / "best")
    v = policy.config.vision
    assert (v.cameras, v.image_size, v.crop, v.width) == (CAMERAS, IMAGE_SIZE, IMAGE_SIZE - 8, 16)
    assert policy.spec.cameras == CAMERAS and policy.spec.input_keys[-2:] == IMAGE_KEYS
    # the object is seen, not given: beside its frames a vision policy reads the robot's state only
    assert policy.spec.input_keys[:-2] == PROPRIO_KEYS
    assert any(name.startswith("vision.") for name, _ in policy.named_parameters())


def test_default_keys_follow_the_modality() -> None:
    from sahorizon.training.policy import TrainConfig

    assert TrainConfig("d", "o").obs_keys == LOW_DIM_KEYS
    assert TrainConfig("d", "o", cameras=CAMERAS).obs_keys == PROPRIO_KEYS
    assert TrainConfig("d", "o", cameras=CAMERAS, obs_keys=LOW_DIM_KEYS).obs_keys == LOW_DIM_KEYS
    assert TrainConfig.from_dict(TrainConfig("d", "o", cameras=CAMERAS).to_dict()).obs_keys == PROPRIO_KEYS


def test_chunks_read_the_frames(vision_run, rendered) -> None:
    from sahorizon.data.dataset import SequenceDataset
    from sahorizon.policies import load_policy

    policy = load_policy(vision_run / "best")
    batch = SequenceDataset(rendered, obs_horizon=2, pred_horizon=8, split=None, image_keys=IMAGE_KEYS).batch(
        np.array([3]))
    obs = batch["obs"]
    a = policy.predict_chunk(obs, torch.Generator().manual_seed(0))
    b = policy.predict_chunk(obs, torch.Generator().manual_seed(0))
    assert a.shape == (1, 8, 7) and torch.equal(a, b)
    dark = {**obs, "agentview_image": torch.zeros_like(obs["agentview_image"])}
    assert not torch.equal(policy.predict_chunk(dark, torch.Generator().manual_seed(0)), a)  # the frames matter
    with pytest.raises(KeyError, match="observation lacks \\['robot0_eye_in_hand_image'\\]"):
        policy.predict_chunk({k: v for k, v in obs.items() if k != "robot0_eye_in_hand_image"})


def test_closed_loop_in_an_env_that_renders_its_cameras(vision_run) -> None:
    from sahorizon.envs.disturbance import make_env
    from sahorizon.evaluation.rollout import rollout
    from sahorizon.policies import load_policy
    from sahorizon.rules import rule_from_dict

    policy = load_policy(vision_run / "best")
    env = make_env("lift", None, policy.spec.cameras, policy.spec.image_size)
    try:
        result = rollout(env, policy, rule_from_dict({"name": "fixed", "exec_horizon": 4}).build(0), seed=100000,
                         max_steps=6)
    finally:
        env.close()
    assert result.length == 6 and result.num_samplings == 2


def test_vision_runs_refuse_what_they_cannot_use(vision_run, short_source, tmp_path) -> None:
    from sahorizon.data.hdf5 import DemoFileError
    from sahorizon.training.consistency import load_teacher
    from sahorizon.training.policy import TrainConfig, train_policy

    with pytest.raises(DemoFileError, match="obs/agentview_image: missing: a low-dim file, without frames"):
        train_policy(TrainConfig(str(short_source), str(tmp_path / "p"), steps=1, batch_size=2, pred_horizon=8,
                                 down_dims=(16, 32), cameras=CAMERAS, vision_width=16, threads=1))
    with pytest.raises(ValueError, match="a vision policy .*distilled from low-dim teachers only so far"):
        load_teacher(vision_run / "best")


def test_sa_in_the_latent_in_closed_loop(vision_run, rendered, tmp_path) -> None:
    """A vision policy under the SA rule whose forecaster reads (frame latent ⊕ proprioception): the rule
    encodes the frames of the history with the VAE at every chunk (tiny sizes, real env and frames)."""
    from sahorizon.attention.estimator import EstimatorConfig
    from sahorizon.attention.features import FeatureConfig
    from sahorizon.attention.labels import label_demos
    from sahorizon.attention.vae import LATENT_KEY, FrameVAE, FrameVAEConfig, encode_demos
    from sahorizon.envs.disturbance import make_env
    from sahorizon.evaluation.rollout import rollout
    from sahorizon.policies import load_policy
    from sahorizon.rules import SASpec
    from sahorizon.training.forecaster import ForecasterTrainConfig, train_forecaster
    from sahorizon.training.scores import ScoreTrainConfig, train_scores

    torch.manual_seed(0)
    FrameVAE(FrameVAEConfig(CAMERAS, IMAGE_SIZE, latent_dim=3, channels=(8, 8, 8, 8))).save(tmp_path / "vae")
    data = tmp_path / "demos.hdf5"
    data.write_bytes(rendered.read_bytes())
    encode_demos(data, tmp_path / "vae")
    keys = (LATENT_KEY, *PROPRIO_KEYS)
    train_scores(ScoreTrainConfig(str(data), str(tmp_path / "scores"), features=FeatureConfig(keys=keys),
                                  estimator=EstimatorConfig(hidden=16, depth=1, steps=10, batch_size=8, threads=1)))
    label_demos(data, tmp_path / "scores", tmp_path / "demos.sa.hdf5")
    train_forecaster(ForecasterTrainConfig(str(data), str(tmp_path / "f"), labels=str(tmp_path / "demos.sa.hdf5"),
                                           pred_horizon=8, steps=5, batch_size=4, d_model=8, n_layers=1, n_heads=2,
                                           eval_every=5, threads=1, obs_keys=keys))
    with pytest.raises(ValueError, match="the sa rule needs the frame VAE that made it"):
        SASpec(str(tmp_path / "f"), 1.0).build()
    spec = SASpec(str(tmp_path / "f"), 1e9, vae=str(tmp_path / "vae"))  # never crosses: T_a = T_H
    assert spec.to_dict()["vae"] == str(tmp_path / "vae") and set(spec.model_paths()) == {"forecaster", "vae"}
    assert "vae" not in SASpec("f", 1.0).to_dict()  # state rules keep their old identity
    policy = load_policy(vision_run / "best")
    env = make_env("lift", None, policy.spec.cameras, policy.spec.image_size)
    try:
        result = rollout(env, policy, spec.build(0), seed=100000, max_steps=10)
    finally:
        env.close()
    assert result.length == 10 and result.num_samplings == 2  # 8, then the last 2 steps
    assert all(len(r.info["forecast"]) == 8 for r in result.chunks)


def test_a_served_vision_policy_gives_the_in_process_episode(vision_run) -> None:
    """Frames travel as uint8 over the real websocket server; the remote episode equals the local one."""
    from sahorizon.envs.disturbance import make_env
    from sahorizon.evaluation.rollout import rollout
    from sahorizon.policies import load_policy
    from sahorizon.rules import FixedSpec
    from sahorizon.serving.client import PolicyClient
    from sahorizon.serving.protocol import ServerError
    from sahorizon.serving.remote import RemotePolicy, ServerHorizon
    from sahorizon.serving.server import ServeConfig, running_server

    checkpoint = vision_run / "best"
    env = make_env("lift", None, CAMERAS, IMAGE_SIZE)
    try:
        with running_server(ServeConfig(str(checkpoint), FixedSpec(4), task="lift", port=0)) as url, \
                PolicyClient(url) as client:
            assert client.metadata["cameras"] == list(CAMERAS)
            assert client.metadata["obs_shapes"]["agentview_image"] == [2, IMAGE_SIZE, IMAGE_SIZE, 3]
            remote_policy = RemotePolicy(client)
            assert remote_policy.spec.cameras == CAMERAS and remote_policy.spec.image_size == IMAGE_SIZE
            remote = rollout(env, remote_policy, ServerHorizon(), 100000, max_steps=8)
            local = rollout(env, load_policy(checkpoint), FixedSpec(4).build(0), 100000, max_steps=8)
            assert [c.exec_horizon for c in remote.chunks] == [c.exec_horizon for c in local.chunks] == [4, 4]
            assert [c.jump for c in remote.chunks] == [c.jump for c in local.chunks]  # the same chunks
            assert remote.chunks[1].jump is not None and remote.meta == local.meta
            obs = {k: np.zeros((2, 3), np.float32) for k in ("robot0_eef_pos",)}
            with pytest.raises(ServerError, match="lacks"):
                client.infer(obs)
    finally:
        env.close()
