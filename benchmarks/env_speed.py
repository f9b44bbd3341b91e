"""Env speed and collection time per task (2-core CPU figures go in the README).

Prints, per task: env steps/s without rendering (one process, small random moves around the
start pose), and the wall time to collect N successful demonstrations with 1 and 2 workers,
with the expert's success rate over the attempts (seeds start at --seed; attempt i = seed + i).

    .venv/bin/python benchmarks/env_speed.py                 # all tasks, 100 demos
    .venv/bin/python benchmarks/env_speed.py --tasks lift can --demos 20

ToolHang's scripted expert does not complete the task yet (README), so by default it gets the
steps/s figure only; ``--collect-tasks`` chooses which tasks are collected.

``--render`` instead times off-screen rendering (issue J; set ``MUJOCO_GL=egl`` or ``osmesa``): per
task, env steps/s with the cameras on, and frames/s of ``set_state`` + rendering, what
``sahorizon render-images`` does per demo step, for each camera alone and for all together.

    MUJOCO_GL=egl .venv/bin/python benchmarks/env_speed.py --render --tasks lift can --size 84
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def steps_per_second(task: str, steps: int) -> float:
    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv

    env = RobosuiteEnv(EnvConfig(task))
    obs = env.reset(0)
    rng = np.random.default_rng(0)
    base = np.r_[obs["robot0_eef_pos"], np.pi, 0.0, 0.0, -1.0]
    actions = [base + np.r_[rng.normal(0, 0.03, 3), 0, 0, 0, rng.choice([-2.0, 0.0])] for _ in range(steps)]
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def render_speed(task: str, cameras: tuple[str, ...], size: int, frames: int) -> tuple[float, float]:
    """(env steps/s with ``cameras`` rendered each step, states re-rendered per second) for ``task``."""
    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv

    env = RobosuiteEnv(EnvConfig(task, cameras=cameras, image_size=size))
    obs = env.reset(0)
    states = []
    start = time.perf_counter()
    for _ in range(frames):
        obs = env.step(np.r_[obs["robot0_eef_pos"], np.pi, 0.0, 0.0, -1.0]).obs
        states.append(env.get_state())
    stepping = frames / (time.perf_counter() - start)
    start = time.perf_counter()
    for state in states:
        env.set_state(state)
    replay = frames / (time.perf_counter() - start)
    env.close()
    return stepping, replay


def collection(task: str, demos: int, workers: int, seed: int) -> tuple[float, int, float]:
    from sahorizon.experts.collect import CollectConfig, collect

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        summary = collect(CollectConfig(task, demos, Path(tmp) / f"{task}.hdf5", seed=seed, workers=workers))
        elapsed = time.perf_counter() - start
        with __import__("h5py").File(summary.path, "r") as f:
            mean_len = float(np.mean([f["data"][d].attrs["num_samples"] for d in f["data"]]))
    return elapsed, summary.attempts, mean_len


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["lift", "can", "square", "tool_hang"])
    parser.add_argument("--collect-tasks", nargs="+", default=["lift", "can", "square"])
    parser.add_argument("--demos", type=int, default=100)
    parser.add_argument("--steps", type=int, default=1000, help="env steps for the steps/s figure")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--render", action="store_true", help="time off-screen rendering instead (module docstring)")
    parser.add_argument("--cameras", nargs="+", default=["agentview", "robot0_eye_in_hand"])
    parser.add_argument("--size", type=int, default=84, help="frame height and width (--render)")
    parser.add_argument("--frames", type=int, default=50, help="steps timed per camera set (--render)")
    args = parser.parse_args()
    if args.render:
        import os

        print(f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '(unset)')}, {args.size} x {args.size} frames, "
              f"{args.frames} steps each")
        print(f"{'task':<10} {'cameras':<32} {'steps/s':>8} {'states/s':>9}", flush=True)
        sets = [(c,) for c in args.cameras] + ([tuple(args.cameras)] if len(args.cameras) > 1 else [])
        for task in args.tasks:
            for cams in sets:
                stepping, replay = render_speed(task, cams, args.size, args.frames)
                print(f"{task:<10} {'+'.join(cams):<32} {stepping:8.1f} {replay:9.1f}", flush=True)
        return

    print(f"{'task':<10} {'steps/s':>8} " + " ".join(f"{f'{w}w time (s)':>12}" for w in args.workers)
          + f" {'success':>14} {'mean len':>8}", flush=True)
    for task in args.tasks:
        rate = steps_per_second(task, args.steps)
        if task not in args.collect_tasks:
            print(f"{task:<10} {rate:8.0f}   (no collection)", flush=True)
            continue
        times, attempts, mean_len = [], 0, 0.0
        for w in args.workers:
            elapsed, attempts, mean_len = collection(task, args.demos, w, args.seed)
            times.append(elapsed)
        success = f"{args.demos}/{attempts} {args.demos / attempts:.0%}"
        print(f"{task:<10} {rate:8.0f} " + " ".join(f"{t:12.1f}" for t in times)
              + f" {success:>14} {mean_len:8.1f}", flush=True)


if __name__ == "__main__":
    main()
