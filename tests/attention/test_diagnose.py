import numpy as np
import pytest

from sahorizon.attention.diagnose import gripper_events, label_agreement


def _actions(length: int, close_at: int) -> np.ndarray:
    a = np.zeros((length, 7))
    a[:, -1] = -1.0
    a[close_at:, -1] = 1.0
    return a


def test_gripper_events_marks_the_grasp():
    assert gripper_events(_actions(30, 12)) == [(12, "grasp")]


def test_label_agreement_ranks_and_grasp_ratio():
    rng = np.random.default_rng(0)
    actions = {"demo_0": _actions(40, 20), "demo_1": _actions(50, 25)}
    state = {d: rng.uniform(1, 2, len(a)) for d, a in actions.items()}
    for d, a in actions.items():  # SA 10x higher within 2 steps of the grasp
        t = int(np.flatnonzero(a[:, -1] > 0)[0])
        state[d][t - 2: t + 3] *= 10
    latent = {d: 3 * v + 1 for d, v in state.items()}  # same ranks, other scale
    flipped = {d: -v for d, v in state.items()}
    summary, rows = label_agreement({"state": state, "latent": latent, "flipped": flipped}, actions, radius=2)
    assert summary["spearman state~latent"] == pytest.approx(1.0)
    assert summary["spearman state~flipped"] == pytest.approx(-1.0)
    assert summary["near_grasp_ratio state"] > 5
    assert [r["demo"] for r in rows] == ["demo_0", "demo_1"]
    assert rows[0]["grasp_steps"] == 5 and summary["steps"] == 90


def test_label_agreement_names_a_wrong_length():
    actions = {"demo_0": _actions(10, 5)}
    with pytest.raises(ValueError, match=r"'latent', demo_0: labels of shape \(9,\), the demo has 10 steps"):
        label_agreement({"state": {"demo_0": np.ones(10)}, "latent": {"demo_0": np.ones(9)}}, actions)
    with pytest.raises(KeyError, match="no labels for demo_0"):
        label_agreement({"state": {"demo_0": np.ones(10)}, "latent": {}}, actions)
