"""The estimator on a Gaussian policy with known Spatial Attention (issue C's analytic case).

    .venv/bin/python benchmarks/attention_analytic.py [--threads 2]

``a = sin(2 o_1) + 0.5 o_2 + 0.2 ε``, ``o ~ U[-1, 1]²`` (20,000 pairs, seed 0): the truth is
``Att(o) = (4 cos²(2 o_1) + 0.25) / 0.2²``. Prints the held-out DSM gain per σ, the σ chosen,
and for each σ the Spearman correlation and median ratio against the truth on 200 test
observations (seed 1), each averaged over 64 actions, with the settings of the unit test.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.stats import spearmanr


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    from sahorizon.attention import EstimatorConfig
    from sahorizon.training.scores import fit_estimator

    sigma_a = 0.2

    def f(o):
        return np.sin(2 * o[:, :1]) + 0.5 * o[:, 1:2]

    rng = np.random.default_rng(0)
    o = rng.uniform(-1, 1, (20000, 2))
    a = f(o) + sigma_a * rng.normal(size=(len(o), 1))
    cfg = EstimatorConfig(hidden=256, depth=3, steps=2500, batch_size=512, lr=2e-3, threads=args.threads)
    start = time.perf_counter()
    est = fit_estimator(o, a, config=cfg, seed=0)
    print(f"fit: {time.perf_counter() - start:.0f} s (2500 steps, MLP 3x256, {args.threads} threads)")
    for r in est.report.heldout:
        print(f"  held-out sigma {r.sigma:5.3f}: gain {r.gain:+.1%} (± {r.gain_stderr:.1%})")
    print(f"chosen sigma: {est.label_sigma} ({est.report.chosen_by})")
    rng = np.random.default_rng(1)
    o_test = rng.uniform(-0.9, 0.9, (200, 2))
    truth = (4 * np.cos(2 * o_test[:, 0]) ** 2 + 0.25) / sigma_a**2
    o_rep = np.repeat(o_test, 64, axis=0)
    a_rep = f(o_rep) + sigma_a * rng.normal(size=(len(o_rep), 1))
    for sigma in cfg.sigma_grid:
        att = est.with_sigma(sigma).attention(o_rep, a_rep).reshape(200, 64).mean(axis=1)
        mark = "  <- chosen" if sigma == est.label_sigma else ""
        print(f"  sigma {sigma:5.3f}: Spearman {spearmanr(att, truth).statistic:.3f}, "
              f"median ratio {np.median(att / truth):.2f}{mark}")


if __name__ == "__main__":
    main()
