"""Disturbance wrappers on the real robosuite Lift/Can scenes: the object moves exactly as configured."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sahorizon.envs.disturbance import DisturbanceConfig, DisturbedEnv
from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv


def _hover(env: DisturbedEnv, gripper: float = -1.0) -> np.ndarray:
    """An absolute action that holds the gripper where it is (the object is left alone by the arm)."""
    sim = env.env.raw.sim
    sid = env.env.raw.robots[0].eef_site_id["right"]
    rot = Rotation.from_matrix(np.array(sim.data.site_xmat[sid]).reshape(3, 3))
    return np.concatenate([env.gripper_position(), rot.as_rotvec(), [gripper]])


@pytest.fixture(scope="module")
def lift_env():
    env = RobosuiteEnv(EnvConfig("lift"))
    yield env
    env.close()


def _hold_still(env: DisturbedEnv, gripper: float = -1.0, steps: int = 40):
    """Reset, then hold the arm still for ``steps``; returns the object position per step."""
    env.reset(7)
    positions = [env.object_position()]
    for _ in range(steps):
        env.step(_hover(env, gripper))
        positions.append(env.object_position())
    return np.array(positions)


def test_none_is_the_plain_env(lift_env):
    env = DisturbedEnv(lift_env, DisturbanceConfig("none"))
    pos = _hold_still(env)
    assert np.allclose(pos[0, :2], pos[-1, :2], atol=1e-4)
    assert env.episode_record()["moved_steps"] == 0


def test_moving_slides_at_speed_along_the_projected_gripper_x_axis(lift_env):
    cfg = DisturbanceConfig("moving", trigger_distance=0.25, speed=0.04, seed=3)
    env = DisturbedEnv(lift_env, cfg)
    env.reset(7)
    before = env.object_position()
    direction = env.push_direction()
    assert abs(direction[2]) == 0 and np.isclose(np.linalg.norm(direction), 1.0)
    state = env.get_state()
    env.step(_hover(env))
    rec = env.episode_record()
    assert rec["moved_steps"] == 1 and rec["trigger_step"] == 1
    # exactly speed / 20 Hz along the direction, on top of what physics did in that step
    lift_env.set_state(state)
    lift_env.step(_hover(env))
    undisturbed = env.object_position()
    env.reset(7)
    env.step(_hover(env))
    np.testing.assert_allclose(env.object_position() - undisturbed, 0.04 / 20 * direction, atol=1e-9)
    assert np.linalg.norm(before[:2] - env.object_position()[:2]) > 1e-3
    # the record carries every parameter
    assert {k: rec[k] for k in cfg.to_dict()} == cfg.to_dict()


def test_moving_stops_when_the_gripper_closes(lift_env):
    env = DisturbedEnv(lift_env, DisturbanceConfig("moving", trigger_distance=0.25, speed=0.04))
    env.reset(7)
    env.step(_hover(env, gripper=1.0))
    assert env.episode_record()["moved_steps"] == 0


def test_moving_waits_for_the_trigger_distance(lift_env):
    env = DisturbedEnv(lift_env, DisturbanceConfig("moving", trigger_distance=0.01, speed=0.04))
    env.reset(7)
    for _ in range(5):
        env.step(_hover(env))
    assert env.episode_record()["moved_steps"] == 0


def test_jumping_triggers_once_by_magnitude(lift_env):
    env = DisturbedEnv(lift_env, DisturbanceConfig("jumping", trigger_distance=0.25, magnitude=0.03, seed=1))
    env.reset(11)
    start = env.object_position()
    direction = env.push_direction()
    env.step(_hover(env))
    jumped = env.object_position()
    np.testing.assert_allclose((jumped - start)[:2], 0.03 * direction[:2], atol=3e-3)
    for _ in range(10):
        env.step(_hover(env))
    rec = env.episode_record()
    assert rec["moved_steps"] == 1 and rec["trigger_step"] == 1
    np.testing.assert_allclose(rec["displacement"], 0.03 * direction, atol=1e-5)
    env.reset(11)  # a new episode may jump again
    env.step(_hover(env))
    assert env.episode_record()["moved_steps"] == 1


def test_sign_is_per_episode_and_reproducible(lift_env):
    env = DisturbedEnv(lift_env, DisturbanceConfig("jumping", seed=0))
    signs = []
    for seed in range(12):
        env.reset(seed)
        signs.append(env.episode_record()["sign"])
    env.reset(3)
    assert env.episode_record()["sign"] == signs[3]
    assert set(signs) == {-1.0, 1.0}


def _first_step_jump(task: str, trigger_distance: float, watch: tuple[str, ...] = ()) -> tuple[float, dict]:
    """A 2 cm jump on the first step of a real ``task`` scene (seed 0): how far (xy, m) the object's
    move is from 0.02 m along the push direction, and how far (xy) each joint in ``watch`` moved."""
    env = RobosuiteEnv(EnvConfig(task))
    try:
        d = DisturbedEnv(env, DisturbanceConfig("jumping", trigger_distance=trigger_distance, magnitude=0.02))
        d.reset(0)
        start = d.object_position()
        before = {j: env.raw.sim.data.get_joint_qpos(j)[:2].copy() for j in watch}
        d.step(_hover(d))
        error = float(np.linalg.norm((d.object_position() - start)[:2] - 0.02 * d.push_direction()[:2]))
        return error, {j: float(np.linalg.norm(env.raw.sim.data.get_joint_qpos(j)[:2] - before[j])) for j in watch}
    finally:
        env.close()


def test_tool_hang_moves_the_tool():
    error, moved = _first_step_jump("tool_hang", 2.0, ("frame_joint0",))
    assert error < 3e-3
    assert moved["frame_joint0"] < 1e-3  # the tool only


def test_can_object_and_bad_config():
    error, _ = _first_step_jump("can", 1.0)
    assert error < 3e-3
    with pytest.raises(ValueError, match="kind"):
        DisturbanceConfig("shaking")
    with pytest.raises(ValueError, match="speed"):
        DisturbanceConfig("moving", speed=-1)
    with pytest.raises(ValueError, match="unknown disturbance settings"):
        DisturbanceConfig.from_dict({"kind": "moving", "sped": 1})
