"""The estimator against analytic Spatial Attention of Gaussian policies (issue C targets)."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import spearmanr

from sahorizon.attention import EstimatorConfig, HeldoutRow, SpatialAttentionEstimator
from sahorizon.attention.estimator import choose_sigma
from sahorizon.training.scores import fit_estimator

SIGMA_A = 0.2  # action noise of the analytic policy a = f(o) + σ_a ε
FAST = EstimatorConfig(hidden=128, depth=3, steps=2500, batch_size=512, lr=2e-3, threads=1)


def nonlinear(o):
    return np.sin(2 * o[:, :1]) + 0.5 * o[:, 1:2]  # (N, 1)


def nonlinear_truth(o):
    return (4 * np.cos(2 * o[:, 0]) ** 2 + 0.25) / SIGMA_A**2  # ||∇f||² / σ_a²


def linear(o):
    return 0.8 * o[:, :1] - 0.4 * o[:, 1:2]


def pairs(f, n, rng):
    o = rng.uniform(-1, 1, (n, 2))
    return o, f(o) + SIGMA_A * rng.normal(size=(n, 1))


def mean_attention(est, f, o_test, rng, n_actions=64, space="raw"):
    o_rep = np.repeat(o_test, n_actions, axis=0)
    a_rep = f(o_rep) + SIGMA_A * rng.normal(size=(len(o_rep), 1))
    return est.attention(o_rep, a_rep, space=space).reshape(len(o_test), n_actions).mean(axis=1)


@pytest.fixture(scope="module")
def nonlinear_fit():
    rng = np.random.default_rng(0)
    o, a = pairs(nonlinear, 20000, rng)
    return fit_estimator(o, a, config=FAST, seed=0)


def test_nonlinear_gaussian_policy_matches_truth(nonlinear_fit):
    rng = np.random.default_rng(1)
    o_test = rng.uniform(-0.9, 0.9, (200, 2))
    est_att = mean_attention(nonlinear_fit, nonlinear, o_test, rng)
    truth = nonlinear_truth(o_test)
    rho = spearmanr(est_att, truth).statistic
    ratio = float(np.median(est_att / truth))
    assert rho >= 0.9, f"Spearman {rho:.3f}"
    assert 0.67 <= ratio <= 1.5, f"median ratio {ratio:.3f} at sigma {nonlinear_fit.label_sigma}"


def test_constant_attention_of_a_linear_policy():
    rng = np.random.default_rng(2)
    o, a = pairs(linear, 20000, rng)
    est = fit_estimator(o, a, config=FAST, seed=0)
    o_test = rng.uniform(-0.9, 0.9, (100, 2))
    est_att = mean_attention(est, linear, o_test, rng)
    truth = (0.8**2 + 0.4**2) / SIGMA_A**2
    assert 0.67 <= np.median(est_att) / truth <= 1.5
    assert np.mean(np.abs(np.log(est_att / truth)) < np.log(2)) >= 0.9  # flat, not just right on average


def test_selection_prefers_a_noise_level_where_the_condition_helps(nonlinear_fit):
    report = nonlinear_fit.report
    chosen = next(r for r in report.heldout if r.sigma == nonlinear_fit.label_sigma)
    assert report.chosen_by == "held-out gain"
    assert chosen.gain > max(nonlinear_fit.config.min_gain, 2 * chosen.gain_stderr)
    assert all(r.gain <= max(nonlinear_fit.config.min_gain, 2 * r.gain_stderr)
               for r in report.heldout if nonlinear_fit.config.sigma_min < r.sigma < chosen.sigma)


def test_selection_passes_over_the_lower_edge_of_the_training_range():
    cfg = EstimatorConfig(sigma_min=0.02, sigma_grid=(0.02, 0.03, 0.05))
    rows = [HeldoutRow(0.02, 0.90, 1.0), HeldoutRow(0.03, 0.95, 1.0), HeldoutRow(0.05, 0.90, 1.0)]
    assert choose_sigma(rows, cfg) == (0.03, "held-out gain")
    assert choose_sigma([HeldoutRow(0.02, 0.90, 1.0), HeldoutRow(0.03, 1.0, 1.0)], cfg) == (0.02, "held-out gain")
    assert choose_sigma(rows, replace(cfg, label_sigma=0.05)) == (0.05, "config")


def test_raw_and_normalized_spaces_follow_the_chain_rule(nonlinear_fit):
    rng = np.random.default_rng(3)
    o, a = pairs(nonlinear, 50, rng)
    raw = nonlinear_fit.log_prob_gradient(o, a, space="raw")
    norm = nonlinear_fit.log_prob_gradient(o, a, space="normalized")
    lo, hi = (b.numpy() for b in nonlinear_fit.normalizer.bounds("obs"))
    np.testing.assert_allclose(raw, norm * 2 / (hi - lo), rtol=1e-6)
    np.testing.assert_allclose(nonlinear_fit.attention(o, a, space="raw"), np.sum(raw**2, axis=1), rtol=1e-6)
    np.testing.assert_allclose(nonlinear_fit.attention(o, a, norm="plain"), np.linalg.norm(raw, axis=1), rtol=1e-6)


def test_save_load_roundtrip(nonlinear_fit, tmp_path):
    nonlinear_fit.save(tmp_path / "scores")
    loaded = SpatialAttentionEstimator.load(tmp_path / "scores")
    rng = np.random.default_rng(4)
    o, a = pairs(nonlinear, 20, rng)
    np.testing.assert_array_equal(loaded.attention(o, a), nonlinear_fit.attention(o, a))
    assert loaded.label_sigma == nonlinear_fit.label_sigma
    assert loaded.report.heldout == nonlinear_fit.report.heldout


def test_bad_input_names_the_problem(nonlinear_fit):
    with pytest.raises(ValueError, match="3 columns"):
        nonlinear_fit.attention(np.zeros((4, 3)), np.zeros((4, 1)))
    with pytest.raises(ValueError, match="same N"):
        nonlinear_fit.attention(np.zeros((4, 2)), np.zeros((5, 1)))
    with pytest.raises(ValueError, match="non-finite value in row 1"):
        nonlinear_fit.attention(np.array([[0.0, 0.0], [np.nan, 0.0]]), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="space"):
        nonlinear_fit.attention(np.zeros((1, 2)), np.zeros((1, 1)), space="latent")
