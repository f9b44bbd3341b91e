"""Paired success of policies on the same test seeds, from benchmark rows in several folders: issue
H's consistency students (CP-1, CP-3) against their DDIM-16 teacher, or issue G's fixed T_a 4 with a
coherence option against fixed 16 without, at one rule and disturbance.

    .venv/bin/python benchmarks/policy_pairs.py results/lift_rules results/lift_cp1 results/lift_cp3 \\
        --task lift --out results/lift_cp_pairs/rows.jsonl
    .venv/bin/python benchmarks/policy_pairs.py results/can_rules results/can_coherence --task can \\
        --horizon 16 4 --disturbance jumping

A policy is a (checkpoint, sampler, steps) of the rows' ``spec``, at a horizon of ``--horizon``, with
the cell's coherence option. The first folder's policy at the first ``--horizon`` without an option
is the reference (a policy's rows from several folders are pooled by seed); every other one is
paired with it on the seeds both ran: success of each, the
paired difference (other − reference) with its Newcombe interval and the exact McNemar p-value
(``sahorizon.evaluation.stats``), and the samplings' mean time per chunk from the rows.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def policy_label(spec: dict, horizon: int, coherence: str, horizons: list[int]) -> str:
    sampler = spec.get("sampler") or "default"
    steps = spec.get("num_inference_steps")
    label = f"{spec['checkpoint']} ({sampler}{'' if steps is None else f' {steps}'})"
    if len(horizons) > 1:
        label += f" T_a {horizon}"
    return label if coherence == "none" else f"{label} + {coherence}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", type=Path, help="results folders; the first holds the reference")
    parser.add_argument("--task", required=True)
    parser.add_argument("--disturbance", default="none")
    parser.add_argument("--rule", default="fixed")
    parser.add_argument("--horizon", type=int, nargs="+", default=[16],
                        help="the rule's horizon(s); the reference is at the first")
    parser.add_argument("--out", type=Path, default=None, help="JSON lines, one per compared policy")
    args = parser.parse_args()

    from sahorizon.evaluation.calibrate import current_rows
    from sahorizon.evaluation.results import calibration_log, episode_log, unique
    from sahorizon.evaluation.stats import mcnemar_exact, pair, paired_interval

    policies: dict[str, dict[int, bool]] = {}
    seconds: dict[str, list[float]] = {}
    order: list[str] = []
    candidates: list[str] = []  # the reference: the first folder's, at the first horizon, without an option
    for folder in args.folders:
        log = episode_log(folder)
        if not log.exists():
            raise SystemExit(f"{folder}: no results.jsonl (run the benchmark first)")
        cals = calibration_log(folder)
        rows_now, _ = current_rows(log.read(), cals.read() if cals.exists() else [])  # not the superseded ones
        for row in unique(rows_now, where=str(folder)):
            cell = row.cell
            if cell is None or (cell.task, cell.disturbance, cell.rule) != (args.task, args.disturbance, args.rule) \
                    or cell.horizon not in args.horizon:
                continue
            label = policy_label(row.spec, cell.horizon, cell.coherence, args.horizon)
            if label not in policies:
                policies[label], seconds[label] = {}, []
                order.append(label)
                if folder == args.folders[0] and cell.horizon == args.horizon[0] and cell.coherence == "none":
                    candidates.append(label)
            policies[label][row.seed] = bool(row.success)
            seconds[label].append(row.mean_sample_seconds)
    if not candidates:
        raise SystemExit(f"{args.folders[0]}: no {args.task}/{args.disturbance}/{args.rule} {args.horizon[0]} rows "
                         f"without a coherence option to pair against")
    order.remove(candidates[0])
    order.insert(0, candidates[0])
    if len(order) < 2:
        raise SystemExit(f"found {len(order)} policies with {args.task}/{args.disturbance}/{args.rule} "
                         f"{args.horizon} rows in {[str(f) for f in args.folders]}; need a reference and another")
    reference = order[0]
    rows = []
    print(f"| policy | success | ms per chunk | paired − {reference} | 95 % CI (Newcombe) | McNemar p | pairs |")
    print("|---|---|---|---|---|---|---|")
    for label in order:
        runs = policies[label]
        ms = float(np.mean(seconds[label])) * 1e3
        row = {"policy": label, "success": float(np.mean(list(runs.values()))), "episodes": len(runs),
               "ms_per_chunk": ms, "task": args.task, "disturbance": args.disturbance, "rule": args.rule,
               "horizons": args.horizon}
        if label != reference:
            counts = pair(runs, policies[reference])
            low, high = paired_interval(counts)
            row |= {"reference": reference, "difference": counts.difference, "ci": [low, high],
                    "mcnemar_p": mcnemar_exact(counts), "pairs": counts.n}
            print(f"| {label} | {row['success']:.2f} | {ms:.1f} | {counts.difference:+.2f} | [{low:+.2f}, {high:+.2f}] "
                  f"| {row['mcnemar_p']:.3g} | {counts.n} |")
        else:
            print(f"| {label} | {row['success']:.2f} | {ms:.1f} | reference |  |  | {len(runs)} |")
        rows.append(row)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
        print(f"rows: {args.out}")


if __name__ == "__main__":
    main()
