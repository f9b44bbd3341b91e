from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from sahorizon.data.hdf5 import DemoFile, DemoFileError, DemoWriter, Episode, summarize


def _write(path, env_args, episodes, **kw):
    with DemoWriter(path, env_args, **kw) as w:
        names = [w.append(ep) for ep in episodes]
    return names


# ------------------------------------------------------------------ episode


def test_episode_rejects_mismatched_lengths(episode_factory):
    ep = episode_factory(5)
    with pytest.raises(ValueError, match=r"obs/object has shape \(4, 10\).*\(5, 7\)"):
        short = {**ep.obs, "object": ep.obs["object"][:4]}
        Episode(obs=short, actions=ep.actions, states=ep.states, rewards=ep.rewards, dones=ep.dones)
    with pytest.raises(ValueError, match=r"rewards has shape \(6,\)"):
        Episode(obs=ep.obs, actions=ep.actions, states=ep.states, rewards=np.zeros(6), dones=ep.dones)
    with pytest.raises(ValueError, match=r"actions must have shape \(T, 7\)"):
        Episode(obs=ep.obs, actions=ep.actions[:, :6], states=ep.states, rewards=ep.rewards, dones=ep.dones)
    assert ep.length == 5


# ------------------------------------------------------------------ writer / reader round trip


def test_round_trip_values_equal(tmp_path, lift_env_args, episode_factory):
    path = tmp_path / "demos.hdf5"
    eps = [episode_factory(7, seed=1, next_obs=True, seed_attr=11), episode_factory(4, seed=2, next_obs=True)]
    eps[0].attrs["model_file"] = "<mujoco/>"
    names = _write(path, lift_env_args, eps)
    assert names == ["demo_0", "demo_1"]

    with DemoFile(path, task="lift") as f:
        assert f.env_args == lift_env_args
        assert f.env_name == "Lift" and f.task == "lift"
        assert f.demo_names == ["demo_0", "demo_1"]
        assert f.lengths == {"demo_0": 7, "demo_1": 4}
        for name, ep in zip(names, eps):
            got = f.load(name, next_obs=True)
            for key in ep.obs:
                np.testing.assert_array_equal(got.obs[key], ep.obs[key])
                np.testing.assert_array_equal(got.next_obs[key], ep.next_obs[key])
            np.testing.assert_array_equal(got.actions, ep.actions)
            np.testing.assert_array_equal(got.states, ep.states)
            np.testing.assert_array_equal(got.rewards, ep.rewards)
            np.testing.assert_array_equal(got.dones, ep.dones)
            assert got.attrs["num_samples"] == ep.length
        assert f.load("demo_0").next_obs is None
        assert f.load("demo_0").attrs["model_file"] == "<mujoco/>"
        assert f.load("demo_0").attrs["seed_attr"] == 11
    with h5py.File(path, "r") as raw:
        assert raw["data"].attrs["total"] == 11
        assert raw["data/demo_0"].attrs["num_samples"] == 7
        assert raw["mask/train"].dtype.kind == "S"


def test_resume_appends_after_existing(tmp_path, lift_env_args, episode_factory):
    path = tmp_path / "demos.hdf5"
    _write(path, lift_env_args, [episode_factory(5, 0), episode_factory(6, 1)])
    with DemoWriter(path, lift_env_args) as w:
        assert w.num_demos == 2 and w.removed_incomplete == []
        assert w.append(episode_factory(3, 2)) == "demo_2"
        assert w.demo_names == ["demo_0", "demo_1", "demo_2"]
    with DemoFile(path) as f:
        assert f.demo_names == ["demo_0", "demo_1", "demo_2"]
        assert sorted(f.split("train") + f.split("valid")) == sorted(f.demo_names)
    with h5py.File(path, "r") as raw:
        assert raw["data"].attrs["total"] == 14


def test_append_under_a_given_name(tmp_path, lift_env_args, episode_factory):
    """A copy keeps its source's demo names, gaps included (envs/render.py); bad or taken names are refused."""
    path = tmp_path / "demos.hdf5"
    with DemoWriter(path, lift_env_args) as w:
        assert w.append(episode_factory(3, 0), name="demo_4") == "demo_4"
        assert w.append(episode_factory(3, 1)) == "demo_5"  # the next index after the highest
        for bad in ("demo_4", "trial_1", "demo_x"):
            with pytest.raises(ValueError, match=f"cannot add demo '{bad}'"):
                w.append(episode_factory(3, 2), name=bad)
        assert w.env_args["env_name"] == lift_env_args["env_name"]
    with DemoFile(path) as f:
        assert f.demo_names == ["demo_4", "demo_5"]


