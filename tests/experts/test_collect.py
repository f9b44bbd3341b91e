import h5py
import numpy as np
import pytest

from sahorizon.data.hdf5 import DemoFile
from sahorizon.experts.collect import CollectConfig, collect


def test_collect_writes_robomimic_layout_and_resumes(tmp_path):
    out = tmp_path / "lift.hdf5"
    first = collect(CollectConfig("lift", 2, out, seed=10))
    assert (first.demos, first.written) == (2, 2)
    with h5py.File(out, "r") as f:
        assert sorted(f["data"]) == ["demo_0", "demo_1"]
        for key in ("obs/object", "obs/robot0_eef_pos", "next_obs/object", "actions", "states", "rewards", "dones"):
            assert key in f["data/demo_0"], key
        assert "env_args" in f["data"].attrs and f["data"].attrs["total"] > 0
        assert set(f["mask"]) >= {"train", "valid"}
    again = collect(CollectConfig("lift", 3, out, seed=10))
    assert again.resumed_from_seed == 12 and again.written == 1 and again.demos == 3
    with DemoFile(out, task="lift") as demos:
        assert [demos.load(n).attrs["seed"] for n in demos.demo_names] == [10, 11, 12]


@pytest.mark.slow
def test_two_workers_write_the_same_demos_as_one(tmp_path):
    serial = collect(CollectConfig("lift", 2, tmp_path / "a.hdf5", seed=3))
    parallel = collect(CollectConfig("lift", 2, tmp_path / "b.hdf5", seed=3, workers=2))
    assert serial.demos == parallel.demos == 2
    with DemoFile(serial.path) as a, DemoFile(parallel.path) as b:
        for name in a.demo_names:
            np.testing.assert_array_equal(a.load(name).actions, b.load(name).actions)


def test_config_rejects_bad_values(tmp_path):
    with pytest.raises(ValueError, match="episodes"):
        CollectConfig("lift", 0, tmp_path / "x.hdf5")
    with pytest.raises(ValueError, match="workers"):
        CollectConfig("lift", 1, tmp_path / "x.hdf5", workers=0)
    with pytest.raises(KeyError, match="unknown task"):
        CollectConfig("stack", 1, tmp_path / "x.hdf5")


def test_appending_another_task_is_refused(tmp_path):
    out = tmp_path / "lift.hdf5"
    collect(CollectConfig("lift", 1, out))
    with pytest.raises(ValueError, match="Lift"):
        collect(CollectConfig("can", 1, out))
