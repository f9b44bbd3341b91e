"""Does reacting sooner to a disturbance help? Success by the delay until the first resampling.

For each disturbed episode of one or more `sahorizon benchmark` outputs, the reaction delay is the
number of control steps the policy still executed blind after the disturbance first showed in an
observation (``evaluation.report.reaction_delay``). Under a fixed horizon the disturbance strikes
at whatever phase of the running chunk the episode's course brings (not uniform: approaches take
similar times), so the delay is spread over 1..T_a without a rule choosing it: success against
delay within one fixed-T_a cell is the closest this data comes to an experiment on the paper's
premise (short horizons react, long ones are blind). ``sahorizon report`` prints the same table
with quarter-of-T_a bins; this script takes other bins and filters.

    .venv/bin/python benchmarks/reaction_delay.py results/lift_reaction [more folders] \
        [--rule fixed] [--horizon 32] [--bins 1,9,17,33]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sahorizon.evaluation.report import delay_table, load_rows
from sahorizon.evaluation.results import unique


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
    rows = []
    for folder in args.folders:
        try:
            rows += load_rows(Path(folder))[0]
        except (FileNotFoundError, ValueError) as err:
            sys.exit(str(err))
    rows = [r for r in unique(rows)  # the same cell and seed in two folders (shared fixed rows) count once
            if (not args.rule or r.cell.rule == args.rule) and (args.horizon is None or r.cell.horizon == args.horizon)]
    print(f"rule: {args.rule or 'all'}; T_a / T_avg: {args.horizon or 'all'}; folders: {', '.join(args.folders)}")
    print(delay_table(rows, edges), end="")


if __name__ == "__main__":
    main()
