"""How strong a disturbance must be to make the fixed-horizon baseline fail visibly but not always.

Runs a fixed-T_a policy on calibration seeds (300000+, never the test seeds) under a grid of
disturbance settings and prints the success rate of each; the README's defaults come from this.

    .venv/bin/python benchmarks/disturbance_strength.py --task lift --checkpoint runs/lift_ddim_lr5e-4_s0/best \
        --episodes 20 --exec-horizon 16 --moving 0.02,0.04,0.08 --jumping 0.02,0.04,0.06
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sahorizon.envs.disturbance import DisturbanceConfig
from sahorizon.evaluation.calibrate import CALIBRATION_SEED_START
from sahorizon.evaluation.evaluate import wilson_interval
from sahorizon.evaluation.jobs import EpisodeSpec, run_specs
from sahorizon.rules import FixedSpec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", required=True)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed-start", type=int, default=CALIBRATION_SEED_START)
    ap.add_argument("--exec-horizon", type=int, nargs="+", default=[16])
    ap.add_argument("--trigger-distance", type=float, default=0.06)
    ap.add_argument("--moving", default="0.02,0.04,0.08", help="speeds (m/s), comma-separated")
    ap.add_argument("--jumping", default="0.02,0.04,0.06", help="magnitudes (m), comma-separated")
    ap.add_argument("--no-baseline", action="store_true", help="skip the undisturbed row")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    settings = [] if args.no_baseline else [DisturbanceConfig("none")]
    settings += [DisturbanceConfig("moving", args.trigger_distance, speed=float(v)) for v in args.moving.split(",") if v]
    settings += [DisturbanceConfig("jumping", args.trigger_distance, magnitude=float(v)) for v in args.jumping.split(",") if v]
    seeds = range(args.seed_start, args.seed_start + args.episodes)
    print(f"{args.task}, {args.checkpoint}, seeds {seeds.start}-{seeds.stop - 1}, trigger {args.trigger_distance} m")
    print(f"{'disturbance':<22} {'T_a':>4} {'success':>8} {'95% CI':>13} {'moved steps':>11} {'s':>6}")
    for t_a in args.exec_horizon:
        for dist in settings:
            start = time.perf_counter()
            base = EpisodeSpec(args.task, args.checkpoint, FixedSpec(t_a), disturbance=dist)
            rows = list(run_specs([base.with_seed(s) for s in seeds], args.workers))
            wins = sum(r.success for r in rows)
            lo, hi = wilson_interval(wins, len(rows))
            moved = np.mean([r.meta.get("disturbance", {}).get("moved_steps", 0) for r in rows])
            value = {"moving": dist.speed, "jumping": dist.magnitude}.get(dist.kind, "")
            print(f"{dist.kind + ' ' + str(value):<22} {t_a:>4} {wins / len(rows):>8.2f} {f'[{lo:.2f}, {hi:.2f}]':>13} "
                  f"{moved:>11.1f} {time.perf_counter() - start:>6.0f}", flush=True)


if __name__ == "__main__":
    main()
