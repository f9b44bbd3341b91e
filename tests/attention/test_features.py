import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sahorizon.attention.features import FeatureConfig, FeatureMap, action_windows

DIMS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}


def frames(n=50, seed=0):
    rng = np.random.default_rng(seed)
    top_down = Rotation.from_euler("xz", [[np.pi, y] for y in rng.normal(0, 0.2, n)]).as_quat()  # w ≈ 0
    cube = Rotation.from_euler("z", rng.uniform(-1, 1, (n, 1))).as_quat()
    return {
        "object": np.concatenate([rng.normal(0, 0.05, (n, 3)), cube, rng.normal(0, 0.05, (n, 3))], axis=1),
        "robot0_eef_pos": rng.normal(0, 0.1, (n, 3)),
        "robot0_eef_quat": top_down,
        "robot0_gripper_qpos": rng.normal(0.02, 0.001, (n, 2)),
    }


def test_quaternion_sign_is_canonical_even_at_w_zero():
    f = frames()
    fm = FeatureMap.fit(f, task="lift")
    flipped = {k: v.copy() for k, v in f.items()}
    flipped["robot0_eef_quat"] *= -1
    flipped["object"][:, 3:7] *= -1
    np.testing.assert_allclose(fm.frame(flipped), fm.frame(f))
    # and the canonical top-down quaternions do not flip among themselves
    q = fm.frame(f)[:, 13:17]
    assert np.all(q @ q[0] > 0)


def test_episode_stacks_history_like_the_executor():
    f = frames(6)
    fm = FeatureMap.fit(f, task="lift")
    x = fm.episode(f)
    assert x.shape == (6, 2 * 19) and fm.dim == 38
    np.testing.assert_allclose(x[0, :19], x[0, 19:])  # o_{-1} repeats o_0
    hist = {k: v[2:4] for k, v in f.items()}  # (To, D) at t = 3
    np.testing.assert_allclose(fm.history(hist), x[3])


def test_floors_by_kind_and_roundtrip():
    fm = FeatureMap.fit(frames(), FeatureConfig(pos_min_range=0.02, quat_min_range=0.1, other_min_range=0.01), "lift")
    floor = fm.min_range()[:19]
    np.testing.assert_allclose(floor, [0.02] * 3 + [0.1] * 4 + [0.02] * 3 + [0.02] * 3 + [0.1] * 4 + [0.01] * 2)
    assert FeatureMap.from_dict(fm.to_dict()) == fm
    names = [name for name, _ in fm.groups()]
    assert names[:3] == ["object[0:3] pos", "object[3:7] quat", "object[7:10] pos"]
    assert sum(len(cols) for _, cols in fm.groups()) == fm.dim


def test_missing_key_and_wrong_width_are_named():
    with pytest.raises(KeyError, match="robot0_gripper_qpos"):
        FeatureMap.fit({k: v for k, v in frames().items() if k != "robot0_gripper_qpos"})
    fm = FeatureMap.fit(frames(), task="lift")
    bad = frames()
    bad["robot0_eef_pos"] = bad["robot0_eef_pos"][:, :2]
    with pytest.raises(ValueError, match="robot0_eef_pos"):
        fm.frame(bad)


def test_action_windows_pad_the_end():
    a = np.arange(8.0).reshape(4, 2)
    w = action_windows(a, 3)
    assert w.shape == (4, 6)
    np.testing.assert_array_equal(w[3], [6, 7, 6, 7, 6, 7])
