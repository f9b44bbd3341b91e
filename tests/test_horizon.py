import numpy as np
import pytest

from sahorizon.horizon import sa_horizon, sa_rate


def brute_force(att, c_att, gamma, t_min):
    total = 0.0
    for k, value in enumerate(att):
        total += value ** (1.0 / (2 * gamma + 1))
        if total > c_att:
            return max(t_min, k + 1)
    return len(att)


def test_matches_brute_force_on_random_inputs():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        horizon = int(rng.integers(1, 65))
        att = np.exp(rng.normal(0, 3, horizon))  # SA spans orders of magnitude
        gamma = float(rng.uniform(0.1, 2.0))
        t_min = int(rng.integers(1, horizon + 1))
        c_att = float(rng.uniform(0, 2 * sa_rate(att, gamma).sum()))
        assert sa_horizon(att, c_att, gamma, t_min) == brute_force(att, c_att, gamma, t_min)


def test_never_exceeding_runs_the_whole_chunk():
    assert sa_horizon(np.full(16, 0.01), c_att=100.0) == 16
    assert sa_horizon(np.zeros(8), c_att=0.0) == 8  # the sum must exceed, not reach


def test_first_step_exceeding_gives_t_min():
    att = np.array([100.0, 0.0, 0.0, 0.0])
    assert sa_horizon(att, c_att=1.0) == 1
    assert sa_horizon(att, c_att=1.0, t_min=3) == 3


def test_gamma_half_is_the_plain_norm_with_exponent_one():
    # s_i = Att^{1/2} for gamma = 0.5: a squared norm of 4 contributes 2
    assert sa_horizon(np.array([4.0, 4.0, 4.0]), c_att=3.9) == 2


@pytest.mark.parametrize(
    "att, c_att, gamma, t_min, match",
    [
        (np.ones((2, 3)), 1.0, 0.5, 1, "shape"),
        (np.ones(0), 1.0, 0.5, 1, "shape"),
        (np.ones(4), 1.0, 0.5, 5, "t_min"),
        (np.ones(4), 1.0, 0.5, 0, "t_min"),
        (np.array([1.0, -1.0]), 1.0, 0.5, 1, "non-negative"),
        (np.array([1.0, np.nan]), 1.0, 0.5, 1, "finite"),
        (np.ones(4), 1.0, 0.0, 1, "gamma"),
        (np.ones(4), np.inf, 0.5, 1, "c_att"),
    ],
)
def test_bad_input_is_refused(att, c_att, gamma, t_min, match):
    with pytest.raises(ValueError, match=match):
        sa_horizon(att, c_att, gamma, t_min)


def cumulative_drop(att, schedule, gamma):
    """Sum over chunks of the drop model ½ Att ε² τ^{2γ} (ε = 1), τ = steps since the chunk's start."""
    total, t = 0.0, 0
    for length in schedule:
        tau = np.arange(length, dtype=np.float64)
        total += 0.5 * float(np.sum(att[t:t + length] * tau ** (2 * gamma)))
        t += length
    return total


def sa_schedule(att, rate_exponent, n_chunks):
    """Chunk lengths from integrating rate ∝ Att^{rate_exponent} to 1 per chunk (eq:chunk_constraint)."""
    rate = att ** rate_exponent
    rate = rate * n_chunks / rate.sum()
    lengths, total = [], 0.0
    start = 0
    for t, r in enumerate(rate):
        total += r
        if total >= 1.0 or t == len(att) - 1:
            lengths.append(t + 1 - start)
            start, total = t + 1, 0.0
    return lengths


@pytest.mark.parametrize("gamma", [0.5, 1.0])
def test_optimal_rate_beats_the_fixed_schedule_at_the_same_budget(gamma):
    """§III-B/C: rate ∝ Att^{1/(2γ+1)} lowers the cumulative drop versus a fixed T_a."""
    steps = 400
    t = np.arange(steps)
    # a task-like profile: low in transit, two sharp contact peaks (grasp, insert)
    att = 0.05 + 20 * np.exp(-0.5 * ((t - 120) / 8) ** 2) + 50 * np.exp(-0.5 * ((t - 320) / 6) ** 2)
    adaptive = sa_schedule(att, 1.0 / (2 * gamma + 1), n_chunks=25)
    fixed = [steps // len(adaptive)] * len(adaptive)
    fixed[-1] += steps - sum(fixed)
    assert sum(adaptive) == steps and len(fixed) == len(adaptive)
    assert cumulative_drop(att, adaptive, gamma) < 0.5 * cumulative_drop(att, fixed, gamma)
    # and it is the right exponent: the same number of samplings spent with rate ∝ Att (too
    # greedy) or ∝ Att^0.05 (nearly fixed) does worse
    for other in (1.0, 0.05):
        schedule = next(s for n in np.arange(1.0, 4.0 * len(adaptive), 0.01)
                        if len(s := sa_schedule(att, other, n_chunks=n)) == len(adaptive))
        assert cumulative_drop(att, adaptive, gamma) < cumulative_drop(att, schedule, gamma)
