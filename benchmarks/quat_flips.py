"""Where the quaternions of a demonstration file flip sign between frames (issue K: Square's grasp).

    .venv/bin/python benchmarks/quat_flips.py --data data/square.hdf5 --out results/square_quat_flips

robosuite writes each quaternion observation with a sign of its own choosing per frame (q and -q are
one rotation), so a quaternion that sits near a sign boundary jumps between frames while nothing
moves. For every quaternion the task table places among the file's low-dim keys
(``tasks.quaternion_starts``), this counts the frame-to-frame jumps larger than ``--jump`` (in the
4-vector's norm, ``rotation.sign_flips``; a flip near ±e_i is about 2), the demos that have any, the
share of jumps while the demonstrated gripper is closed (action > 0), and where the flips are in
the demo (the jump's step over the demo's length); then the same after ``--canonical-quats``'s
hemisphere (the demos' mean, ``rotation.to_hemisphere``; ``train policy --canonical-quats`` applies
it only to the quaternions that flip in the raw demos). ``OUT/rows.jsonl`` gets one row per
quaternion, ``OUT/config.json`` the command.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sahorizon.data.hdf5 import DemoFile
from sahorizon.data.rotation import mean_quaternion, sign_flips, to_hemisphere
from sahorizon.tasks import quaternion_starts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="demonstrations (robomimic-layout HDF5)")
    ap.add_argument("--out", type=Path, required=True, help="folder for rows.jsonl and config.json")
    ap.add_argument("--jump", type=float, default=0.5, help="a frame-to-frame change larger than this is a flip")
    args = ap.parse_args()
    with DemoFile(args.data) as demos:
        task = demos.task
        episodes = [demos.load(name) for name in demos.demo_names]
    dims = {k: v.shape[1] for k, v in episodes[0].obs.items() if v.ndim == 2}
    rows = []
    for key, start in quaternion_starts(dims, task):
        quats = [ep.obs[key][:, start:start + 4].astype(np.float64) for ep in episodes]
        ref = mean_quaternion(np.concatenate(quats))
        row = {"key": key, "start": start, "reference": [round(float(v), 4) for v in ref]}
        for form, seen in (("raw", quats), ("canonical", [to_hemisphere(q, ref) for q in quats])):
            at = [sign_flips(q, args.jump) for q in seen]
            closed = np.concatenate([ep.actions[t, -1] > 0 for ep, t in zip(episodes, at)]) if any(len(t) for t in at) else np.zeros(0)
            where = np.concatenate([t / ep.length for ep, t in zip(episodes, at)]) if any(len(t) for t in at) else np.zeros(0)
            row[form] = {"demos_with_flips": sum(len(t) > 0 for t in at), "demos": len(at),
                         "flips": int(sum(len(t) for t in at)),
                         "closed_share": round(float(closed.mean()), 3) if len(closed) else None,
                         "where_quartiles": [round(float(v), 2) for v in np.percentile(where, [25, 50, 75])] if len(where) else None}
        rows.append(row)
        print(f"{key}[{start}:{start + 4}]: raw {row['raw']['flips']} flips in {row['raw']['demos_with_flips']} of "
              f"{row['raw']['demos']} demos (closed {row['raw']['closed_share']}, at {row['raw']['where_quartiles']} "
              f"of the demo); canonical {row['canonical']['flips']} in {row['canonical']['demos_with_flips']}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (args.out / "config.json").write_text(json.dumps({k: str(v) for k, v in vars(args).items()}, indent=1) + "\n")


if __name__ == "__main__":
    main()
