"""The SA rule: eq. 21 on its own forecast; the offline threshold proposal from logged forecasts."""

import numpy as np
import pytest

from sahorizon.horizon import sa_horizon
from sahorizon.rules import SAHorizon, SASpec
from sahorizon.rules.sa import load_forecaster, offline_c_att

from .helpers import DIMS, T_H, make_forecaster


@pytest.fixture(scope="module")
def forecaster(tmp_path_factory):
    return load_forecaster(str(make_forecaster(tmp_path_factory.mktemp("f") / "f")))


def test_sa_rule_applies_eq21_to_its_forecast(forecaster):
    chunk = np.random.default_rng(2).normal(size=(T_H, 7))
    history = {k: np.ones((2, d)) for k, d in DIMS.items()}
    for c_att in (0.0, 1.0, 3.0, 1e9):
        rule = SAHorizon(forecaster, c_att=c_att)
        decision = rule.decide(chunk, history)
        forecast = np.asarray(decision.info["forecast"])
        assert forecast.shape == (T_H,) and np.all(forecast >= 0)
        assert decision.exec_horizon == sa_horizon(rule.forecast(chunk, history), c_att)
    assert SAHorizon(forecaster, c_att=0.0).decide(chunk, history).exec_horizon == 1
    assert SAHorizon(forecaster, c_att=1e9).decide(chunk, history).exec_horizon == T_H


def test_spec_needs_a_forecaster_and_valid_settings():
    with pytest.raises(ValueError, match="forecaster"):
        SASpec("")
    with pytest.raises(ValueError, match="c_att"):
        SASpec("f", c_att=-1.0)
    with pytest.raises(ValueError, match="forecaster"):
        SASpec.for_cell(16, {"forecaster": None})
    assert SASpec.for_cell(16, {"forecaster": "f", "gamma": 1.0}) == SASpec("f", 0.0, 1.0, 1)


def test_offline_proposal_from_logged_forecasts():
    # Att = 4 everywhere, γ = 0.5: rate 2 per step, T_a = floor(C / 2) + 1, so T_a = 16 iff C in [30, 32)
    assert 30 <= offline_c_att([np.full(32, 4.0)], 16) < 32
    assert offline_c_att([], 16) is None
    spec = SASpec("f")
    assert 30 <= spec.propose_threshold([{"forecast": [4.0] * 32}, {}], 16) < 32
    assert spec.propose_threshold([{}], 16) is None
