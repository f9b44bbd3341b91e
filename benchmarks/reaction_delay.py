"""Does reacting sooner to a disturbance help? Success by the delay until the first resampling.

For each disturbed episode of one or more `sahorizon benchmark` outputs, the reaction delay is the
number of control steps the policy still executed blind after the disturbance first showed in an
observation (``evaluation.report.reaction_delay``). Under a fixed horizon the disturbance strikes
at whatever phase of the running chunk the episode's course brings (not uniform: approaches take
similar times), so the delay is spread over 1..T_a without a rule choosing it: success against
delay within one fixed-T_a cell set is the closest this data comes to an experiment on the paper's
premise (short horizons react, long ones are blind). Rows of several rules or T_a mix that with
the rules' own effects; ``--rule fixed --horizon 16`` keeps the clean comparison.

    .venv/bin/python benchmarks/reaction_delay.py results/lift_reaction [more folders] \
        [--rule fixed] [--horizon 16] [--bins 1,5,9,17,33]
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

from sahorizon.evaluation.evaluate import wilson_interval
from sahorizon.evaluation.report import load_rows, reaction_delay


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", help="benchmark output folders (results/<name>, or a benchmark's out)")
    ap.add_argument("--rule", default="", help="only rows of this rule (fixed, sa, random); default all")
    ap.add_argument("--horizon", type=int, default=None, help="only cells of this T_a / T_avg")
    ap.add_argument("--bins", default="1,5,9,17,33", help="bin edges of the delay in steps (left-closed)")
    args = ap.parse_args()
    edges = [int(e) for e in args.bins.split(",")]
    if len(edges) < 2 or edges != sorted(edges):
        sys.exit(f"--bins must be at least two increasing integers, got {args.bins!r}")
    groups: dict[tuple[str, str, int], list[bool]] = defaultdict(list)
    never: dict[tuple[str, str], int] = defaultdict(int)
    seen: set[tuple[str, int]] = set()  # the same cell and seed in two folders (shared fixed rows) count once
    for folder in args.folders:
        try:
            rows, _ = load_rows(Path(folder))
        except (FileNotFoundError, ValueError) as err:
            sys.exit(str(err))
        for row in rows:
            cell = row.cell
            if cell.disturbance == "none" or (args.rule and cell.rule != args.rule):
                continue
            if args.horizon is not None and cell.horizon != args.horizon:
                continue
            key = row.key()
            if key in seen:
                continue
            seen.add(key)
            delay = reaction_delay(row)
            if delay is None:
                never[(cell.task, cell.disturbance)] += 1
                continue
            b = next((i for i in range(len(edges) - 1) if edges[i] <= delay < edges[i + 1]), None)
            if b is not None:
                groups[(cell.task, cell.disturbance, b)].append(bool(row.success))
    print(f"rule: {args.rule or 'all'}; T_a / T_avg: {args.horizon or 'all'}; folders: {', '.join(args.folders)}")
    print("| task | disturbance | delay (steps) | episodes | success | 95 % CI |")
    print("|---|---|---|---|---|---|")
    for (task, dist, b), wins in sorted(groups.items()):
        lo, hi = wilson_interval(sum(wins), len(wins))
        print(f"| {task} | {dist} | {edges[b]}–{edges[b + 1] - 1} | {len(wins)} | "
              f"{sum(wins) / len(wins):.2f} | [{lo:.2f}, {hi:.2f}] |")
    for (task, dist), n in sorted(never.items()):
        print(f"{task} {dist}: {n} episodes where the disturbance never acted (left out)")


if __name__ == "__main__":
    main()
