"""Paired statistics: the interval covers at its nominal rate, McNemar matches the binomial test,
the power helper inverts the interval's width."""

import math

import numpy as np
import pytest

from sahorizon.evaluation.report import newcombe_interval
from sahorizon.evaluation.stats import PairedCounts, episodes_for_half_width, mcnemar_exact, pair, paired_interval


def test_pairing_counts_shared_seeds_only():
    first = {1: True, 2: True, 3: False, 4: False, 5: True}
    second = {1: True, 2: False, 3: True, 4: False, 9: True}
    counts = pair(first, second)
    assert counts == PairedCounts(1, 1, 1, 1) and counts.n == 4 and counts.difference == 0.0


@pytest.mark.parametrize("p_both, p_first, p_second", [(0.6, 0.1, 0.05), (0.3, 0.2, 0.2), (0.85, 0.1, 0.0)])
def test_paired_interval_covers_the_true_difference_at_about_95_percent(p_both, p_first, p_second):
    rng = np.random.default_rng(0)
    probs = [p_both, p_first, p_second, 1 - p_both - p_first - p_second]
    true = p_first - p_second
    trials, n = 2000, 100
    covered = 0
    for _ in range(trials):
        a, b, c, d = rng.multinomial(n, probs)
        lo, hi = paired_interval(PairedCounts(a, b, c, d))
        covered += lo <= true <= hi
    assert 0.93 <= covered / trials <= 0.985  # 2000 trials: ±1 point of Monte-Carlo noise


def test_paired_interval_is_narrower_than_the_unpaired_one_when_rules_agree():
    counts = PairedCounts(70, 8, 2, 20)  # 78/100 against 72/100, agreeing on 90 seeds
    lo, hi = paired_interval(counts)
    ulo, uhi = newcombe_interval(78, 100, 72, 100)
    assert lo < counts.difference < hi and (hi - lo) < 0.7 * (uhi - ulo)
    assert paired_interval(PairedCounts(0, 0, 0, 0)) != paired_interval(PairedCounts(0, 0, 0, 0))  # nan
    lo, hi = paired_interval(PairedCounts(50, 0, 0, 0))  # full agreement still leaves the margins' uncertainty
    assert lo == pytest.approx(-hi) and 0 < hi < 0.08


def test_mcnemar_exact_is_the_two_sided_binomial_test_on_discordant_seeds():
    # b = 1, c = 9: P = 2 * sum_{k<=1} C(10, k) / 2^10 = 2 * 11 / 1024
    assert mcnemar_exact(PairedCounts(40, 1, 9, 50)) == pytest.approx(22 / 1024)
    assert mcnemar_exact(PairedCounts(40, 5, 5, 50)) == pytest.approx(1.0)
    assert mcnemar_exact(PairedCounts(40, 0, 0, 60)) == 1.0


def test_episodes_for_half_width_inverts_the_interval():
    n = episodes_for_half_width(0.2, 0.05)
    assert n == math.ceil(1.959963984540054**2 * 0.2 / 0.05**2) == 308
    # an observed table of that size and discordance has about that half-width
    lo, hi = paired_interval(PairedCounts(180, 31, 31, n - 242))
    assert 0.045 < (hi - lo) / 2 < 0.056
    with pytest.raises(ValueError):
        episodes_for_half_width(0.1, 0.05, difference=0.2)
