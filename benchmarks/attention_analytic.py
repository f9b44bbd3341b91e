"""The estimator on analytic policies with known Spatial Attention (issue C's check, issue G's cases).

    .venv/bin/python benchmarks/attention_analytic.py [--case NAME ...] [--threads 1]
        [--settings test|default] [--steps N] [--hidden N] [--depth N] [--lr X]
        [--sigma-min X] [--min-gain X] [--seed 0] [--out FILE]
    .venv/bin/python benchmarks/attention_analytic.py --table   # the stored fits, σ chosen by today's rule

Every case is a 1-D Gaussian policy ``a = μ(o) + s(o) ε`` on a 2-D observation, so that
``Att(o) = E_a ||∇_o log π(a|o)||²`` is known in closed form. With ``z = (a − μ) / s``,
``∇_o log π = z ∇μ / s + (z² − 1) ∇s / s``, and ``E z² = 1``, ``E (z² − 1)² = 2``,
``E z (z² − 1) = 0`` give ``Att = |∇μ|² / s² + 2 |∇s|² / s²``.

- ``sine`` (issue C's case): ``μ = sin(2 o_1) + 0.5 o_2``, ``s = 0.2``;
  truth ``(4 cos²(2 o_1) + 0.25) / 0.2²``.
- ``hetero`` (state-dependent noise): ``μ = 0.5 sin(2 o_1)``, ``s = 0.15 exp(0.7 o_2)``;
  truth ``cos²(2 o_1) / s² + 2 · 0.7²``.
- ``correlated``: ``o = L u``, ``L = [[1, 0], [0.8, 0.6]]``, ``μ`` and ``s`` of ``sine`` in ``o``'s
  coordinates; truth ``(4 cos²(2 o_1) + 0.25) / 0.2²`` (``∇`` in ``o``'s coordinates).
- ``product``: ``μ = o_1 o_2``, ``s = 0.2``; truth ``(o_1² + o_2²) / 0.2²``.

``o = u`` (``L = I``) except in ``correlated``, ``u ~ U[-1, 1]²``; 20,000 training pairs (seed
``--seed``, default 0, which also seeds the fit; 10 % held out to choose σ). ``correlated``'s
dimensions have correlation 0.8. In ``hetero`` the noise term ``2 |∇s|² / s²`` is 0.5–7 % of
the truth where ``cos²(2 o_1) = 1`` and all of it where ``cos(2 o_1) = 0``; the rows also hold the
median ratio on the test observations where that term is more than half the truth
(``ratio_noise_term``; without the term, the estimate would be under half the truth there).

Evaluation, per σ of the config's grid: 200 test observations (``u ~ U[-0.9, 0.9]²``, seed + 1),
each SA averaged over 64 actions drawn from the true policy, against the truth: the Spearman
correlation and the median of estimate / truth. The goal (issue G): Spearman ≥ 0.9 and median
ratio in [0.67, 1.5] at the chosen σ.

Settings: ``test`` (default) is the existing case's and the unit test's
(``EstimatorConfig(hidden=256, depth=3, steps=2500, batch_size=512, lr=2e-3)``, other fields at
their defaults); ``default`` is ``EstimatorConfig()`` (4×512, 4000 steps, lr 1e-3: about four
times slower per step, seven times per fit). ``--steps``, ``--hidden``, ``--depth``, ``--lr``,
``--sigma-min`` and ``--min-gain`` override those fields of ``EstimatorConfig`` in either, and the
settings label records it (``test+steps=5000``).

Output: one JSON line per (case, σ) in ``results/attention_analytic/results.jsonl`` with the
settings in each row (``settings``: the label; ``config``: the full ``EstimatorConfig``). A run
replaces the rows of the (case, settings label, seed) triples it runs and keeps every other row; it
does not resume a fit half-way. Prints a summary table at the end.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

OUT = Path(__file__).resolve().parents[1] / "results" / "attention_analytic" / "results.jsonl"
N_TRAIN, N_TEST, N_ACTIONS = 20000, 200, 64
GOAL_SPEARMAN, GOAL_RATIO = 0.9, (0.67, 1.5)

Field = Callable[[np.ndarray], np.ndarray]  # (N, 2) observations -> (N,) values


@dataclass(frozen=True)
class Case:
    """A policy ``a = mean(o) + std(o) ε`` with ``o = u @ mix.T``; ``truth(o)`` is its SA."""

    name: str
    policy: str
    mean: Field
    std: Field
    truth: Field
    noise_term: Field  # the 2 |∇s|² / s² part of the truth
    mix: tuple[tuple[float, float], tuple[float, float]] = ((1.0, 0.0), (0.0, 1.0))

    def observations(self, rng: np.random.Generator, n: int, half_width: float) -> np.ndarray:
        u = rng.uniform(-half_width, half_width, (n, 2))  # (n, 2)
        return u @ np.asarray(self.mix).T  # (n, 2)

    def actions(self, o: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return (self.mean(o) + self.std(o) * rng.normal(size=len(o)))[:, None]  # (n, 1)


SIGMA_A = 0.2
HETERO_S0, HETERO_K = 0.15, 0.7


def _sine_mean(o: np.ndarray) -> np.ndarray:
    return np.sin(2 * o[:, 0]) + 0.5 * o[:, 1]


def _sine_truth(o: np.ndarray) -> np.ndarray:
    return (4 * np.cos(2 * o[:, 0]) ** 2 + 0.25) / SIGMA_A**2


def _const_std(o: np.ndarray) -> np.ndarray:
    return np.full(len(o), SIGMA_A)


def _zero(o: np.ndarray) -> np.ndarray:
    return np.zeros(len(o))


def _hetero_std(o: np.ndarray) -> np.ndarray:
    return HETERO_S0 * np.exp(HETERO_K * o[:, 1])


def _hetero_truth(o: np.ndarray) -> np.ndarray:
    # ∇μ = (cos(2 o_1), 0); ∇s / s = (0, k)
    return np.cos(2 * o[:, 0]) ** 2 / _hetero_std(o) ** 2 + 2 * HETERO_K**2


CASES: dict[str, Case] = {c.name: c for c in (
    Case("sine", "mu = sin(2 o1) + 0.5 o2, s = 0.2", _sine_mean, _const_std, _sine_truth, _zero),
    Case("hetero", "mu = 0.5 sin(2 o1), s = 0.15 exp(0.7 o2)", lambda o: 0.5 * np.sin(2 * o[:, 0]),
         _hetero_std, _hetero_truth, lambda o: np.full(len(o), 2 * HETERO_K**2)),
    Case("correlated", "o = L u, L = [[1, 0], [0.8, 0.6]]; mu = sin(2 o1) + 0.5 o2, s = 0.2",
         _sine_mean, _const_std, _sine_truth, _zero, mix=((1.0, 0.0), (0.8, 0.6))),
    Case("product", "mu = o1 o2, s = 0.2", lambda o: o[:, 0] * o[:, 1], _const_std,
         lambda o: (o[:, 0] ** 2 + o[:, 1] ** 2) / SIGMA_A**2, _zero),
)}


def estimator_config(settings: str, threads: int, overrides: dict[str, float | int]):
    from sahorizon.attention import EstimatorConfig

    if settings == "test":
        cfg = EstimatorConfig(hidden=256, depth=3, steps=2500, batch_size=512, lr=2e-3, threads=threads)
    elif settings == "default":
        cfg = EstimatorConfig(threads=threads)
    else:
        raise ValueError(f"settings must be 'test' or 'default', got {settings!r}")
    return replace(cfg, **overrides)


def run_case(case: Case, cfg, seed: int = 0) -> list[dict]:
    """Fit on the case's pairs and return one row per σ of ``cfg.sigma_grid``."""
    from sahorizon.training.scores import fit_estimator

    rng = np.random.default_rng(seed)
    o = case.observations(rng, N_TRAIN, 1.0)  # (N, 2)
    a = case.actions(o, rng)  # (N, 1)
    start = time.perf_counter()
    est = fit_estimator(o, a, config=cfg, seed=seed)
    fit_s = time.perf_counter() - start

    rng = np.random.default_rng(seed + 1)
    o_test = case.observations(rng, N_TEST, 0.9)  # (T, 2)
    truth = case.truth(o_test)  # (T,)
    noisy = case.noise_term(o_test) > 0.5 * truth  # (T,) where the 2|∇s|²/s² term dominates
    o_rep = np.repeat(o_test, N_ACTIONS, axis=0)  # (T * K, 2)
    a_rep = case.actions(o_rep, rng)  # (T * K, 1)
    gains = {r.sigma: r for r in est.report.heldout}
    rows = []
    for sigma in cfg.sigma_grid:
        att = est.with_sigma(sigma).attention(o_rep, a_rep).reshape(N_TEST, N_ACTIONS).mean(axis=1)  # (T,)
        ratio = att / truth
        rho = float(spearmanr(att, truth).statistic)
        med = float(np.median(ratio))
        chosen = sigma == est.label_sigma
        rows.append({
            "case": case.name, "policy": case.policy, "sigma": sigma, "chosen": chosen,
            "label_sigma": est.label_sigma, "chosen_by": est.report.chosen_by,
            "spearman": rho, "median_ratio": med,
            "ratio_q10": float(np.quantile(ratio, 0.1)), "ratio_q90": float(np.quantile(ratio, 0.9)),
            "ratio_noise_term": float(np.median(ratio[noisy])) if noisy.any() else None,
            "n_noise_term": int(noisy.sum()),
            "heldout_gain": gains[sigma].gain, "heldout_gain_stderr": gains[sigma].gain_stderr,
            "goal_met": bool(rho >= GOAL_SPEARMAN and GOAL_RATIO[0] <= med <= GOAL_RATIO[1]),
            "fit_s": round(fit_s, 1), "final_loss": est.report.final_loss,
            "n_train": N_TRAIN, "n_test": N_TEST, "n_actions": N_ACTIONS, "seed": seed,
        })
    return rows


