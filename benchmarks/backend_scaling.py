"""Episodes per minute on each backend with 1 and 2 workers, and Ray's overhead per episode (issue L).

    .venv/bin/python benchmarks/backend_scaling.py --out results/backend_scaling

The same episodes on every setting: the shipped Lift policy (artifacts/lift_policy, DDIM-16) at a
fixed T_a of 16, undisturbed, ``--episodes`` test seeds from 100000 (whole episodes, the task's
limit), one torch thread per worker. Each setting starts cold (a new local pool, or a new local
Ray on 127.0.0.1 whose actors load the policy and env) and is timed from the first spec handed
out to the last row back, start-up included, as a user waits for it; ``startup_s`` is the time
to the first row, and ``steady_episodes_per_min`` the rate after it (start-up left out). Ray's overhead per episode is (Ray's wall − local's wall) / episodes at the
same worker count. The outcomes are compared too (they must be identical on both backends).
Run it on an otherwise idle machine: ``--out`` writes one JSON row per setting (``rows.jsonl``)
and the settings (``config.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="artifacts/lift_policy")
    parser.add_argument("--task", default="lift")
    parser.add_argument("--exec-horizon", type=int, default=16)
    parser.add_argument("--episodes", type=int, default=48)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--backends", nargs="+", default=["local", "ray"])
    parser.add_argument("--out", type=Path, default=None, help="folder for rows.jsonl and config.json")
    args = parser.parse_args()

    from sahorizon.evaluation.backends import Backend, shutdown
    from sahorizon.evaluation.jobs import EpisodeSpec, run_specs
    from sahorizon.rules import FixedSpec

    base = EpisodeSpec(args.task, args.checkpoint, FixedSpec(args.exec_horizon))
    specs = [base.with_seed(100_000 + i) for i in range(args.episodes)]
    rows, outcomes = [], {}
    for kind in args.backends:
        for workers in args.workers:
            start = time.perf_counter()
            first = None
            got = []
            for row in run_specs(specs, workers, 1, Backend(kind)):
                first = first or time.perf_counter() - start
                got.append(row)
            wall = time.perf_counter() - start
            steady = 60 * (len(got) - 1) / (wall - first)  # after the first row: start-up left out
            if kind == "ray":
                shutdown()  # the next setting starts cold too
            outcomes[(kind, workers)] = sorted((r.seed, r.success, r.length) for r in got)
            rows.append({"backend": kind, "workers": workers, "episodes": len(got), "wall_s": round(wall, 2),
                         "startup_s": round(first, 2), "episodes_per_min": round(60 * len(got) / wall, 2),
                         "steady_episodes_per_min": round(steady, 2),
                         "successes": sum(r.success for r in got), "cpus": os.cpu_count()})
            print(json.dumps(rows[-1]), flush=True)
    by = {(r["backend"], r["workers"]): r for r in rows}
    for kind in args.backends:
        if (kind, 1) in by and (kind, 2) in by:
            ratio = {k: by[(kind, 2)][k] / by[(kind, 1)][k] for k in ("episodes_per_min", "steady_episodes_per_min")}
            print(f"{kind}: 2 workers / 1 worker = {ratio['episodes_per_min']:.2f}x overall, "
                  f"{ratio['steady_episodes_per_min']:.2f}x after the first row")
    for workers in args.workers:
        if ("local", workers) in by and ("ray", workers) in by:
            extra = (by[("ray", workers)]["wall_s"] - by[("local", workers)]["wall_s"]) / args.episodes
            print(f"ray overhead at {workers} worker(s): {extra:+.2f} s an episode")
    same = len({tuple(v) for v in outcomes.values()}) == 1
    print(f"outcomes identical across settings: {same}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (args.out / "config.json").write_text(json.dumps({**vars(args), "out": str(args.out),
                                                          "outcomes_identical": same}, indent=1) + "\n")


if __name__ == "__main__":
    main()
