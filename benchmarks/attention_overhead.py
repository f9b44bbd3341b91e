"""Forecaster + horizon rule time per chunk versus one DDIM-16 chunk sampling (issue C target: ≤ 1 %).

    .venv/bin/python benchmarks/attention_overhead.py --threads 2

Same process, same torch threads, batch 1, Lift's observation widths, T_H = 32: the CPU-default
UNet (64/128/256) and the default forecaster (d_model 64, 2 layers), random weights (timing does
not depend on what they learned). The rule time is ``SAHorizon.decide`` as the executor calls
it: feature stacking, normalisation, the transformer, eq. 21.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--pred-horizon", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from sahorizon.attention.features import FeatureMap
    from sahorizon.attention.forecaster import Forecaster, ForecasterConfig
    from sahorizon.data.normalizer import MinMaxNormalizer
    from sahorizon.policies import DiffusionPolicy
    from sahorizon.policies.diffusion import DiffusionPolicyConfig
    from sahorizon.rules import SAHorizon

    dims = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}
    rng = np.random.default_rng(0)
    stats = {k: rng.normal(size=(100, d)) for k, d in dims.items()} | {"action": rng.normal(size=(100, 10))}
    policy = DiffusionPolicy(DiffusionPolicyConfig(obs_keys=tuple(dims), obs_dims=dims, pred_horizon=args.pred_horizon),
                             MinMaxNormalizer.fit(stats))
    features = FeatureMap.fit({k: rng.normal(size=(100, d)) for k, d in dims.items()}, task="lift")
    fnorm = MinMaxNormalizer.fit({"obs": rng.normal(size=(100, features.dim)), "action": rng.normal(size=(100, 10))})
    forecaster = Forecaster(ForecasterConfig(features.dim, args.pred_horizon), features, fnorm,
                            torch.tensor([0.0, 1.0, 1e-3])).eval()
    rule = SAHorizon(forecaster, c_att=5.0)

    history = {k: rng.normal(size=(2, d)) for k, d in dims.items()}
    batch = {k: torch.from_numpy(v[None]).float() for k, v in history.items()}
    chunk = policy.predict_chunk(batch, generator=torch.Generator().manual_seed(0))[0].double().numpy()
    sample = median_ms(lambda: policy.predict_chunk(batch, generator=torch.Generator().manual_seed(0)), args.repeats)
    decide = median_ms(lambda: rule.decide(chunk, history), args.repeats * 5)
    params = sum(p.numel() for p in forecaster.parameters())
    print(f"{args.threads} threads, T_H {args.pred_horizon}, medians of {args.repeats} / {args.repeats * 5} calls")
    print(f"DDIM-16 chunk sampling: {sample:.2f} ms")
    print(f"forecaster ({params / 1e3:.0f} k parameters) + rule: {decide:.3f} ms = {decide / sample:.2%} of a sampling")


if __name__ == "__main__":
    main()
