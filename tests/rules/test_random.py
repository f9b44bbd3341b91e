"""The random control rule: draws its values evenly and reproducibly, per episode seed."""

import numpy as np
import pytest

from sahorizon.rules import RandomHorizon, RandomSpec

T_H = 8


def test_random_rule_draws_its_values_evenly_and_reproducibly():
    rng = np.random.default_rng(5)
    rule = RandomHorizon((2, 4, 7))
    chunks = [rng.normal(size=(T_H, 7)) for _ in range(600)]
    draws = [rule.decide(c, {}).exec_horizon for c in chunks]
    assert set(draws) == {2, 4, 7}
    assert abs(np.mean(draws) - rule.mean) < 0.6  # sd 2 / sqrt(600) = 0.08
    assert draws == [rule.decide(c, {}).exec_horizon for c in chunks]
    assert draws != [RandomHorizon((2, 4, 7), seed=1).decide(c, {}).exec_horizon for c in chunks]
    with pytest.raises(ValueError, match="exceeds"):
        RandomHorizon((T_H + 1,)).decide(chunks[0], {})
    with pytest.raises(ValueError, match="non-empty"):
        RandomHorizon(())


def test_spec_is_matched_then_seeded_by_the_episode():
    spec = RandomSpec.for_cell(16, {})
    with pytest.raises(ValueError, match="horizons to draw from"):
        spec.build()
    matched = spec.matched([3, 5])
    assert matched == RandomSpec((3, 5)) and matched.build(seed=9) == RandomHorizon((3, 5), seed=9)
