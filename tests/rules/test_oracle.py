"""The oracle and near_far rules: short chunks in the contact zone, a far chunk cut where its plan enters."""

from __future__ import annotations

import numpy as np
import pytest

from sahorizon.rules import NearFarSpec, OracleSpec


def _history(eef, obj, opening=0.079):
    return {"robot0_eef_pos": np.array([[9.0, 9.0, 9.0], eef]), "object": np.r_[obj, np.zeros(7)][None].repeat(2, 0),
            "robot0_gripper_qpos": np.array([[0.04, -0.04], [opening / 2, -opening / 2]])}


def _far_plan():
    chunk = np.zeros((32, 7))
    chunk[:, 0] = 1.0  # the plan stays far from the object at the origin
    return chunk


def test_near_the_object_the_chunk_is_short_elsewhere_long():
    rule = NearFarSpec(2, 32.0, radius=0.1).build()
    assert rule.decide(_far_plan(), _history([0.05, 0, 0], [0, 0, 0])).exec_horizon == 2  # the newest frame counts
    far = rule.decide(_far_plan(), _history([0.5, 0, 0], [0, 0, 0]))
    assert far.exec_horizon == 32 and far.info["distance"] == 0.5 and far.info["in_zone"] is False


def test_the_oracles_zone_ends_once_the_gripper_holds_the_object():
    rule = OracleSpec(2.0, radius=0.1).build()
    assert rule.decide(_far_plan(), _history([0.01, 0, 0], [0, 0, 0])).exec_horizon == 2
    assert rule.decide(_far_plan(), _history([0.01, 0, 0], [0, 0, 0], opening=0.04)).exec_horizon == 32
    assert OracleSpec(2.0, radius=0.1, open_only=False).build().decide(
        _far_plan(), _history([0.01, 0, 0], [0, 0, 0], opening=0.04)).exec_horizon == 2


def test_lookahead_cuts_a_far_chunk_where_its_plan_enters_the_radius():
    chunk = np.zeros((32, 7))
    chunk[:, 0] = np.linspace(0.5, 0.0, 32)  # approaches the object: inside 0.1 m from step 26 on
    history = _history([0.5, 0, 0], [0, 0, 0])
    entry = int(np.flatnonzero(chunk[:, 0] < 0.1)[0])
    assert OracleSpec(2.0, radius=0.1).build().decide(chunk, history).exec_horizon == entry
    assert OracleSpec(2.0, radius=0.1, lookahead=False).build().decide(chunk, history).exec_horizon == 32
    assert NearFarSpec(2, 8.0, radius=0.1, lookahead=True).build().decide(chunk, history).exec_horizon == 8


def test_with_plan_gripper_the_lookahead_reads_the_plans_gripper_not_the_fingers_now():
    """At reset the Panda's fingers are half closed (0.04 m): the fingers-now test skipped the lookahead
    of every first chunk, which then carried the hand blind to the object; the plan's own gripper
    command (open: <= 0) says whether it still approaches."""
    chunk = np.zeros((32, 7))
    chunk[:, 0] = np.linspace(0.5, 0.0, 32)  # inside 0.1 m from step 26 on
    chunk[:, 6] = -1.0  # planned open throughout
    entry = int(np.flatnonzero(chunk[:, 0] < 0.1)[0])
    at_reset = _history([0.5, 0, 0], [0, 0, 0], opening=0.04)
    assert OracleSpec(2.0, radius=0.1).build().decide(chunk, at_reset).exec_horizon == 32  # the old reading
    with_plan = OracleSpec(2.0, radius=0.1, plan_gripper=True).build()
    assert with_plan.decide(chunk, at_reset).exec_horizon == entry
    chunk[entry - 4:, 6] = 1.0  # the plan closes before it enters: a carrying plan is not cut
    assert with_plan.decide(chunk, at_reset).exec_horizon == 32


def test_the_near_horizon_is_calibrated_and_proposed_offline():
    spec = OracleSpec(4.0, radius=0.1)
    assert spec.calibration == "threshold" and spec.threshold == 4.0
    assert spec.with_threshold(10.0) == OracleSpec(10.0, radius=0.1)
    infos = [{"in_zone": True, "pred_horizon": 32}, {"in_zone": False, "pred_horizon": 32, "enters": None}]
    assert abs(spec.propose_threshold(infos, target=20.0) - 8.0) < 0.5  # (near + 32) / 2 = 20
    with pytest.raises(TypeError, match="no threshold"):
        NearFarSpec().with_threshold(3.0)
    with pytest.raises(KeyError, match="robot0_eef_pos"):
        spec.build().decide(np.zeros((32, 7)), {"object": np.zeros((2, 10))})


def test_a_fractional_near_horizon_is_dithered_so_the_mean_grows_smoothly():
    rng = np.random.default_rng(0)
    history = _history([0.01, 0, 0], [0, 0, 0])
    rule = OracleSpec(2.3, radius=0.1).build(seed=5)
    got = [rule.decide(rng.normal(size=(32, 7)), history).exec_horizon for _ in range(400)]
    assert set(got) == {2, 3} and abs(np.mean(got) - 2.3) < 0.08
    chunk = rng.normal(size=(32, 7))
    assert rule.decide(chunk, history) == rule.decide(chunk, history)  # stateless: same chunk, same draw
    assert OracleSpec(2.0, radius=0.1).build().decide(chunk, history).info["draw"] == 0.0
