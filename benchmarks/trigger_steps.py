"""Where in a demonstration a disturbance would fire: the first step the end effector comes within
``--distance`` of each of the task's objects (issue K: which object ToolHang's disturbance moves).

    .venv/bin/python benchmarks/trigger_steps.py --data data/tool_hang.hdf5 --demos 20

Reads each demo's ``object`` vector (each object's world position leads its block of the task
table's ``object_observables``) and ``robot0_eef_pos``; prints, per object, the median, min and max
of the first step within ``--distance`` (a demo that never comes that close is counted apart) and
the median demo length. The disturbance measures from the gripper site, a few mm from the end
effector's position in the demos, so these steps are close to, not exactly, where it fires.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--demos", type=int, default=20, help="the first N demos (file order)")
    parser.add_argument("--distance", type=float, default=0.06, help="m (the disturbances' default trigger)")
    args = parser.parse_args()

    from sahorizon.data.hdf5 import DemoFile
    from sahorizon.tasks import get_task

    with DemoFile(args.data, obs_keys=("object", "robot0_eef_pos")) as f:
        spec = get_task(f.task)
        episodes = [f.load(n) for n in f.demo_names[: args.demos]]
    # where each object's "<name>_pos" starts in the object vector
    offsets, at = {}, 0
    for key in spec.object_observables:
        if key.endswith("_pos") and "_to_" not in key:
            offsets[key[: -len("_pos")]] = at
        at += 4 if key.endswith("quat") else 3 if key.endswith("pos") else 1  # a flag is one number
    if at != spec.object_dim:
        raise SystemExit(f"{spec.name}: object observables add up to {at} numbers, not {spec.object_dim}")
    lengths = [len(ep.actions) for ep in episodes]
    print(f"{args.data}: {len(episodes)} demos, median length {int(np.median(lengths))}")
    for name, start in offsets.items():
        first = []
        for ep in episodes:
            d = np.linalg.norm(ep.obs["object"][:, start:start + 3] - ep.obs["robot0_eef_pos"], axis=1)
            close = np.flatnonzero(d <= args.distance)
            first.append(int(close[0]) if len(close) else None)
        hit = [s for s in first if s is not None]
        summary = f"median {int(np.median(hit))}, min {min(hit)}, max {max(hit)}" if hit else "never"
        print(f"  {name}: first within {args.distance:g} m at step {summary} ({len(first) - len(hit)} demos never)")


if __name__ == "__main__":
    main()
