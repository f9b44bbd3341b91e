"""Issue I: a served policy gives the in-process episodes. On Lift test seeds, SA at T_avg 16 (the
lift_rules calibration's C_att, undisturbed), each seed runs twice: through ``sahorizon serve``
(its own process on loopback; ``evaluate_remote``, what ``eval --remote`` runs) and in process
(``rollout`` with the same policy, forecaster and C_att). Rows: one per seed with both runs' success,
length and T_a sequence; the summary counts the seeds where they agree.

    .venv/bin/python benchmarks/serve_equivalence.py [--episodes 20] [--out results/serve_equivalence]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

C_ATT = 68.4198680204023  # results/lift_rules/calibration.jsonl, sa / none / T_avg 16 (the latest row)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="artifacts/lift_policy")
    ap.add_argument("--forecaster", default="artifacts/lift_forecaster")
    ap.add_argument("--c-att", type=float, default=C_ATT)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed-start", type=int, default=100000)
    ap.add_argument("--out", default="results/serve_equivalence")
    args = ap.parse_args()

    import torch

    from sahorizon.envs.disturbance import make_env
    from sahorizon.evaluation.rollout import rollout
    from sahorizon.policies.checkpoint import load_policy
    from sahorizon.rules import SASpec
    from sahorizon.serving.client import serve_process
    from sahorizon.serving.remote_eval import evaluate_remote

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seed_start, args.seed_start + args.episodes))
    with serve_process("--checkpoint", args.checkpoint, "--forecaster", args.forecaster, "--c-att", repr(args.c_att),
                       "--task", "lift") as url:
        _, remote = evaluate_remote(url, "lift", seeds, out / "remote.jsonl")
    policy, rule, env = load_policy(args.checkpoint), SASpec(args.forecaster, args.c_att), make_env("lift")
    rows = []
    for row in remote:
        local = rollout(env, policy, rule.build(row.seed), row.seed)
        rows.append({"seed": row.seed, "remote": {"success": row.success, "length": row.length,
                                                  "horizons": [c.exec_horizon for c in row.chunks]},
                     "in_process": {"success": local.success, "length": local.length,
                                    "horizons": [c.exec_horizon for c in local.chunks]}})
    (out / "pairs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    summary = {"command": " ".join(["benchmarks/serve_equivalence.py", *sys.argv[1:]]), "seeds": [seeds[0], seeds[-1]],
               "rule": rule.to_dict(), "checkpoint": args.checkpoint,
               "success_remote": sum(r["remote"]["success"] for r in rows),
               "success_in_process": sum(r["in_process"]["success"] for r in rows),
               "same_success": sum(r["remote"]["success"] == r["in_process"]["success"] for r in rows),
               "same_horizons": sum(r["remote"]["horizons"] == r["in_process"]["horizons"] for r in rows),
               "episodes": len(rows)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