def test_resume_refuses_other_env(tmp_path, lift_env_args, episode_factory):
    path = tmp_path / "demos.hdf5"
    _write(path, lift_env_args, [episode_factory(5)])
    with pytest.raises(ValueError) as err:
        DemoWriter(path, {**lift_env_args, "env_name": "PickPlaceCan"})
    msg = str(err.value)
    assert str(path) in msg and "'Lift'" in msg and "'PickPlaceCan'" in msg


def test_writer_names_file_it_cannot_open(tmp_path, lift_env_args):
    bad = tmp_path / "text.hdf5"
    bad.write_text("not hdf5")
    with pytest.raises(OSError, match="text.hdf5: cannot open as HDF5"):
        DemoWriter(bad, lift_env_args)


def test_incomplete_group_removed_on_open(tmp_path, lift_env_args, episode_factory):
    path = tmp_path / "demos.hdf5"
    _write(path, lift_env_args, [episode_factory(5, 0), episode_factory(6, 1)])
    with h5py.File(path, "a") as raw:  # what a kill in the middle of append leaves behind
        g = raw["data"].create_group("demo_2")
        g.create_dataset("actions", data=np.zeros((9, 7)))
    with DemoWriter(path, lift_env_args) as w:
        assert w.removed_incomplete == ["demo_2"]
        assert w.demo_names == ["demo_0", "demo_1"]
        assert w.append(episode_factory(4, 2)) == "demo_2"
    with DemoFile(path) as f:
        assert f.lengths == {"demo_0": 5, "demo_1": 6, "demo_2": 4}


