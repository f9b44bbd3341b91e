"""``from_lerobot``: LeRobot datasets written here with pyarrow in its v2.1 and v3 layouts, from real
scripted demos, converted back into ours; the refusals name what cannot run in our tasks."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sahorizon.data.hdf5 import DemoFile, DemoFileError
from sahorizon.envs.lerobot import Source, from_lerobot, parse_mapping, resolve

STATE = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")  # observation.state = these, 9 wide


def write_lerobot(demo_file, root, version="v2.1", fps=20, action_cols=None):
    """The demos of ``demo_file`` as a LeRobot dataset: observation.state (the robot's 9 numbers),
    observation.environment_state (the object), action; one parquet file per episode (v2.1) or one
    for all (v3)."""
    tables, features = [], None
    with DemoFile(demo_file) as f:
        for e, name in enumerate(f.demo_names):
            ep = f.load(name)
            t = ep.length
            action = ep.actions if action_cols is None else np.zeros((t, action_cols))
            cols = {
                "observation.state": np.concatenate([ep.obs[k] for k in STATE], axis=1),
                "observation.environment_state": ep.obs["object"],
                "action": action,
            }
            table = {k: pa.array(list(v.astype(np.float32)), type=pa.list_(pa.float32())) for k, v in cols.items()}
            table.update({"episode_index": pa.array(np.full(t, e)), "frame_index": pa.array(np.arange(t)),
                          "timestamp": pa.array(np.arange(t) / fps, type=pa.float32()),
                          "next.reward": pa.array(ep.rewards.astype(np.float32)),
                          "next.done": pa.array(ep.dones.astype(bool))})
            tables.append(pa.table(table))
            features = {k: {"dtype": "float32", "shape": [v.shape[1]], "names": None} for k, v in cols.items()}
    features["observation.images.front"] = {"dtype": "video", "shape": [84, 84, 3]}
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps({"codebase_version": version, "fps": fps,
                                                          "features": features}))
    data = root / "data" / "chunk-000"
    data.mkdir(parents=True)
    if version == "v3.0":
        pq.write_table(pa.concat_tables(tables[::-1]), data / "file-000.parquet")  # rows out of order
    else:
        for e, table in enumerate(tables):
            pq.write_table(table, data / f"episode_{e:06d}.parquet")
    return root


MAPPING = ["object=observation.environment_state", "robot0_eef_pos=observation.state:0:3",
           "robot0_eef_quat=observation.state:3:7", "robot0_gripper_qpos=observation.state:7:9"]


@pytest.mark.parametrize("version", ["v2.1", "v3.0"])
def test_round_trip_from_our_demos(lift_demos, tmp_path, version):
    root = write_lerobot(lift_demos, tmp_path / "ds", version)
    out = tmp_path / "back.hdf5"
    summary = from_lerobot(resolve(str(root)), out, "lift", parse_mapping(MAPPING))
    assert (summary.demos, summary.keys["robot0_eef_quat"]) == (3, "observation.state[3:7]")
    assert summary.skipped == ["observation.images.front"]
    with DemoFile(lift_demos) as a, DemoFile(out, task="lift") as b:
        assert len(b.demo_names) == 3 and set(b.mask_names) == {"train", "valid"}
        for i, name in enumerate(a.demo_names):
            x, y = a.load(name), b.load(f"demo_{i}")
            for key in x.obs:
                np.testing.assert_allclose(y.obs[key], x.obs[key], rtol=1e-6, atol=1e-6)  # float32 in parquet
            np.testing.assert_allclose(y.actions, x.actions, rtol=1e-6, atol=1e-6)
            np.testing.assert_array_equal(y.dones, x.dones)
            assert y.states.shape == (x.length, 0)
    with h5py.File(out, "r") as f:
        assert json.loads(f["data"].attrs["env_args"])["converted_from"]["codebase_version"] == version


def test_refusals_name_the_reason(lift_demos, lift_delta_demos, tmp_path):
    wide = write_lerobot(lift_demos, tmp_path / "aloha", action_cols=14)
    with pytest.raises(DemoFileError, match=r"features.action has shape \[14\].*7-D OSC pose"):
        from_lerobot(wide, tmp_path / "a.hdf5", "lift", parse_mapping(MAPPING))
    slow = write_lerobot(lift_demos, tmp_path / "slow", fps=10)
    with pytest.raises(DemoFileError, match="fps is 10; our tasks step at 20 Hz"):
        from_lerobot(slow, tmp_path / "b.hdf5", "lift", parse_mapping(MAPPING))
    delta = write_lerobot(lift_delta_demos, tmp_path / "delta")
    with pytest.raises(DemoFileError, match="look like delta OSC inputs"):
        from_lerobot(delta, tmp_path / "c.hdf5", "lift", parse_mapping(MAPPING))
    plain = write_lerobot(lift_demos, tmp_path / "plain")
    with pytest.raises(DemoFileError, match=r"no feature for object <- observation.object.*--obs KEY=FEATURE"):
        from_lerobot(plain, tmp_path / "d.hdf5", "lift")
    with pytest.raises(DemoFileError, match=r"object <- observation.environment_state is 10 wide; can's object vector has 14"):
        from_lerobot(plain, tmp_path / "e.hdf5", "can", parse_mapping(MAPPING))
    assert not (tmp_path / "e.hdf5").exists()
    with pytest.raises(DemoFileError, match="no such dataset folder"):
        resolve(str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="START and STOP must be integers"):
        Source.parse("observation.state:a:b")
