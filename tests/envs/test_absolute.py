"""``to_absolute``: real delta demos replayed into absolute ones, checked by executing them again."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from sahorizon.data.actions import ABSOLUTE, convention
from sahorizon.data.hdf5 import DemoFile, DemoFileError
from sahorizon.envs.absolute import to_absolute
from tests.data.conftest import ROBOMIMIC_LIFT_ENV_ARGS


@pytest.fixture(scope="module")
def converted(lift_delta_demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("abs") / "lift_abs.hdf5"
    return out, to_absolute(lift_delta_demos, out)


def test_conversion_reproduces_the_recorded_path(converted, lift_delta_demos):
    out, summary = converted
    stats = summary.stats()
    assert summary.converted == summary.demos == 2
    assert stats["position_mm_max"] < 5.0 and stats["position_mm_median"] < 1.0
    assert stats["rotation_deg_max"] < 1.0 and stats["replay_success"] == 1.0
    assert convention(out).kind == ABSOLUTE
    with DemoFile(lift_delta_demos, obs_keys=()) as src, DemoFile(out, obs_keys=()) as dst:
        assert dst.demo_names == src.demo_names
        assert {m: dst.split(m) for m in dst.mask_names} == {m: src.split(m) for m in src.mask_names}
        assert dst.obs_shapes() == src.obs_shapes()
        assert dst.env_args["converted_from"]["path"] == str(lift_delta_demos)
    with h5py.File(lift_delta_demos, "r") as a, h5py.File(out, "r") as b:
        for name in a["data"]:
            for key in ("states", "rewards", "dones", "obs/object", "next_obs/robot0_eef_pos"):
                np.testing.assert_array_equal(a["data"][name][key][()], b["data"][name][key][()])
            np.testing.assert_array_equal(a["data"][name]["actions"][:, 6], b["data"][name]["actions"][:, 6])
            assert json.loads(b["data"][name].attrs["to_absolute"])["replay_success"]


def test_resumes_and_refuses_what_it_cannot_convert(converted, lift_delta_demos, lift_demos, tmp_path):
    out, _ = converted
    part = tmp_path / "part.hdf5"
    shutil.copy(out, part)
    with h5py.File(part, "a") as f:
        del f["data"]["demo_1"]  # as if stopped after the first demo
    again = to_absolute(lift_delta_demos, part)
    assert again.converted == 1 and again.demos == 2
    with h5py.File(out, "r") as a, h5py.File(part, "r") as b:
        np.testing.assert_array_equal(a["data/demo_1/actions"][()], b["data/demo_1/actions"][()])
    with pytest.raises(DemoFileError, match="already holds absolute actions.*nothing to convert"):
        to_absolute(lift_demos, tmp_path / "x.hdf5")
    ours = tmp_path / "ours.hdf5"
    shutil.copy(lift_demos, ours)
    before = ours.read_bytes()
    with pytest.raises(ValueError, match="not a conversion of"):
        to_absolute(lift_delta_demos, ours)
    assert ours.read_bytes() == before  # refused before anything is written
    with pytest.raises(FileExistsError, match="also an input"):
        to_absolute(lift_delta_demos, lift_delta_demos)


def test_robosuite_14_layout_converts_the_same(converted, lift_delta_demos, tmp_path):
    """The same demos as robomimic publishes them: robosuite 1.4's flat controller settings, more obs
    keys, MH-style masks. The base is not rotated, so the world-frame deltas give the same actions."""
    published = tmp_path / "lift_mh_low_dim.hdf5"
    shutil.copy(lift_delta_demos, published)
    with h5py.File(published, "a") as f:
        f["data"].attrs["env_args"] = json.dumps({**ROBOMIMIC_LIFT_ENV_ARGS, "env_version": "1.4.1"})
        for name in f["data"]:
            t = f["data"][name]["actions"].shape[0]
            f["data"][name].create_dataset("obs/robot0_joint_pos", data=np.zeros((t, 7)))
        f.create_dataset("mask/better", data=np.array([b"demo_0"]))
        f.create_dataset("mask/worse", data=np.array([b"demo_1"]))
    out = tmp_path / "lift_mh_abs.hdf5"
    to_absolute(published, out)
    reference, _ = converted
    with h5py.File(reference, "r") as a, h5py.File(out, "r") as b:
        for name in a["data"]:
            np.testing.assert_allclose(b["data"][name]["actions"][()], a["data"][name]["actions"][()], atol=1e-9)
        assert "robot0_joint_pos" in b["data/demo_0/obs"]
        assert [bytes(x) for x in b["mask/better"][()]] == [b"demo_0"]


def test_another_simulator_model_is_named(lift_delta_demos, tmp_path):
    wide = tmp_path / "wide.hdf5"
    shutil.copy(lift_delta_demos, wide)
    with h5py.File(wide, "a") as f:
        states = f["data/demo_0/states"][()]
        del f["data/demo_0/states"]
        f["data/demo_0"].create_dataset("states", data=np.concatenate([states, states[:, :3]], axis=1))
    with pytest.raises(DemoFileError, match=r"data/demo_0/states: .*shape \(32,\).*model differs"):
        to_absolute(wide, tmp_path / "out.hdf5")


def test_old_robosuite_observations_are_rederived_and_refused_until_then(lift_demos, tmp_path):
    """A file of absolute actions as robosuite 1.4 writes it: Lift's gripper_to_cube_pos is eef − cube
    there. Training refuses it; the conversion keeps the actions and re-derives the observations."""
    from sahorizon.data.actions import require_absolute

    old = tmp_path / "lift_abs_14.hdf5"
    shutil.copy(lift_demos, old)
    with h5py.File(old, "a") as f:
        args = json.loads(f["data"].attrs["env_args"])
        f["data"].attrs["env_args"] = json.dumps({**args, "env_version": "1.4.1"})
        for name in f["data"]:
            for group in ("obs", "next_obs"):
                obj = f["data"][name][group]["object"]
                flipped = obj[()]
                flipped[:, 7:10] *= -1  # robosuite 1.4's sign
                obj[...] = flipped
    with pytest.raises(DemoFileError, match=r"written by robosuite 1.4.1.*gripper_to_cube_pos.*to-absolute"):
        require_absolute(old)
    out = tmp_path / "lift_abs_15.hdf5"
    summary = to_absolute(old, out)
    require_absolute(out)
    assert summary.stats()["position_mm_max"] < 5.0  # absolute actions replayed as recorded
    assert summary.obs_change["object"] > 0.01 and summary.obs_change["robot0_eef_pos"] < 2e-3
    with h5py.File(lift_demos, "r") as a, h5py.File(out, "r") as b:
        for name in a["data"]:
            np.testing.assert_array_equal(a["data"][name]["actions"][()], b["data"][name]["actions"][()])
            for group in ("obs", "next_obs"):
                # our sign again, within the 2 ms substep a step's observation lags its state (~1 mm)
                np.testing.assert_allclose(b["data"][name][group]["object"][()], a["data"][name][group]["object"][()],
                                           atol=2e-3)
