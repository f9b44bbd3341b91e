"""One table of the SA variants of issue D from several benchmark folders (README's closed-loop table).

Each folder is a `sahorizon benchmark` output; its SA and random rows are labelled with the
variant name given, its fixed rows are the shared baseline. Differences to fixed (Newcombe 95 %)
use the fixed rows of the same task and disturbance.

    .venv/bin/python benchmarks/variants_table.py "a=results/lift_can" "d=results/lift_can_expert" \
        "b=results/lift_object" --checkpoint _s0/
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from sahorizon.evaluation.report import differences, load_rows, markdown_table, summarize_cells
from sahorizon.evaluation.results import unique


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", help="NAME=FOLDER of a benchmark output")
    ap.add_argument("--checkpoint", default="", help="keep only checkpoints whose path contains this")
    args = ap.parse_args()
    if any("=" not in a for a in args.folders):
        sys.exit("each folder must be given as NAME=FOLDER")
    rows = []
    for arg in args.folders:
        name, folder = arg.split("=", 1)
        try:
            found, _ = load_rows(Path(folder))
        except (FileNotFoundError, ValueError) as err:
            sys.exit(str(err))
        for row in found:
            if args.checkpoint not in row.cell.checkpoint:
                continue
            if row.cell.rule != "fixed":
                row.cell = dataclasses.replace(row.cell, rule=f"{row.cell.rule} [{name}]")
            rows.append(row)
    summaries = summarize_cells(unique(rows))  # a fixed episode present in several folders counts once
    print(markdown_table(summaries, differences(summaries)))


if __name__ == "__main__":
    main()
