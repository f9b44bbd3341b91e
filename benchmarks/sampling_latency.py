"""Per-chunk sampling time of DDPM-100, DDIM-16, CP-3 and CP-1 (batch 1, 1 and 2 torch threads) and
what the SA forecaster + eq. 21 cost next to each, in one run; optionally Diffusion Policy's
training steps/s.

    .venv/bin/python benchmarks/sampling_latency.py --out results/sampling_latency
    .venv/bin/python benchmarks/sampling_latency.py --down-dims 256,512,1024 --threads 2 --train-steps 10

Lift's observation widths and T_H = 32, the CPU-default UNet (64/128/256) and forecasters of each
``--forecasters`` size, ``<d_model>x<layers>`` (64x2 is the shipped forecasters', 64x1 and 32x2 the
cheaper ones; results/forecaster_width has their held-out Spearman), random weights (timing does
not depend on what a net learned; the student is the random teacher's warm start, which runs the
same network). The rule time is ``SAHorizon.decide`` as the executor calls it: feature stacking,
the traced normalisation + transformer, eq. 21. Medians of ``--repeats`` calls after a warm-up;
run it on an otherwise idle machine. ``--out`` writes one JSON row per sampler, thread count and
forecaster size (``rows.jsonl``) and the settings (``config.json``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

DIMS = {"object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}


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
    parser.add_argument("--down-dims", default="64,128,256")
    parser.add_argument("--pred-horizon", type=int, default=32)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts to time")
    parser.add_argument("--forecasters", nargs="+", default=["64x2", "64x1"],
                        help="forecaster sizes to time, <d_model>x<layers> (64x2: the shipped forecasters')")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--train-steps", type=int, default=0, help="also time DP training steps (0: no)")
    parser.add_argument("--batch-size", type=int, default=256, help="training batch for --train-steps")
    parser.add_argument("--out", type=Path, default=None, help="folder for rows.jsonl and config.json")
    args = parser.parse_args()

    from sahorizon.attention.features import FeatureMap
    from sahorizon.attention.forecaster import Forecaster, ForecasterConfig
    from sahorizon.data.normalizer import MinMaxNormalizer
    from sahorizon.policies import ConsistencyPolicy, DiffusionPolicy
    from sahorizon.policies.diffusion import DiffusionPolicyConfig
    from sahorizon.policies.unet import UNetConfig
    from sahorizon.rules import SAHorizon

    rng = np.random.default_rng(0)
    stats = {k: rng.normal(size=(100, d)) for k, d in DIMS.items()} | {"action": rng.normal(size=(100, 10))}
    torch.manual_seed(0)
    cfg = DiffusionPolicyConfig(obs_keys=tuple(DIMS), obs_dims=DIMS, pred_horizon=args.pred_horizon,
                                unet=UNetConfig(down_dims=tuple(int(x) for x in args.down_dims.split(","))))
    teacher = DiffusionPolicy(cfg, MinMaxNormalizer.fit(stats)).eval()
    student = ConsistencyPolicy.from_teacher(teacher).eval()
    features = FeatureMap.fit({k: rng.normal(size=(100, d)) for k, d in DIMS.items()}, task="lift")
    fnorm = MinMaxNormalizer.fit({"obs": rng.normal(size=(100, features.dim)), "action": rng.normal(size=(100, 10))})
    def forecaster(size: str) -> Forecaster:
        width, layers = (int(v) for v in size.split("x"))
        config = ForecasterConfig(features.dim, args.pred_horizon, d_model=width, n_layers=layers)
        return Forecaster(config, features, fnorm, torch.tensor([0.0, 1.0, 1e-3])).eval()

    rules = {size: SAHorizon(forecaster(size), c_att=5.0) for size in args.forecasters}
    history = {k: rng.normal(size=(2, d)) for k, d in DIMS.items()}
    obs = {k: torch.from_numpy(v[None]).float() for k, v in history.items()}  # batch 1
    chunk = teacher.predict_chunk(obs, generator=torch.Generator().manual_seed(0))[0].double().numpy()
    samplers = {"DDPM-100": (teacher, "ddpm", None), "DDIM-16": (teacher, "ddim", 16),
                "CP-3": (student, "cp", 3), "CP-1": (student, "cp", 1)}

    params = sum(p.numel() for p in teacher.parameters())
    sizes = ", ".join(f"{d}: {sum(p.numel() for p in r.forecaster.parameters()) / 1e3:.0f} k" for d, r in rules.items())
    print(f"UNet down_dims {args.down_dims} ({params / 1e6:.1f} M parameters), T_H {args.pred_horizon}, batch 1, "
          f"forecaster parameters {sizes}; medians of {args.repeats} calls")
    print("| sampler | threads | ms per chunk | forecaster (d_model x layers) | forecaster + rule, ms "
          "| rule as share of a sampling |")
    print("|---|---|---|---|---|---|")
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        decide = {d: median_ms(lambda r=r: r.decide(chunk, history), args.repeats * 5) for d, r in rules.items()}
        for name, (policy, sampler, steps) in samplers.items():
            ms = median_ms(lambda p=policy, s=sampler, n=steps: p.predict_chunk(
                obs, generator=torch.Generator().manual_seed(0), sampler=s, num_inference_steps=n), args.repeats)
            for d, rule_ms in decide.items():
                rows.append({"sampler": name, "threads": threads, "ms_per_chunk": ms, "forecaster": d,
                             "rule_ms": rule_ms, "rule_share": rule_ms / ms})
                print(f"| {name} | {threads} | {ms:.2f} | {d} | {rule_ms:.3f} | {rule_ms / ms:.1%} |")
        fastest = {r["sampler"]: r["ms_per_chunk"] for r in rows if r["threads"] == threads}
        print(f"|  | {threads} | DDIM-16 / CP-1 = {fastest['DDIM-16'] / fastest['CP-1']:.1f}x |  |  |  |")

    if args.train_steps:
        torch.set_num_threads(max(args.threads))
        batch = {"obs": {k: torch.randn(args.batch_size, 2, d) for k, d in DIMS.items()},
                 "action": torch.randn(args.batch_size, args.pred_horizon, 10)}
        opt = torch.optim.AdamW(teacher.parameters(), lr=1e-4)
        teacher.train()
        start = time.perf_counter()
        for _ in range(args.train_steps):
            loss = teacher.compute_loss(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
        elapsed = time.perf_counter() - start
        print(f"training: {args.train_steps / elapsed:.2f} steps/s at batch {args.batch_size} "
              f"({elapsed / args.train_steps * 1e3:.0f} ms per step, {max(args.threads)} threads)")

    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        (args.out / "config.json").write_text(json.dumps({**settings, "torch": torch.__version__}, indent=1) + "\n")
        print(f"rows: {args.out / 'rows.jsonl'}")


if __name__ == "__main__":
    main()
