"""C_att bisection on synthetic forecasts with a known answer."""

import numpy as np
import pytest

from sahorizon.evaluation.calibrate import CalibrationConfig, bisect_c_att
from sahorizon.horizon import sa_horizon


def _measure(profiles):
    """Mean T_a of eq. 21 over fixed forecast profiles: the open-loop analogue of calibration episodes."""
    def measure(c_att):
        horizons = [sa_horizon(p, c_att) for p in profiles]
        return float(np.mean(horizons)), horizons, None
    return measure


def test_constant_forecast_has_a_known_threshold():
    # Att = 4 everywhere, γ = 0.5: rate 2 per step, T_a = floor(C / 2) + 1, so T_a = 16 iff C in [30, 32)
    cal, _ = bisect_c_att(_measure([np.full(32, 4.0)]), CalibrationConfig(16, tolerance=0.5))
    assert cal.converged and 30 <= cal.c_att < 32 and cal.mean_exec_horizon == 16
    assert cal.horizons == [16]


@pytest.mark.parametrize("target", [2.0, 8.0, 16.0, 24.0])
def test_mixed_forecasts_reach_any_target(target):
    rng = np.random.default_rng(0)
    profiles = [np.exp(rng.normal(0, 2, size=32)) for _ in range(50)]
    cal, _ = bisect_c_att(_measure(profiles), CalibrationConfig(target, tolerance=0.5, initial_c_att=1e-3))
    assert cal.converged and abs(cal.mean_exec_horizon - target) <= 0.5
    assert len(cal.history) <= 16
    # the history brackets the answer: tries below and above the target were made (or hit at once)
    means = [m for _, m in cal.history]
    assert len(means) == 1 or (min(means) < target + 0.5 and max(means) > target - 0.5)


def test_unreachable_target_keeps_the_closest_try():
    # T_H = 8 cannot average 16: the result says so instead of pretending
    cal, _ = bisect_c_att(_measure([np.ones(8)]), CalibrationConfig(16, tolerance=0.5, max_iterations=6))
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

    cal, _ = bisect_c_att(measure, CalibrationConfig(16), propose=lambda _: 31.0)
    assert cal.converged and seen == [1.0, 31.0]
    seen.clear()
    cal, _ = bisect_c_att(measure, CalibrationConfig(16), propose=lambda _: -5.0)  # outside the bracket
    assert cal.converged and seen[:3] == [1.0, 4.0, 16.0]


def test_offline_proposal_from_logged_forecasts():
    from sahorizon.evaluation.calibrate import offline_c_att
    from sahorizon.evaluation.jobs import EpisodeSpec

    spec = EpisodeSpec("lift", "ckpt", "sa", forecaster="f", c_att=1.0)
    rows = [{"chunks": [{"info": {"forecast": [4.0] * 32}, "exec_horizon": 1}]}]
    assert 30 <= offline_c_att(rows, spec, 16) < 32
    assert offline_c_att([{"chunks": []}], spec, 16) is None
