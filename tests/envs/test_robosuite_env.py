import numpy as np
import pytest

from sahorizon.envs.robosuite_env import EnvConfig
from sahorizon.tasks import LOW_DIM_KEYS, TASKS


def _hold_actions(obs, n, seed=0):
    rng = np.random.default_rng(seed)
    base = np.r_[obs["robot0_eef_pos"], np.pi, 0.0, 0.0, -1.0]
    return [base + np.r_[rng.normal(0, 0.01, 3), 0, 0, 0, 0] for _ in range(n)]


@pytest.mark.parametrize("task", list(TASKS))
def test_low_dim_observations_have_robomimic_keys_and_widths(make_env, task):
    obs = make_env(task).reset(0)
    for key in LOW_DIM_KEYS:
        assert key in obs
    assert obs["object"].shape == (TASKS[task].object_dim,)
    assert obs["robot0_eef_quat"].shape == (4,) and obs["robot0_gripper_qpos"].shape == (2,)


def test_square_observes_its_handle_beside_robomimic_keys(make_env):
    env = make_env("square")
    gaps = []
    for seed in (0, 3):
        obs = env.reset(seed)
        handle = obs["SquareNut_handle_pos"]
        sim = env.raw.sim
        np.testing.assert_array_equal(handle, sim.data.site_xpos[sim.model.site_name2id("SquareNut_handle_site")])
        gaps.append(np.linalg.norm(handle - obs["object"][:3]))  # the nut's centre comes first
    # a fixed point of the nut: the same distance from its centre wherever the nut was placed
    assert gaps[0] > 0.03 and gaps[0] == pytest.approx(gaps[1], abs=1e-6)
    assert TASKS["square"].extra_keys == ("SquareNut_handle_pos",) and TASKS["lift"].extra_keys == ()


@pytest.mark.parametrize("task", ["lift", "square"])
def test_same_seed_same_rollout(make_env, task):
    env = make_env(task)
    runs = []
    for _ in range(2):
        obs = env.reset(7)
        first = {k: v.copy() for k, v in obs.items()}
        for a in _hold_actions(obs, 10):
            last = env.step(a).obs
        runs.append((first, last, env.get_state()))
    for k in LOW_DIM_KEYS:
        np.testing.assert_array_equal(runs[0][0][k], runs[1][0][k])
        np.testing.assert_array_equal(runs[0][1][k], runs[1][1][k])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


def test_different_seeds_place_the_object_differently(make_env):
    env = make_env("lift")
    assert not np.allclose(env.reset(1)["object"][:3], env.reset(2)["object"][:3])


def test_set_state_of_get_state_is_exact_and_refreshes_relative_obs(make_env):
    env = make_env("can")
    obs = env.reset(3)
    state = env.get_state()
    for a in _hold_actions(obs, 15):
        env.step(a)
    restored = env.set_state(state)
    np.testing.assert_array_equal(env.get_state(), state)
    # the eef-relative part of `object` must match the fresh reset, not the moved arm
    np.testing.assert_allclose(restored["object"], obs["object"], atol=1e-9)


def test_absolute_action_holds_the_pose(make_env):
    env = make_env("lift")
    obs = env.reset(0)
    from scipy.spatial.transform import Rotation

    hold = np.r_[obs["robot0_eef_pos"], Rotation.from_quat(obs["robot0_eef_quat_site"]).as_rotvec(), -1.0]
    for _ in range(20):
        out = env.step(hold)
    assert np.linalg.norm(out.obs["robot0_eef_pos"] - obs["robot0_eef_pos"]) < 2e-3


def test_bad_inputs_are_refused(make_env):
    env = make_env("lift")
    env.reset(0)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.r_[np.zeros(6), np.nan])
    with pytest.raises(ValueError, match="state must have shape"):
        env.set_state(np.zeros(3))
    with pytest.raises(KeyError):
        EnvConfig("stack")


def test_episode_ends_at_the_task_limit(make_env):
    env = make_env("lift")
    obs = env.reset(0)
    assert env.max_steps == 400
    env._steps = env.max_steps - 1  # fast-forward the counter; the limit logic is what is tested
    assert env.step(_hold_actions(obs, 1)[0]).done


def test_env_args_are_json_in_robomimic_shape(make_env):
    import json

    args = make_env("square").env_args()
    assert json.loads(json.dumps(args)) == args
    assert args["env_name"] == "NutAssemblySquare" and args["type"] == 1
    assert args["env_kwargs"]["controller_configs"]["body_parts"]["right"]["input_type"] == "absolute"
    from sahorizon.envs.robosuite_env import task_env_args

    assert task_env_args(EnvConfig("square")) == args  # what writers record without an env of their own
    delta = task_env_args(EnvConfig("square", actions="delta"))["env_kwargs"]["controller_configs"]
    assert delta["body_parts"]["right"]["input_type"] == "delta"


