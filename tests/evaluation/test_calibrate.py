"""Threshold bisection on synthetic forecasts with a known answer (rules/threshold.py, used by calibration)."""

import numpy as np
import pytest

from sahorizon.evaluation.calibrate import CalibrationConfig
from sahorizon.horizon import sa_horizon
from sahorizon.rules.threshold import bisect_threshold


def _measure(profiles):
    """Mean T_a of eq. 21 over fixed forecast profiles: the open-loop analogue of calibration episodes."""
    def measure(c_att):
        horizons = [sa_horizon(p, c_att) for p in profiles]
        return float(np.mean(horizons)), horizons, None
    return measure


def test_constant_forecast_has_a_known_threshold():
    # Att = 4 everywhere, γ = 0.5: rate 2 per step, T_a = floor(C / 2) + 1, so T_a = 16 iff C in [30, 32)
    cal, _ = bisect_threshold(_measure([np.full(32, 4.0)]), 16, tolerance=0.5, max_iterations=16)
    assert cal.converged and 30 <= cal.threshold < 32 and cal.mean_exec_horizon == 16
    assert cal.horizons == [16]


@pytest.mark.parametrize("target", [2.0, 8.0, 16.0, 24.0])
def test_mixed_forecasts_reach_any_target(target):
    rng = np.random.default_rng(0)
    profiles = [np.exp(rng.normal(0, 2, size=32)) for _ in range(50)]
    cal, _ = bisect_threshold(_measure(profiles), target, tolerance=0.5, max_iterations=16, initial=1e-3)
    assert cal.converged and abs(cal.mean_exec_horizon - target) <= 0.5
    assert len(cal.history) <= 16
    # the history brackets the answer: tries below and above the target were made (or hit at once)
    means = [m for _, m in cal.history]
    assert len(means) == 1 or (min(means) < target + 0.5 and max(means) > target - 0.5)


def test_unreachable_target_keeps_the_closest_try():
    # T_H = 8 cannot average 16: the result says so instead of pretending
    cal, _ = bisect_threshold(_measure([np.ones(8)]), 16, tolerance=0.5, max_iterations=6)
    assert not cal.converged and cal.mean_exec_horizon == 8


def test_bad_config():
    with pytest.raises(ValueError):
        CalibrationConfig(16, tolerance=0)


def test_a_good_proposal_is_used_and_a_bad_one_ignored():
    profiles = [np.full(32, 4.0)]  # answer: C in [30, 32)
    seen = []

    def measure(c):
        seen.append(c)
        return _measure(profiles)(c)

    cal, _ = bisect_threshold(measure, 16, 0.5, 16, propose=lambda _: 31.0)
    assert cal.converged and seen == [1.0, 31.0]
    seen.clear()
    cal, _ = bisect_threshold(measure, 16, 0.5, 16, propose=lambda _: -5.0)  # outside the bracket
    assert cal.converged and seen[:3] == [1.0, 4.0, 16.0]


def test_only_rules_with_a_threshold_are_calibrated():
    from sahorizon.evaluation.calibrate import calibrate
    from sahorizon.evaluation.jobs import EpisodeSpec
    from sahorizon.rules import FixedSpec

    with pytest.raises(ValueError, match="no threshold"):
        calibrate(EpisodeSpec("lift", "ckpt", FixedSpec(4)), CalibrationConfig(4))


def test_a_target_below_the_rules_shortest_horizon_is_not_bisected_toward():
    from sahorizon.evaluation.calibrate import calibrate
    from sahorizon.evaluation.jobs import EpisodeSpec
    from sahorizon.rules import SASpec

    spec = EpisodeSpec("lift", "ckpt", SASpec("f", t_min=8))  # no episode runs: the answer is known
    result = calibrate(spec, CalibrationConfig(4, initial_c_att=1.0))
    assert not result.converged and result.mean_exec_horizon == 8 and result.history == []


def test_confirmation_seeds_follow_the_bisection_seeds():
    cfg = CalibrationConfig(16, episodes=20, confirm_episodes=60)
    assert cfg.seeds == range(300_000, 300_080)
    with pytest.raises(ValueError, match="confirm_episodes"):
        CalibrationConfig(16, confirm_episodes=-1)


def test_the_first_stage_aims_as_wide_as_its_fewer_seeds_allow():
    assert CalibrationConfig(16, tolerance=0.25, episodes=20, confirm_episodes=60).first_tolerance == pytest.approx(0.5)
    assert CalibrationConfig(16, tolerance=0.25, episodes=20).first_tolerance == 0.25  # no confirmation: the tolerance


def test_calibration_episodes_are_stored_and_a_rerun_resumes_from_them(tiny_sa_run, tmp_path):
    """Real Lift episodes with the tiny policy: every try's episodes go to the store as they finish, and a
    second calibration (an interrupted run resumed) reads them back instead of running them again."""
    from sahorizon.evaluation.calibrate import calibrate
    from sahorizon.evaluation.jobs import EpisodeSpec
    from sahorizon.evaluation.results import episode_log
    from sahorizon.rules import SASpec

    checkpoint, forecaster = tiny_sa_run
    spec = EpisodeSpec("lift", str(checkpoint), SASpec(str(forecaster)), max_steps=16)
    cfg = CalibrationConfig(4, tolerance=0.5, max_iterations=3, episodes=1, confirm_episodes=1)
    store = episode_log(tmp_path, "calibration_episodes.jsonl")
    first = calibrate(spec, cfg, store=store)
    written = store.path.read_text()
    tries = len(first.history)
    assert len(written.splitlines()) >= tries  # one episode per try at least, two once confirming
    again = calibrate(spec, cfg, store=store)
    assert store.path.read_text() == written  # nothing run twice
    assert again == first
