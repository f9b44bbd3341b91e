import numpy as np
import pytest

from sahorizon.experts import EXPERTS, ExpertNoise, get_expert
from sahorizon.experts.base import Motion, Pose, top_down
from sahorizon.experts.rollout import run_expert

# Seeds here are test seeds only; the README's success rates come from benchmarks/expert_success.py.
CASES = [("lift", [0, 1, 2]), ("can", [0, 1]), ("square", [0, 2])]


@pytest.mark.slow
@pytest.mark.parametrize("task,seeds", CASES)
def test_expert_succeeds_and_records_a_consistent_episode(make_env, task, seeds):
    env = make_env(task)
    for seed in seeds:
        result = run_expert(env, get_expert(task), seed)
        assert result.success, f"{task} expert failed on seed {seed}"
        ep = result.episode
        assert ep.length == result.length < env.max_steps
        assert ep.actions.shape == (ep.length, 7) and ep.states.shape[0] == ep.length
        assert ep.dones[-1] == 1 and ep.dones[:-1].sum() == 0
        assert ep.attrs["seed"] == seed
        for key in env.spec.extra_keys:  # written beside robomimic's keys (Square's handle)
            assert ep.obs[key].shape == (ep.length, 3)


def test_expert_episode_is_reproducible(make_env):
    env = make_env("lift")
    a = run_expert(env, get_expert("lift"), 5).episode
    b = run_expert(env, get_expert("lift"), 5).episode
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.states, b.states)


def test_transit_varies_more_than_contact():
    """The PH-like modelling choice: loose in free space, tight near contact."""
    start, goal = Pose(np.zeros(3), top_down(0.0)), Pose(np.array([0.3, 0.0, 0.0]), top_down(0.0))

    def spread(kind):
        paths = []
        for s in range(20):
            m = Motion(np.random.default_rng(s), ExpertNoise(transit_speed=(0.3, 0.3), contact_speed=(0.3, 0.3)))
            acts = np.array(m.segment(start, goal, -1.0, kind))
            paths.append(acts[10, :3])  # mid-segment: 0.3 m at 0.3 m/s is 20 steps, then settling
        return np.std(np.array(paths), axis=0).max()

    assert spread("transit") > 10 * spread("contact")


def test_segment_ends_exactly_at_goal_with_min_jerk_profile():
    m = Motion(np.random.default_rng(0), ExpertNoise(contact_jitter_std=0.0))
    goal = Pose(np.array([0.1, 0.0, 0.0]), top_down(0.3))
    acts = np.array(m.segment(Pose(np.zeros(3), top_down(0.0)), goal, 1.0, "contact"))
    np.testing.assert_allclose(acts[-1], goal.action(1.0))
    steps = np.linalg.norm(np.diff(acts[:, :3], axis=0), axis=1)
    assert steps[0] < steps[len(steps) // 3]  # accelerates smoothly from rest


def test_noise_config_is_validated():
    with pytest.raises(ValueError, match="transit_speed"):
        ExpertNoise(transit_speed=(0.5, 0.1))
    with pytest.raises(ValueError, match="transit_pause_prob"):
        ExpertNoise(transit_pause_prob=1.5)


def test_unknown_expert_suggests_the_closest():
    with pytest.raises(KeyError, match="did you mean 'lift'"):
        get_expert("lfit")
    assert set(EXPERTS) >= {"lift", "can", "square"}
