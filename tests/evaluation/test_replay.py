"""Offline replay of the SA rule along (synthetic) demos."""

import numpy as np
import pytest

from sahorizon.evaluation.replay import label_windows, replay, replay_schedule


def _demo(length=120, grasp=60):
    actions = np.zeros((length, 7))
    actions[grasp:, -1] = 1.0  # gripper closes at `grasp`
    return actions


def test_label_windows_are_the_labels_ahead():
    att = np.arange(5.0)
    w = label_windows(att, 3)
    assert w.shape == (5, 3)
    np.testing.assert_array_equal(w[0], [0, 1, 2])
    np.testing.assert_array_equal(w[-1], [4, 4, 4])  # the last value repeated past the end


def test_schedule_tiles_the_demo():
    forecasts = label_windows(np.ones(50), 8)
    schedule = replay_schedule(forecasts, c_att=3.5)  # rate 1: T_a = 4
    assert [t for t, _ in schedule] == list(range(0, 50, 4))
    assert all(t_a == 4 for _, t_a in schedule)


def test_attention_before_the_grasp_shortens_chunks_there():
    att = np.ones(120)
    att[45:62] = 100.0  # high SA just before and at the grasp
    result = replay({"demo_0": label_windows(att, 32)}, {"demo_0": _demo()}, target_avg_horizon=8)
    assert result.converged and abs(result.mean_exec_horizon - 8) <= 0.5
    assert result.before["grasp"] < result.elsewhere
    flat = replay({"demo_0": label_windows(np.ones(120), 32)}, {"demo_0": _demo()}, target_avg_horizon=8)
    assert flat.before["grasp"] == pytest.approx(flat.elsewhere, abs=1.0)
    assert "before a grasp" in "\n".join(result.lines())