def test_killed_writer_keeps_finished_demos(tmp_path, lift_env_args):
    path = tmp_path / "demos.hdf5"
    script = textwrap.dedent(
        f"""
        import os, numpy as np
        from sahorizon.data.hdf5 import DemoWriter, Episode
        w = DemoWriter({str(path)!r}, {lift_env_args!r})
        for i in range(2):
            T = 5 + i
            obs = {{"object": np.zeros((T, 10)), "robot0_eef_pos": np.zeros((T, 3)),
                   "robot0_eef_quat": np.zeros((T, 4)), "robot0_gripper_qpos": np.zeros((T, 2))}}
            w.append(Episode(obs, np.zeros((T, 7)), np.zeros((T, 3)), np.zeros(T), np.zeros(T)))
        os._exit(0)  # no close, no masks: as if killed
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True)
    with DemoFile(path) as f:
        assert f.lengths == {"demo_0": 5, "demo_1": 6}
        assert f.mask_names == []


def test_write_masks_deterministic_and_disjoint(tmp_path, lift_env_args, episode_factory):
    path = tmp_path / "demos.hdf5"
    with DemoWriter(path, lift_env_args) as w:
        for i in range(12):
            w.append(episode_factory(3, i))
        w.write_masks(valid_fraction=0.25, seed=3)  # close() rewrites with these same settings
    with DemoFile(path) as f:
        train, valid = f.split("train"), f.split("valid")
    assert len(valid) == 3 and len(train) == 9
    assert not set(train) & set(valid) and len(set(train) | set(valid)) == 12
    path2 = tmp_path / "again.hdf5"
    with DemoWriter(path2, lift_env_args, valid_fraction=0.25, mask_seed=3) as w:
        for i in range(12):
            w.append(episode_factory(3, i))
    with DemoFile(path2) as f:
        assert f.split("valid") == valid


def test_masks_small_counts(tmp_path, lift_env_args, episode_factory):
    one = tmp_path / "one.hdf5"
    _write(one, lift_env_args, [episode_factory(3)])
    with DemoFile(one) as f:
        assert f.split("train") == ["demo_0"] and f.split("valid") == []
    two = tmp_path / "two.hdf5"
    _write(two, lift_env_args, [episode_factory(3), episode_factory(3, 1)], valid_fraction=0.01)
    with DemoFile(two) as f:
        assert len(f.split("valid")) == 1 and len(f.split("train")) == 1


def test_write_masks_keeps_other_masks(robomimic_lift, episode_factory):
    path, _, env_args = robomimic_lift
    with DemoWriter(path, env_args) as w:
        w.append(episode_factory(4))
    with DemoFile(path) as f:
        assert f.split("20_percent") == ["demo_0"]
        assert sorted(f.split("train") + f.split("valid")) == sorted(f.demo_names)
        assert len(f) == 6


# ------------------------------------------------------------------ reader validation


@pytest.fixture
def good_file(tmp_path, lift_env_args, episode_factory):
    path = tmp_path / "lift.hdf5"
    _write(path, lift_env_args, [episode_factory(6, i) for i in range(4)])
    return path


def _mutate(path, fn):
    with h5py.File(path, "a") as raw:
        fn(raw)


def _replace(raw, name, data):
    del raw[name]
    raw.create_dataset(name, data=data)


def _error(path, **kw) -> str:
    with pytest.raises(DemoFileError) as err:
        DemoFile(path, **kw)
    msg = str(err.value)
    assert str(path) in msg, msg
    return msg


def test_missing_file_and_not_hdf5(tmp_path):
    assert "no such file" in _error(tmp_path / "absent.hdf5")
    bad = tmp_path / "text.hdf5"
    bad.write_text("not hdf5")
    assert "not a readable HDF5" in _error(bad)


def test_missing_data_group(tmp_path):
    path = tmp_path / "empty.hdf5"
    with h5py.File(path, "w") as raw:
        raw.create_group("other")
    assert "'data' group" in _error(path)


def test_missing_or_bad_env_args(good_file):
    _mutate(good_file, lambda raw: raw["data"].attrs.__setitem__("env_args", "{not json"))
    assert "env_args" in _error(good_file) and "JSON" in _error(good_file)
    _mutate(good_file, lambda raw: raw["data"].attrs.__setitem__("env_args", json.dumps({"type": 1})))
    assert "env_name" in _error(good_file)
    _mutate(good_file, lambda raw: raw["data"].attrs.__delitem__("env_args"))
    assert "missing attribute 'env_args'" in _error(good_file)


def test_wrong_task(good_file):
    msg = _error(good_file, task="can")
    assert "'Lift'" in msg and "'PickPlaceCan'" in msg
    with DemoFile(good_file, task="Lift") as f:  # robosuite's name works too
        assert f.task == "lift"


def test_wrong_action_width(good_file):
    _mutate(good_file, lambda raw: _replace(raw, "data/demo_2/actions", np.zeros((6, 6))))
    msg = _error(good_file)
    assert "data/demo_2/actions" in msg and "(6, 6)" in msg


def test_non_finite_action(good_file):
    bad = np.zeros((6, 7))
    bad[4, 1] = np.nan
    _mutate(good_file, lambda raw: _replace(raw, "data/demo_1/actions", bad))
    msg = _error(good_file)
    assert "data/demo_1/actions" in msg and "step 4" in msg


def test_row_count_mismatch(good_file):
    _mutate(good_file, lambda raw: _replace(raw, "data/demo_3/obs/object", np.zeros((5, 10))))
    msg = _error(good_file)
    assert msg == f"{good_file}: data/demo_3/obs/object: has 5 rows, actions has 6"


def test_states_row_mismatch(good_file):
    _mutate(good_file, lambda raw: _replace(raw, "data/demo_0/states", np.zeros((7, 32))))
    assert "data/demo_0/states: has 7 rows, actions has 6" in _error(good_file)


def test_missing_obs_key(good_file):
    _mutate(good_file, lambda raw: raw.__delitem__("data/demo_1/obs/robot0_eef_quat"))
    msg = _error(good_file)
    assert "data/demo_1/obs/robot0_eef_quat" in msg and "missing" in msg
    with DemoFile(good_file, obs_keys=("object",)) as f:  # not requested: fine
        assert set(f.load("demo_1").obs) == {"object"}


def test_object_width_checked_against_task(good_file):
    _mutate(good_file, lambda raw: _replace(raw, "data/demo_0/obs/object", np.zeros((6, 14))))
    msg = _error(good_file)
    assert "data/demo_0/obs/object" in msg and "(6, 14)" in msg and "10" in msg


def test_num_samples_mismatch(good_file):
    _mutate(good_file, lambda raw: raw["data/demo_2"].attrs.__setitem__("num_samples", 99))
    msg = _error(good_file)
    assert "data/demo_2" in msg and "num_samples is 99" in msg


def test_bad_mask_reference(good_file):
    _mutate(good_file, lambda raw: _replace(raw, "mask/valid", np.array([b"demo_1", b"demo_9"], dtype="S")))
    msg = _error(good_file)
    assert "mask/valid" in msg and "'demo_9'" in msg


def test_demos_sorted_numerically(tmp_path, lift_env_args, episode_factory):
    path = tmp_path / "many.hdf5"
    _write(path, lift_env_args, [episode_factory(2, i) for i in range(12)])
    with DemoFile(path) as f:
        assert f.demo_names[:3] == ["demo_0", "demo_1", "demo_2"]
        assert f.demo_names.index("demo_2") < f.demo_names.index("demo_10")
        assert f.demo_names[-1] == "demo_11"


def test_split_unknown_lists_masks(good_file):
    with DemoFile(good_file) as f:
        with pytest.raises(KeyError, match="train, valid"):
            f.split("test")
        with pytest.raises(KeyError, match="demo_7"):
            f.load("demo_7")


def test_filter_keys_select_within_the_split(robomimic_lift):
    """robomimic's filter keys: MH's quality masks cut the train/valid split, a ``K_train`` mask
    comes with its ``K_valid`` sibling."""
    import h5py

    path, _, _ = robomimic_lift
    with h5py.File(path, "a") as f:
        for name, members in {"better": [0, 1, 4], "worse": [2, 3], "20_percent_train": [1],
                              "20_percent_valid": [4]}.items():
            if name in f["mask"]:
                del f["mask"][name]
            f.create_dataset(f"mask/{name}", data=np.array([f"demo_{i}" for i in members], dtype="S"))
    with DemoFile(path) as f:
        assert f.select("train") == f.split("train") == ["demo_0", "demo_1", "demo_2", "demo_3"]
        assert f.select("train", "better") == ["demo_0", "demo_1"]
        assert f.select("valid", "better") == ["demo_4"]
        assert f.select("valid", "worse") == []
        assert f.select("train", "20_percent_train") == ["demo_1"]
        assert f.select("valid", "20_percent_train") == ["demo_4"]
        assert f.filtered("better") == ["demo_0", "demo_1", "demo_4"]
        assert f.filtered("20_percent_train") == ["demo_1", "demo_4"]
        assert f.filtered(None) == f.demo_names
        with pytest.raises(KeyError, match="no mask 'okay'.*better"):
            f.select("train", "okay")


# ------------------------------------------------------------------ robomimic's own layout


def test_reads_robomimic_ph_layout_unchanged(robomimic_lift):
    path, actions, env_args = robomimic_lift
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    with DemoFile(path, task="lift") as f:
        assert f.env_args == env_args
        assert f.env_args["env_kwargs"]["controller_configs"]["control_delta"] is True
        assert f.task == "lift"
        assert f.demo_names == [f"demo_{i}" for i in range(5)]
        assert f.lengths == {"demo_0": 12, "demo_1": 9, "demo_2": 15, "demo_3": 11, "demo_4": 10}
        assert f.split("train") == ["demo_0", "demo_1", "demo_2", "demo_3"]
        assert f.split("valid") == ["demo_4"]
        assert f.split("20_percent") == ["demo_0"]
        assert f.mask_names == ["20_percent", "train", "valid"]
        ep = f.load("demo_2", next_obs=True)
        np.testing.assert_array_equal(ep.actions, actions["demo_2"])
        assert set(ep.obs) == {"object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"}
        assert ep.obs["object"].shape == (15, 10)
        np.testing.assert_array_equal(ep.obs["object"][1:], ep.next_obs["object"][:-1])
        assert ep.attrs["model_file"].startswith("<mujoco")
        assert f.obs_shapes()["robot0_joint_pos"] == (7,)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest


def test_summarize(robomimic_lift):
    path, actions, _ = robomimic_lift
    text = summarize(path)
    assert "Lift" in text and "demos: 5" in text and "samples: 57" in text
    assert "min 9, mean 11.4, max 15" in text
    assert "object (10,)" in text
    assert "20_percent (1)" in text and "train (4)" in text
    lo = np.min([a.min(axis=0) for a in actions.values()], axis=0)
    assert f"{lo[0]:+.3f}" in text
