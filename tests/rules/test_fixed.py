"""The fixed rule."""

import numpy as np
import pytest

from sahorizon.rules import FixedHorizon, FixedSpec


def test_fixed_rule_and_its_limits():
    assert FixedHorizon(3).decide(np.zeros((8, 7)), {}).exec_horizon == 3
    with pytest.raises(ValueError, match="exec_horizon"):
        FixedHorizon(0)
    with pytest.raises(ValueError, match="exceeds"):
        FixedHorizon(9).decide(np.zeros((8, 7)), {})
    with pytest.raises(ValueError, match="exec_horizon"):
        FixedSpec(0)
    assert FixedSpec.for_cell(16, {"forecaster": "ignored"}).build() == FixedHorizon(16)
