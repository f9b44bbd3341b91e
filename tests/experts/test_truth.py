import numpy as np
import pytest

from sahorizon.experts.base import TraceStep
from sahorizon.experts.truth import replay_trace, true_attention


def test_true_attention_is_the_gaussian_fisher_trace():
    trace = [TraceStep("contact", 1.0, 1.0, (0.01, 0.02, 0.04)), TraceStep("transit", 0.5, 0.5, (0.1, 0.1, 0.1)),
             TraceStep("hold", 1.0, 0.0, (0.01, 0.01, 0.01))]
    scale = np.array([0.1, 0.1, 0.2])
    att = true_attention(trace, scale)
    np.testing.assert_allclose(att, [(0.1 / 0.01) ** 2 + (0.1 / 0.02) ** 2 + (0.2 / 0.04) ** 2,
                                     2 * (0.05 / 0.1) ** 2 + (0.1 / 0.1) ** 2, 0.0])


def test_replay_matches_the_recorded_demo_and_refuses_others(make_env, lift_demos):
    from sahorizon.data.hdf5 import DemoFile

    env = make_env("lift")
    with DemoFile(lift_demos) as f:
        episode = f.load("demo_0")
    trace = replay_trace(env, episode)
    assert len(trace) == episode.length
    kinds = [s.kind for s in trace]
    assert "contact" in kinds and "hold" in kinds
    first_hold = kinds.index("hold")
    assert trace[first_hold].weight == 1.0  # closing on the cube: the command follows the cube
    assert trace[-1].weight == 0.0  # lifting: open loop
    episode.actions[5, 0] += 0.01
    with pytest.raises(ValueError, match="does not reproduce"):
        replay_trace(env, episode, "demo_0")
    episode.attrs.pop("seed")
    with pytest.raises(ValueError, match="no 'seed' attribute"):
        replay_trace(env, episode, "demo_0")
