"""What a vision Diffusion Policy costs on this CPU, per image-encoder width (issue J): one training
step (forward, backward, AdamW) at a batch of windows, one DDIM-16 chunk at batch 1, the encoder
alone on one observation (every camera's frames), and the frame VAE's latent of one observation (what
the SA rule adds per chunk for image observations, paper §IV-B), with 1 and 2 torch threads.

    .venv/bin/python benchmarks/vision_cost.py --widths 64 32 16 --out results/vision_cost

The robot's state keys (a vision policy's default), T_H 32, the CPU-default UNet (64/128/256), two cameras at 84 x 84 (crop 76),
two frames per observation, random weights and random frames (timing does not depend on what a
net learned or saw); the VAE is ``FrameVAEConfig``'s default. Medians of ``--repeats`` calls after a warm-up; run it on an otherwise idle
machine. ``--out`` writes one JSON row per width and thread count (``rows.jsonl``) and the settings
(``config.json``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

DIMS = {"robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}  # tasks.PROPRIO_KEYS


def median_s(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--widths", type=int, nargs="+", default=[64, 32, 16], help="encoder first-stage channels")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--batch-size", type=int, default=64, help="training windows per step (DP's image batch: 64)")
    parser.add_argument("--cameras", nargs="+", default=["agentview", "robot0_eye_in_hand"])
    parser.add_argument("--size", type=int, default=84)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="folder for rows.jsonl and config.json")
    args = parser.parse_args()

    from sahorizon.attention.vae import FrameVAE, FrameVAEConfig
    from sahorizon.data.normalizer import MinMaxNormalizer
    from sahorizon.policies import DiffusionPolicy
    from sahorizon.policies.diffusion import DiffusionPolicyConfig
    from sahorizon.policies.vision import VisionEncoderConfig

    rng = np.random.default_rng(0)
    norm = MinMaxNormalizer.fit({**{k: rng.normal(size=(64, d)) for k, d in DIMS.items()},
                                 "action": rng.normal(size=(64, 10))})

    def obs(batch: int) -> dict[str, torch.Tensor]:
        low = {k: torch.randn(batch, 2, d) for k, d in DIMS.items()}
        frames = {f"{c}_image": torch.randint(0, 256, (batch, 2, args.size, args.size, 3), dtype=torch.uint8)
                  for c in args.cameras}
        return {**low, **frames}

    torch.manual_seed(0)
    vae = FrameVAE(FrameVAEConfig(cameras=tuple(args.cameras), image_size=args.size)).eval()
    history = {f"{c}_image": torch.randint(0, 256, (2, args.size, args.size, 3), dtype=torch.uint8)
               for c in args.cameras}  # (obs_horizon, H, W, 3) per camera

    def latent() -> None:
        with torch.no_grad():
            vae.latent(history)

    rows = []
    print(f"{'width':>5} {'threads':>7} {'encoder M':>9} {'train step (s)':>14} {'DDIM-16 chunk (ms)':>18} "
          f"{'encoder (ms)':>12} {'VAE (ms)':>8}")
    for width in args.widths:
        vision = VisionEncoderConfig(cameras=tuple(args.cameras), image_size=args.size, crop=args.size - 8, width=width)
        torch.manual_seed(0)
        policy = DiffusionPolicy(DiffusionPolicyConfig(tuple(DIMS), DIMS, vision=vision), norm)
        encoder_params = sum(p.numel() for p in policy.vision.parameters()) / 1e6
        opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)
        batch = {"obs": obs(args.batch_size), "action": torch.randn(args.batch_size, 32, 10)}
        one = obs(1)
        gen = torch.Generator().manual_seed(0)

        def step() -> None:
            opt.zero_grad()
            policy.compute_loss(batch, generator=gen).backward()
            opt.step()

        def chunk() -> None:
            policy.predict_chunk(one, torch.Generator().manual_seed(0))

        def encode() -> None:
            with torch.no_grad():
                policy.vision({k: v for k, v in one.items() if k.endswith("_image")}, 2)

        for threads in args.threads:
            torch.set_num_threads(threads)
            row = {"width": width, "threads": threads, "encoder_params_m": round(encoder_params, 3),
                   "train_step_s": median_s(step, args.repeats), "chunk_ms": median_s(chunk, args.repeats) * 1e3,
                   "encoder_ms": median_s(encode, args.repeats) * 1e3, "vae_ms": median_s(latent, args.repeats) * 1e3,
                   "batch_size": args.batch_size}
            rows.append(row)
            print(f"{width:5d} {threads:7d} {encoder_params:9.2f} {row['train_step_s']:14.2f} "
                  f"{row['chunk_ms']:18.1f} {row['encoder_ms']:12.1f} {row['vae_ms']:8.1f}", flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (args.out / "config.json").write_text(json.dumps({k: str(v) if isinstance(v, Path) else v
                                                          for k, v in vars(args).items()}, indent=1) + "\n")


if __name__ == "__main__":
    main()
