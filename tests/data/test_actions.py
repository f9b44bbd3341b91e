"""Action conventions: the delta <-> absolute map against robosuite's own controller, what env_args
declare in robosuite 1.2-1.5 forms, detection on real recorded files, and the refusal to train."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from sahorizon.data.actions import (
    ABSOLUTE,
    DELTA,
    UNKNOWN,
    DeltaScale,
    absolute_to_delta,
    convention,
    declared,
    delta_to_absolute,
    require_absolute,
)
from sahorizon.data.hdf5 import DemoFileError
from sahorizon.data.rotation import axis_angle_to_matrix
from tests.data.conftest import ROBOMIMIC_LIFT_ENV_ARGS


def _random_rotations(rng, n):
    return axis_angle_to_matrix(rng.normal(size=(n, 3)))


@pytest.mark.parametrize("frame", ["world", "base"])
def test_delta_and_absolute_invert_each_other(frame):
    rng = np.random.default_rng(0)
    n = 50
    pos, rot = rng.normal(size=(n, 3)), _random_rotations(rng, n)
    base = axis_angle_to_matrix(np.array([0.0, 0.0, 0.7]))
    scale = DeltaScale(ref_frame=frame)
    delta = np.concatenate([rng.uniform(-1, 1, size=(n, 6)), rng.choice([-1.0, 1.0], size=(n, 1))], axis=1)
    absolute = delta_to_absolute(delta, pos, rot, scale, base)
    np.testing.assert_allclose(absolute_to_delta(absolute, pos, rot, scale, base), delta, atol=1e-9)
    np.testing.assert_array_equal(absolute[:, 6], delta[:, 6])
    step = 0.05 * delta[:, :3] if frame == "world" else 0.05 * delta[:, :3] @ base.T
    np.testing.assert_allclose(absolute[:, :3] - pos, step, atol=1e-12)


def test_absolute_to_delta_clips_far_targets():
    pos, rot = np.zeros((1, 3)), np.eye(3)[None]
    far = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]])
    np.testing.assert_allclose(absolute_to_delta(far, pos, rot, DeltaScale())[0, :3], [1.0, 0.0, 0.0])


def test_scale_is_robosuites_and_the_goal_is_its_controllers():
    """The scaling and the goal equal those of robosuite's own delta OSC, in a real env."""
    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv

    env = RobosuiteEnv(EnvConfig("lift", actions="delta"))
    try:
        env.reset(3)
        controller = env.raw.robots[0].part_controllers["right"]
        scale = declared(env.env_args()).scale
        assert scale.ref_frame == "base"
        rng = np.random.default_rng(1)
        raw = rng.uniform(-1.5, 1.5, size=(20, 6))  # beyond the input range too: both clip
        np.testing.assert_allclose(scale.scale(raw), np.stack([controller.scale_action(a) for a in raw]), atol=1e-12)
        delta = np.concatenate([rng.uniform(-1, 1, size=6), [1.0]])
        pos, rot = env.eef_site_pose()
        ours = delta_to_absolute(delta[None], pos[None], rot[None], scale, env.base_rotation())[0]
        controller.set_goal(delta[:6])  # robosuite's goal in its base frame
        base_pos, base_rot = controller.origin_pos, controller.origin_ori
        np.testing.assert_allclose(ours[:3], base_pos + base_rot @ controller.goal_pos, atol=1e-9)
        np.testing.assert_allclose(axis_angle_to_matrix(ours[3:6]), base_rot @ controller.goal_ori, atol=1e-6)  # its float32 steps
    finally:
        env.close()


def test_declared_reads_every_controller_form():
    old = declared(ROBOMIMIC_LIFT_ENV_ARGS)  # robosuite 1.2-1.4 flat OSC_POSE
    assert (old.kind, old.scale.ref_frame) == (DELTA, "world")
    assert old.scale.output_max == (0.05, 0.05, 0.05, 0.5, 0.5, 0.5)
    flat_abs = json.loads(json.dumps(ROBOMIMIC_LIFT_ENV_ARGS))
    flat_abs["env_kwargs"]["controller_configs"]["control_delta"] = False
    assert declared(flat_abs).kind == ABSOLUTE
    composite = {"env_kwargs": {"controller_configs": {"type": "BASIC", "body_parts": {"right": {
        "type": "OSC_POSE", "input_type": "delta", "output_max": [0.1] * 3 + [1.0] * 3,
        "output_min": [-0.1] * 3 + [-1.0] * 3}}}}}
    d = declared(composite)
    assert (d.kind, d.scale.ref_frame, d.scale.output_max[0]) == (DELTA, "base", 0.1)
    assert declared({"env_name": "Lift"}).kind == UNKNOWN
    joint = {"env_kwargs": {"controller_configs": {"type": "JOINT_POSITION"}}}
    assert declared(joint).kind == UNKNOWN and "JOINT_POSITION" in declared(joint).source


def _relabel(src, dst, env_args):
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as f:
        f["data"].attrs["env_args"] = json.dumps(env_args)
    return dst


def test_detects_recorded_files(lift_demos, lift_delta_demos, tmp_path):
    assert convention(lift_demos).kind == ABSOLUTE
    found = convention(lift_delta_demos)
    assert (found.kind, found.declared.kind, found.measured.kind) == (DELTA, DELTA, DELTA)
    assert found.measured.delta_m < 0.03 < 0.3 < found.measured.absolute_m
    # no controller settings at all: the actions alone give it away, both ways
    bare = {"env_name": "Lift", "type": 1, "env_kwargs": {}}
    assert convention(_relabel(lift_delta_demos, tmp_path / "d.hdf5", bare)).kind == DELTA
    assert convention(_relabel(lift_demos, tmp_path / "a.hdf5", bare)).kind == ABSOLUTE
    # a file that says absolute but holds deltas is delta
    with h5py.File(lift_demos, "r") as f:
        ours = json.loads(f["data"].attrs["env_args"])
    lying = convention(_relabel(lift_delta_demos, tmp_path / "l.hdf5", ours))
    assert (lying.declared.kind, lying.kind) == (ABSOLUTE, DELTA)


def test_require_absolute_names_the_file_and_the_fix(lift_demos, lift_delta_demos):
    require_absolute(lift_demos)
    with pytest.raises(DemoFileError, match=rf"{lift_delta_demos}: holds delta OSC actions.*sahorizon data "
                                            rf"to-absolute {lift_delta_demos} OUT.hdf5"):
        require_absolute(lift_delta_demos)


def test_require_absolute_without_eef_path_reads_env_args(robomimic_lift, tmp_path):
    path, _, _ = robomimic_lift
    with h5py.File(path, "a") as f:
        for name in f["data"]:
            del f["data"][name]["obs"]["robot0_eef_pos"]
    with pytest.raises(DemoFileError, match="control_delta = true"):
        require_absolute(path)
