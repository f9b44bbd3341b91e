"""Per-chunk sampling time (DDPM-100, DDIM-16; batch 1) and training steps/s of Diffusion Policy.

    .venv/bin/python benchmarks/sampling_latency.py                    # CPU default UNet 64/128/256
    .venv/bin/python benchmarks/sampling_latency.py --down-dims 256,512,1024 --threads 2

Uses Lift's observation widths and T_H = 32 with random weights and a normaliser fitted on
random data: timing does not depend on what the net has learned.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--down-dims", default="64,128,256")
    parser.add_argument("--pred-horizon", type=int, default=32)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--train-steps", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from sahorizon.data.normalizer import MinMaxNormalizer
    from sahorizon.policies import DiffusionPolicy
    from sahorizon.policies.diffusion import DiffusionPolicyConfig
    from sahorizon.policies.unet import UNetConfig

    dims = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}
    rng = np.random.default_rng(0)
    stats = {k: rng.normal(size=(100, d)) for k, d in dims.items()} | {"action": rng.normal(size=(100, 10))}
    cfg = DiffusionPolicyConfig(obs_keys=tuple(dims), obs_dims=dims, pred_horizon=args.pred_horizon,
                                unet=UNetConfig(down_dims=tuple(int(x) for x in args.down_dims.split(","))))
    policy = DiffusionPolicy(cfg, MinMaxNormalizer.fit(stats))
    params = sum(p.numel() for p in policy.parameters())
    obs = {k: torch.randn(1, 2, d) for k, d in dims.items()}
    print(f"UNet down_dims {args.down_dims}, {params / 1e6:.1f} M parameters, T_H {args.pred_horizon}, "
          f"{args.threads} threads")
    for sampler, steps in (("ddim", 16), ("ddpm", 100)):
        policy.predict_chunk(obs, generator=torch.Generator().manual_seed(0), sampler=sampler)  # warm-up
        times = []
        for r in range(args.repeats):
            start = time.perf_counter()
            policy.predict_chunk(obs, generator=torch.Generator().manual_seed(r), sampler=sampler)
            times.append(time.perf_counter() - start)
        print(f"{sampler.upper()}-{steps}: {statistics.median(times) * 1e3:.1f} ms per chunk (median of {args.repeats})")

    batch = {"obs": {k: torch.randn(args.batch_size, 2, d) for k, d in dims.items()},
             "action": torch.randn(args.batch_size, args.pred_horizon, 10)}
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)
    policy.train()
    start = time.perf_counter()
    for _ in range(args.train_steps):
        loss = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    elapsed = time.perf_counter() - start
    print(f"training: {args.train_steps / elapsed:.2f} steps/s at batch {args.batch_size} "
          f"({elapsed / args.train_steps * 1e3:.0f} ms per step)")


if __name__ == "__main__":
    main()
