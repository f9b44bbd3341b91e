from __future__ import annotations

import numpy as np
import pytest
import torch

from sahorizon.data.dataset import SequenceDataset, fit_normalizer
from sahorizon.data.hdf5 import DemoWriter, Episode
from sahorizon.data.rotation import actions_to_rot6d

WIDTHS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}


def _known_episode(e: int, length: int) -> Episode:
    """Every obs value of frame t in episode e is 100·e + t; actions encode (e, t) too."""
    t = np.arange(length, dtype=np.float64)
    code = 100.0 * e + t
    obs = {k: np.repeat(code[:, None], d, axis=1) + np.arange(d) / 100 for k, d in WIDTHS.items()}
    rot = np.stack([0.1 * t, -0.05 * t, 0.02 * e * np.ones(length)], axis=1)  # small rotations, exact round trip
    actions = np.concatenate([code[:, None].repeat(3, 1), rot, np.where(t % 2 == 0, -1.0, 1.0)[:, None]], axis=1)
    zeros = np.zeros(length)
    return Episode(obs=obs, actions=actions, states=np.zeros((length, 5)), rewards=zeros, dones=zeros)


@pytest.fixture
def known_file(tmp_path, lift_env_args):
    path = tmp_path / "known.hdf5"
    lengths = [5, 3, 4, 6, 2, 5, 3, 4, 5, 6]
    with DemoWriter(path, lift_env_args, valid_fraction=0.3, mask_seed=0) as w:
        for e, n in enumerate(lengths):
            w.append(_known_episode(e, n))
    return path, lengths


def _codes(x: torch.Tensor) -> list[int]:
    return [int(round(v)) for v in x[:, 0].tolist()]


def test_windows_and_padding(known_file):
    path, lengths = known_file
    ds = SequenceDataset(path, task="lift", obs_horizon=3, pred_horizon=4, split=None, rot6d=False)
    assert len(ds) == sum(lengths) and ds.num_episodes == len(lengths)
    assert ds.action_dim == 7 and ds.obs_dims == WIDTHS

    first = ds[0]  # episode 0, t = 0: history pads with frame 0
    assert set(first["obs"]) == set(WIDTHS)
    assert first["obs"]["object"].shape == (3, 10) and first["obs"]["object"].dtype == torch.float32
    assert _codes(first["obs"]["object"]) == [0, 0, 0]
    assert _codes(first["action"]) == [0, 1, 2, 3]
    assert first["action"].shape == (4, 7) and first["action"].dtype == torch.float32

    last = ds[4]  # episode 0, t = 4 (its last step): chunk pads with the last action
    assert _codes(last["obs"]["robot0_eef_pos"]) == [2, 3, 4]
    assert _codes(last["action"]) == [4, 4, 4, 4]
    torch.testing.assert_close(last["action"][3], last["action"][0])

    mid = ds[5 + 1]  # episode 1 (length 3), t = 1: nothing leaks from episode 0 or 2
    assert _codes(mid["obs"]["object"]) == [100, 100, 101]
    assert _codes(mid["action"]) == [101, 102, 102, 102]
    assert mid["action"][:, 6].tolist() == [1.0, -1.0, -1.0, -1.0]

    np.testing.assert_allclose(mid["obs"]["object"][0].numpy(), 100 + np.arange(10) / 100, rtol=1e-6)
    torch.testing.assert_close(ds[-1]["action"], ds[len(ds) - 1]["action"])
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_rot6d_on_off(known_file):
    path, _ = known_file
    raw = SequenceDataset(path, obs_horizon=2, pred_horizon=3, split=None, rot6d=False)
    six = SequenceDataset(path, obs_horizon=2, pred_horizon=3, split=None, rot6d=True)
    assert raw.action_dim == 7 and six.action_dim == 10
    for i in (0, 7, len(raw) - 1):
        a7, a10 = raw[i]["action"], six[i]["action"]
        assert a10.shape == (3, 10)
        expected = actions_to_rot6d(a7.double().numpy())
        np.testing.assert_allclose(a10.numpy(), expected, atol=1e-6)
        torch.testing.assert_close(a10[:, :3], a7[:, :3])
        torch.testing.assert_close(a10[:, 9], a7[:, 6])
        torch.testing.assert_close(six[i]["obs"]["object"], raw[i]["obs"]["object"])


