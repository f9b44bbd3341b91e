"""Shared builders for the data tests: small, real HDF5 files written into tmp_path."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sahorizon.data.hdf5 import Episode

LIFT_ENV_ARGS = {
    "env_name": "Lift",
    "env_version": "1.5.2",
    "type": 1,
    "env_kwargs": {"control_freq": 20, "robots": ["Panda"]},
}

# robomimic v0.x PH low_dim: delta OSC_POSE controller as robosuite 1.2 serialised it.
ROBOMIMIC_LIFT_ENV_ARGS = {
    "env_name": "Lift",
    "type": 1,
    "env_kwargs": {
        "has_renderer": False,
        "has_offscreen_renderer": False,
        "ignore_done": True,
        "use_object_obs": True,
        "use_camera_obs": False,
        "control_freq": 20,
        "controller_configs": {
            "type": "OSC_POSE",
            "input_max": 1,
            "input_min": -1,
            "output_max": [0.05, 0.05, 0.05, 0.5, 0.5, 0.5],
            "output_min": [-0.05, -0.05, -0.05, -0.5, -0.5, -0.5],
            "kp": 150,
            "damping": 1,
            "impedance_mode": "fixed",
            "kp_limits": [0, 300],
            "damping_limits": [0, 10],
            "position_limits": None,
            "orientation_limits": None,
            "uncouple_pos_ori": True,
            "control_delta": True,
            "interpolation": None,
            "ramp_ratio": 0.2,
        },
        "robots": ["Panda"],
        "camera_depths": False,
        "camera_heights": 84,
        "camera_widths": 84,
        "reward_shaping": False,
    },
}

LOW_DIM_WIDTHS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}


def make_episode(length: int, seed: int = 0, next_obs: bool = False, **attrs) -> Episode:
    """Random but reproducible Lift-shaped episode."""
    rng = np.random.default_rng(seed)
    obs = {k: rng.normal(size=(length, d)) for k, d in LOW_DIM_WIDTHS.items()}
    nxt = {k: rng.normal(size=(length, d)) for k, d in LOW_DIM_WIDTHS.items()} if next_obs else None
    dones = np.zeros(length, dtype=np.int64)
    dones[-1] = 1
    return Episode(
        obs=obs,
        actions=rng.uniform(-1, 1, size=(length, 7)),
        states=rng.normal(size=(length, 32)),
        rewards=rng.uniform(size=length),
        dones=dones,
        next_obs=nxt,
        attrs=dict(attrs),
    )


def write_robomimic_lift(path, lengths=(12, 9, 15, 11, 10)) -> dict[str, np.ndarray]:
    """A file in robomimic's published PH low_dim layout, written with raw h5py only.

    Returns the actions per demo so tests can compare values.
    """
    import h5py

    keys = {
        "object": 10,
        "robot0_eef_pos": 3,
        "robot0_eef_quat": 4,
        "robot0_eef_vel_ang": 3,
        "robot0_eef_vel_lin": 3,
        "robot0_gripper_qpos": 2,
        "robot0_gripper_qvel": 2,
        "robot0_joint_pos": 7,
        "robot0_joint_pos_cos": 7,
        "robot0_joint_pos_sin": 7,
        "robot0_joint_vel": 7,
    }
    rng = np.random.default_rng(123)
    actions = {}
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for i, t in enumerate(lengths):
            g = data.create_group(f"demo_{i}")
            g.attrs["num_samples"] = t
            g.attrs["model_file"] = "<mujoco model=\"base\"><worldbody/></mujoco>"
            frames = {k: rng.normal(size=(t + 1, d)) for k, d in keys.items()}
            for k, v in frames.items():
                g.create_dataset(f"obs/{k}", data=v[:-1])
                g.create_dataset(f"next_obs/{k}", data=v[1:])
            actions[f"demo_{i}"] = np.clip(rng.normal(scale=0.3, size=(t, 7)), -1, 1)
            g.create_dataset("actions", data=actions[f"demo_{i}"])
            g.create_dataset("states", data=rng.normal(size=(t, 32)))
            g.create_dataset("rewards", data=np.r_[np.zeros(t - 1), 1.0])
            g.create_dataset("dones", data=np.r_[np.zeros(t - 1, dtype=np.int64), 1])
        data.attrs["total"] = int(sum(lengths))
        data.attrs["env_args"] = json.dumps(ROBOMIMIC_LIFT_ENV_ARGS)
        names = [f"demo_{i}" for i in range(len(lengths))]
        f.create_dataset("mask/train", data=np.array(names[:-1], dtype="S"))
        f.create_dataset("mask/valid", data=np.array(names[-1:], dtype="S"))
        f.create_dataset("mask/20_percent", data=np.array(names[:1], dtype="S"))
    return actions


@pytest.fixture
def lift_env_args() -> dict:
    return json.loads(json.dumps(LIFT_ENV_ARGS))


@pytest.fixture
def episode_factory():
    """``episode_factory(length, seed=0, next_obs=False, **attrs) -> Episode``."""
    return make_episode


@pytest.fixture
def robomimic_lift(tmp_path):
    """``(path, actions per demo, env_args)`` of a robomimic PH-layout Lift file."""
    path = tmp_path / "lift_ph_low_dim.hdf5"
    actions = write_robomimic_lift(path)
    return path, actions, ROBOMIMIC_LIFT_ENV_ARGS