def test_reset_does_not_depend_on_history_or_instance(make_env):
    """Parallel collection relies on this: a seed gives one episode in any process."""
    from sahorizon.envs.robosuite_env import RobosuiteEnv

    used = make_env("lift")
    obs = used.reset(2)
    for a in _hold_actions(obs, 30):
        used.step(a)
    fresh = RobosuiteEnv(EnvConfig("lift"))
    try:
        np.testing.assert_array_equal(fresh.reset(4)["object"], used.reset(4)["object"])
        np.testing.assert_array_equal(fresh.get_state(), used.get_state())
    finally:
        fresh.close()


def test_each_camera_is_rendered_once_per_observation_at_its_state() -> None:
    """The frames are robosuite's render of the state returned (flipped, row 0 the top), made once
    per camera per step or set_state, not in every refresh of robosuite's observables."""
    from sahorizon.envs.robosuite_env import RobosuiteEnv

    cams = ("agentview", "robot0_eye_in_hand")
    env = RobosuiteEnv(EnvConfig("lift", cameras=cams, image_size=32))
    try:
        sim = env.raw.sim
        render, calls = sim.render, []

        def counting(*args, **kwargs):
            calls.append(kwargs.get("camera_name"))
            return render(*args, **kwargs)

        sim.render = counting
        obs = env.reset(seed=3)
        for action in _hold_actions(obs, 3):
            obs = env.step(action).obs
        assert calls == list(cams) * 4  # reset + 3 steps, one render per camera each
        for cam in cams:
            again = render(camera_name=cam, width=32, height=32)[::-1]
            np.testing.assert_array_equal(obs[f"{cam}_image"], again)
            assert obs[f"{cam}_image"].shape == (32, 32, 3) and obs[f"{cam}_image"].dtype == np.uint8
        calls.clear()
        back = env.set_state(env.get_state())
        assert calls == list(cams)
        for cam in cams:  # (not the step's frames: those show the kinematics of the last substep)
            np.testing.assert_array_equal(back[f"{cam}_image"], render(camera_name=cam, width=32, height=32)[::-1])
    finally:
        env.close()


@pytest.mark.parametrize("task", ["lift", "can"])
def test_skipping_the_substeps_observable_refreshes_changes_no_observation(make_env, task):
    """robosuite's own per-substep refresh, put back, gives the same observations and states."""
    from sahorizon.envs.robosuite_env import RobosuiteEnv

    skipped = make_env(task)
    full = RobosuiteEnv(EnvConfig(task))
    try:
        refresh = type(full.raw)._update_observables.__get__(full.raw)  # robosuite's, unwrapped
        calls = []

        def counted(force=False):
            calls.append(force)
            refresh(force=force)

        full.raw._update_observables = counted
        a, b = skipped.reset(5), full.reset(5)
        pairs = [(a, b)]
        for action in _hold_actions(a, 8, seed=1):
            pairs.append((skipped.step(action).obs, full.step(action).obs))
        for a, b in pairs:
            assert a.keys() == b.keys()
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        assert calls.count(False) == 8 * 25  # the refreshes skipped: one per physics substep
        np.testing.assert_array_equal(skipped.get_state(), full.get_state())
    finally:
        full.close()


def test_an_interrupt_inside_the_numba_controller_comes_out_as_an_interrupt():
    """SIGALRMs raising KeyboardInterrupt at random moments of stepping: about one in ten lands in the
    numba-compiled OSC controller, which turns it into a SystemError without the pass-through."""
    import signal

    from sahorizon.envs.robosuite_env import RobosuiteEnv

    env = RobosuiteEnv(EnvConfig("lift"))
    obs = env.reset(0)
    action = _hold_actions(obs, 1)[0]
    for _ in range(3):  # numba compiles (or loads its cache) at the first step: not interrupted here
        env.step(action)

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    rng, kinds = np.random.default_rng(0), []
    try:
        for _ in range(150):
            signal.setitimer(signal.ITIMER_REAL, rng.uniform(0.0005, 0.01))
            try:
                while True:
                    env.step(action)
            except BaseException as error:  # noqa: BLE001 (the kind is what is tested)
                signal.setitimer(signal.ITIMER_REAL, 0)
                kinds.append(type(error).__name__)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        env.close()
    assert set(kinds) == {"KeyboardInterrupt"}, sorted(set(kinds))