def test_train_valid_disjoint_by_episode(known_file):
    path, lengths = known_file
    train = SequenceDataset(path, split="train", pred_horizon=2)
    valid = SequenceDataset(path, split="valid", pred_horizon=2)
    assert valid.num_episodes == 3 and train.num_episodes == 7
    assert not set(train.episode_names) & set(valid.episode_names)

    def episodes(ds):
        return {int(ds[i]["obs"]["object"][-1, 0].item()) // 100 for i in range(len(ds))}

    e_train, e_valid = episodes(train), episodes(valid)
    assert not e_train & e_valid and e_train | e_valid == set(range(len(lengths)))
    assert len(train) + len(valid) == sum(lengths)


def test_fit_normalizer_over_split_frames(known_file):
    path, _ = known_file
    ds = SequenceDataset(path, split="train", rot6d=True)
    norm = fit_normalizer(ds)
    assert set(norm.keys) == set(WIDTHS) | {"action"}
    assert norm.dims["action"] == 10
    codes = {int(n.split("_")[1]) for n in ds.episode_names}
    lo, hi = norm.bounds("object")
    assert lo[0].item() == pytest.approx(100 * min(codes), abs=1e-4)
    frames = ds.frames()
    y = norm.normalize("action", torch.from_numpy(frames["action"]))
    assert y.min() >= -1 - 1e-5 and y.max() <= 1 + 1e-5


def test_empty_split_is_an_error(tmp_path, lift_env_args):
    path = tmp_path / "single.hdf5"
    with DemoWriter(path, lift_env_args) as w:
        w.append(_known_episode(0, 4))
    with pytest.raises(ValueError, match=r"single.hdf5: mask/valid has no demos"):
        SequenceDataset(path, split="valid")
    with pytest.raises(KeyError, match="no mask 'test'"):
        SequenceDataset(path, split="test")
    assert len(SequenceDataset(path, split="train")) == 4


def test_works_with_dataloader(known_file):
    path, _ = known_file
    ds = SequenceDataset(path, obs_horizon=2, pred_horizon=16)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=8, shuffle=True)))
    assert batch["obs"]["robot0_eef_quat"].shape == (8, 2, 4)
    assert batch["action"].shape == (8, 16, 10)


def test_vectorised_batch_matches_getitem(known_file):
    ds = SequenceDataset(known_file[0], obs_horizon=3, pred_horizon=4, split=None)
    idx = np.arange(len(ds))
    batch = ds.batch(idx)
    for i in idx:
        item = ds[int(i)]
        for k in item["obs"]:
            assert torch.equal(batch["obs"][k][i], item["obs"][k])
        assert torch.equal(batch["action"][i], item["action"])
    with pytest.raises(IndexError):
        ds.batch(np.array([len(ds)]))


def test_image_windows_follow_the_low_dim_ones(rendered):
    """Frames are windowed like the low-dim keys (same padding), stay uint8 and stay out of the normaliser."""
    from sahorizon.tasks import LOW_DIM_KEYS
    from tests.conftest import IMAGE_KEYS, IMAGE_SIZE

    plain = SequenceDataset(rendered, obs_horizon=2, pred_horizon=4, split=None)
    ds = SequenceDataset(rendered, obs_horizon=2, pred_horizon=4, split=None, image_keys=IMAGE_KEYS)
    assert len(ds) == len(plain) == 8 and ds.image_shape == (IMAGE_SIZE, IMAGE_SIZE, 3)
    assert ds.obs_dims == plain.obs_dims and set(ds.frames()) == {*LOW_DIM_KEYS, "action"}
    batch = ds.batch(np.arange(len(ds)))
    frames = batch["obs"]["agentview_image"]
    assert frames.shape == (8, 2, IMAGE_SIZE, IMAGE_SIZE, 3) and frames.dtype == torch.uint8
    torch.testing.assert_close(batch["obs"]["robot0_eef_pos"], plain.batch(np.arange(8))["obs"]["robot0_eef_pos"])
    torch.testing.assert_close(frames[0, 0], frames[0, 1])  # t = 0: the first frame repeated, as the low-dim keys
    assert not torch.equal(frames[1, 0], frames[1, 1]) or torch.equal(batch["obs"]["robot0_eef_pos"][1, 0],
                                                                       batch["obs"]["robot0_eef_pos"][1, 1])
    one = ds[3]
    torch.testing.assert_close(one["obs"]["robot0_eye_in_hand_image"], batch["obs"]["robot0_eye_in_hand_image"][3])
    with pytest.raises(ValueError, match="agentview_image has shape .*a camera's frames: pass it as an image key"):
        SequenceDataset(rendered, obs_keys=("robot0_eef_pos", "agentview_image"), split=None)
    with pytest.raises(ValueError, match="both low-dim and image keys"):
        SequenceDataset(rendered, obs_keys=("robot0_eef_pos",), image_keys=("robot0_eef_pos",), split=None)
