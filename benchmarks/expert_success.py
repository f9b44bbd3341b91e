"""Scripted-expert success rate per task over consecutive seeds (what `collect` would keep).

    .venv/bin/python benchmarks/expert_success.py --task tool_hang --episodes 30 --seed 0

For ToolHang it also reports the sub-goal "frame assembled in the stand" at the episode's end
(the first half of the task), which tells a failed insertion from a failed hanging.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv
    from sahorizon.experts import get_expert
    from sahorizon.experts.rollout import run_expert

    env, expert = RobosuiteEnv(EnvConfig(args.task)), get_expert(args.task)
    wins, lengths, frames = 0, [], 0
    start = time.perf_counter()
    for seed in range(args.seed, args.seed + args.episodes):
        result = run_expert(env, expert, seed)
        wins += result.success
        if result.success:
            lengths.append(result.length)
        if args.task == "tool_hang":
            frames += bool(env.raw._check_frame_assembled())
    seeds = f"seeds {args.seed}..{args.seed + args.episodes - 1}"
    mean_len = f"{np.mean(lengths):.1f}" if lengths else "n/a"
    print(f"{args.task}: success {wins}/{args.episodes} ({seeds}), mean length of successes {mean_len}, "
          f"{time.perf_counter() - start:.0f} s")
    if args.task == "tool_hang":
        print(f"tool_hang sub-goal, frame assembled at the end: {frames}/{args.episodes}")


if __name__ == "__main__":
    main()
