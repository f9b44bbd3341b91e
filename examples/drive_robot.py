"""Drive one robot through a running `sahorizon serve` (issue I's example).

Start a server, e.g.
    .venv/bin/sahorizon serve --checkpoint artifacts/lift_policy --task lift --exec-horizon 16
then, on the robot's computer (here a simulated Lift robot),
    .venv/bin/python examples/drive_robot.py --url ws://127.0.0.1:8000 --seed 100000

A real robot replaces SimRobot with a class that has `observe()` (the latest observation, with the
keys the server's metadata lists) and `act(action)` (send one absolute OSC pose action); see
sahorizon.serving.robot for what happens when a reply is late.
"""

from __future__ import annotations

import argparse

import torch

from sahorizon.envs.disturbance import make_env
from sahorizon.evaluation.rollout import episode_generator
from sahorizon.execution import ChunkExecutor
from sahorizon.serving.client import PolicyClient
from sahorizon.serving.remote import RemotePolicy, ServerHorizon
from sahorizon.serving.robot import CONTROL_HZ, SimRobot, drive


def main() -> None:
    ap = argparse.ArgumentParser(description="Drive one (simulated) robot through a policy server.")
    ap.add_argument("--url", default="ws://127.0.0.1:8000")
    ap.add_argument("--task", default="lift", help="the simulated robot's task")
    ap.add_argument("--seed", type=int, default=100000, help="episode seed (scene and sampling)")
    ap.add_argument("--hz", type=float, default=CONTROL_HZ, help="control rate (0: as fast as replies come)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    with PolicyClient(args.url) as client:
        meta = client.metadata
        print(f"server: {meta['checkpoint']} ({meta['policy']}), rule {meta['rule']}, T_H {meta['pred_horizon']}")
        env = make_env(args.task)
        robot = SimRobot(env, args.seed)
        executor = ChunkExecutor(RemotePolicy(client), ServerHorizon(), episode_generator(args.seed))
        log = drive(robot, executor.act, env.max_steps, args.hz or None, stop=lambda: robot.done)
    horizons = [r.exec_horizon for r in executor.records]
    print(f"success {robot.success} after {log.steps} steps; {len(horizons)} chunks, mean T_a "
          f"{sum(horizons) / len(horizons):.1f}; {log.late_ticks} late ticks (worst {log.worst_overrun_ms:.1f} ms)")


if __name__ == "__main__":
    main()
