import json

import pytest
import torch
from safetensors.torch import load_file

from sahorizon.policies import load_policy
from sahorizon.training.policy import TrainConfig, train_policy

TINY = dict(steps=12, batch_size=8, pred_horizon=8, down_dims=(16, 32), warmup_steps=2, save_every=5,
            log_every=4, threads=1)


def test_resume_reproduces_an_uninterrupted_run(lift_demos, tmp_path):
    straight = train_policy(TrainConfig(data=str(lift_demos), out=str(tmp_path / "a"), **TINY))
    assert straight.steps == 12

    cfg = TrainConfig(data=str(lift_demos), out=str(tmp_path / "b"), **TINY)

    def interrupt(event):
        if event.name == "train" and event.done == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_policy(cfg, progress=interrupt)
    assert json.loads((tmp_path / "b" / "state" / "state.json").read_text())["step"] == 7
    resumed = train_policy(cfg, resume=True)
    assert resumed.steps == 12
    a = load_file(str(tmp_path / "a" / "final" / "model.safetensors"))
    b = load_file(str(tmp_path / "b" / "final" / "model.safetensors"))
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def test_run_folder_and_loadable_checkpoint(lift_demos, tmp_path):
    out = tmp_path / "run"
    train_policy(TrainConfig(data=str(lift_demos), out=str(out), **TINY))
    for name in ("config.json", "log.jsonl", "state/state.safetensors", "final/model.safetensors",
                 "final/config.json", "best/model.safetensors"):
        assert (out / name).exists(), name
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [4, 8, 12] and all(r["loss"] > 0 for r in rows)
    policy = load_policy(out / "best")
    assert policy.spec.pred_horizon == 8
    obs = {k: torch.zeros(1, 2, d) for k, d in dict(policy.spec.obs_dims).items()}
    assert tuple(policy.predict_chunk(obs, generator=torch.Generator().manual_seed(0)).shape) == (1, 8, 7)


def test_existing_run_needs_resume_and_resume_needs_same_settings(lift_demos, tmp_path):
    cfg = TrainConfig(data=str(lift_demos), out=str(tmp_path / "r"), **TINY)
    train_policy(cfg)
    with pytest.raises(FileExistsError, match="--resume"):
        train_policy(cfg)
    changed = TrainConfig(data=str(lift_demos), out=str(tmp_path / "r"), **(TINY | {"batch_size": 4}))
    with pytest.raises(ValueError, match="batch_size"):
        train_policy(changed, resume=True)
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        train_policy(TrainConfig(data=str(lift_demos), out=str(tmp_path / "none"), **TINY), resume=True)


def test_filter_key_trains_on_its_demos_and_delta_actions_are_refused(lift_demos, lift_delta_demos, tmp_path):
    import shutil

    import h5py
    import numpy as np

    from sahorizon.data.hdf5 import DemoFile, DemoFileError

    path = tmp_path / "mh.hdf5"
    shutil.copy(lift_demos, path)
    with DemoFile(path) as f:
        first = f.split("train")[0]
    with h5py.File(path, "a") as f:
        f.create_dataset("mask/better", data=np.array([first], dtype="S"))
    out = tmp_path / "better"
    train_policy(TrainConfig(data=str(path), out=str(out), filter_key="better", **{**TINY, "steps": 2}))
    assert json.loads((out / "config.json").read_text())["filter_key"] == "better"
    with pytest.raises(ValueError, match="no mask/okay for --filter-key"):
        train_policy(TrainConfig(data=str(path), out=str(tmp_path / "okay"), filter_key="okay", **TINY))
    with pytest.raises(DemoFileError, match=rf"{lift_delta_demos}: holds delta OSC actions.*to-absolute"):
        train_policy(TrainConfig(data=str(lift_delta_demos), out=str(tmp_path / "delta"), **TINY))


def test_canonical_quats_store_the_demos_mean_hemisphere_of_a_flipping_quaternion(lift_demos, tmp_path):
    import shutil

    import h5py
    import numpy as np

    from sahorizon.data.dataset import SequenceDataset
    from sahorizon.data.rotation import to_hemisphere

    # Lift's demos as written: no quaternion flips sign, so none is canonicalised.
    train_policy(TrainConfig(data=str(lift_demos), out=str(tmp_path / "plain"), canonical_quats=True, **TINY))
    assert load_policy(tmp_path / "plain" / "best").config.quat_refs == ()
    # The same demos with the hand's quaternion negated on every other frame, as robosuite's per-frame
    # sign choice does near w = 0: that one is put on its mean hemisphere; the cube's is left alone.
    path = tmp_path / "flipping.hdf5"
    shutil.copy(lift_demos, path)
    with h5py.File(path, "a") as f:
        for name in f["data"]:
            quat = f["data"][name]["obs/robot0_eef_quat"]
            quat[1::2] = -quat[1::2]
    out = tmp_path / "q"
    train_policy(TrainConfig(data=str(path), out=str(out), canonical_quats=True, **TINY))
    policy = load_policy(out / "best")
    refs = policy.config.quat_refs
    assert [(k, s) for k, s, _ in refs] == [("robot0_eef_quat", 0)]
    frames = SequenceDataset(path, task="lift", obs_horizon=2, pred_horizon=8, split="train").frames()
    ref = np.array(refs[0][2])
    on = to_hemisphere(frames["robot0_eef_quat"].astype(np.float64), ref)
    assert np.isclose(np.linalg.norm(ref), 1.0) and (on @ ref >= 0).all()
    assert np.abs(np.diff(on, axis=0)).max() < 0.5  # continuous again
    lo, hi = policy.normalizer.bounds("robot0_eef_quat")  # fitted on the frames as the policy sees them
    assert np.allclose(lo.numpy(), on.min(axis=0), atol=1e-5) and np.allclose(hi.numpy(), on.max(axis=0), atol=1e-5)
    with pytest.raises(ValueError, match="--canonical-quats: none of the observation keys robot0_eef_pos"):
        train_policy(TrainConfig(data=str(lift_demos), out=str(tmp_path / "none"), canonical_quats=True,
                                 obs_keys=("robot0_eef_pos",), **TINY))