def write_rows(path: Path, new: list[dict]) -> None:
    """Replace the rows of the (case, settings, seed) triples in ``new``; keep every other row."""
    keys = {(r["case"], r["settings"], r["seed"]) for r in new}
    old = []
    if path.exists():
        old = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        old = [r for r in old if (r["case"], r["settings"], r["seed"]) not in keys]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in old + new))


def summary(rows: list[dict]) -> str:
    lines = ["| case | settings | seed | σ | held-out gain | Spearman | median ratio | ratio 10–90 % | goal |",
             "|---|---|---:|---:|---:|---:|---:|---|---|"]
    for r in rows:
        mark = " ←" if r["chosen"] else ""
        lines.append(f"| {r['case']} | {r['settings']} | {r['seed']} | {r['sigma']:g}{mark} | "
                     f"{r['heldout_gain']:+.1%} | {r['spearman']:.3f} | {r['median_ratio']:.2f} | "
                     f"{r['ratio_q10']:.2f}–{r['ratio_q90']:.2f} | "
                     f"{'yes' if r['goal_met'] else 'no'} |")
    return "\n".join(lines)


def rechosen(rows: list[dict]) -> list[dict]:
    """One row per stored fit (case, settings, seed): the σ that the estimator's current selection
    rule (``choose_sigma``, today's default ``min_gain`` unless the fit's settings set one) picks from
    that fit's held-out gains, all of which the rows hold."""
    from sahorizon.attention import EstimatorConfig, HeldoutRow
    from sahorizon.attention.estimator import choose_sigma

    fits: dict[tuple, list[dict]] = {}
    for r in rows:
        fits.setdefault((r["case"], r["settings"], r["seed"]), []).append(r)
    picked = []
    for fit in fits.values():
        cfg = EstimatorConfig.from_dict(fit[0]["config"])
        if "min_gain=" not in fit[0]["settings"]:  # a read-out setting, not a training one: today's default
            cfg = replace(cfg, min_gain=EstimatorConfig().min_gain)
        # gain = (unconditional - conditional) / unconditional, so unconditional 1 carries it exactly
        heldout = [HeldoutRow(r["sigma"], 1.0 - r["heldout_gain"], 1.0, r["heldout_gain_stderr"]) for r in fit]
        sigma, _ = choose_sigma(heldout, cfg)
        picked.append({**next(r for r in fit if r["sigma"] == sigma), "chosen": True})
    return picked


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", nargs="+", choices=sorted(CASES), default=list(CASES), help="cases (default: all)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--settings", choices=("test", "default"), default="test")
    parser.add_argument("--steps", type=int)
    parser.add_argument("--hidden", type=int)
    parser.add_argument("--depth", type=int)
    parser.add_argument("--lr", type=float)
    parser.add_argument("--sigma-min", type=float, help="lower end of the training σ range (default 0.02)")
    parser.add_argument("--min-gain", type=float, help="held-out gain a σ needs to be chosen (default 0.005)")
    parser.add_argument("--seed", type=int, default=0, help="training data and fit (test observations: seed + 1)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--table", action="store_true",
                        help="fit nothing: one row per stored fit of --out, at the σ today's selection rule picks")
    args = parser.parse_args()
    if args.table:
        stored = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
        print(summary(rechosen(stored)))
        return

    import torch

    torch.set_num_threads(args.threads)
    fields = ("steps", "hidden", "depth", "lr", "sigma_min", "min_gain")
    overrides = {k: getattr(args, k) for k in fields if getattr(args, k) is not None}
    cfg = estimator_config(args.settings, args.threads, overrides)
    label = args.settings + "".join(f"+{k}={v:g}" for k, v in overrides.items())
    every = []
    for name in args.case:
        rows = run_case(CASES[name], cfg, seed=args.seed)
        for r in rows:
            r.update(settings=label, config=cfg.to_dict())
        write_rows(args.out, rows)
        every += rows
        best = next(r for r in rows if r["chosen"])
        print(f"{name}: fit {best['fit_s']:.0f} s; chosen σ {best['label_sigma']:g} ({best['chosen_by']}): "
              f"Spearman {best['spearman']:.3f}, median ratio {best['median_ratio']:.2f}", flush=True)
    shown = {k: v for k, v in cfg.to_dict().items() if k in ("hidden", "depth", "steps", "batch_size", "lr")}
    print(f"\nsettings {label}: {json.dumps(shown)}; rows in {args.out}\n")
    print(summary(every))


if __name__ == "__main__":
    main()
