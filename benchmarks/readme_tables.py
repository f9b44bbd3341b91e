"""Rewrite every ``<!-- report results/<name> -->`` block of README.md with what
``sahorizon report results/<name>`` prints (tests/test_readme.py checks they agree), and redraw
every figure marked ``<!-- figure results/<name> pareto <task> -->`` from the same rows into
``docs/<name>_pareto_<task>.png`` (success against samplings per episode, every rule).

    .venv/bin/python benchmarks/readme_tables.py [--check]
"""

from __future__ import annotations

import argparse
import functools
import re
import sys
from pathlib import Path

from sahorizon.evaluation.plots import plot_pareto
from sahorizon.evaluation.report import load_rows, report_markdown, summarize_cells

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- report (results/[\w.-]+) -->\n)(.*?)(<!-- /report -->)", re.S)
FIGURE = re.compile(r"<!-- figure (results/([\w.-]+)) pareto (\w+) -->")


def figure_path(name: str, task: str) -> Path:
    return ROOT / "docs" / f"{name}_pareto_{task}.png"


def draw_figures(text: str, rows_of=load_rows) -> list[Path]:
    """Redraw every marked front plot from its folder's current rows (``load_rows`` leaves the
    superseded ones out); ``rows_of`` reads a folder's rows (the tables' reads, cached, in ``main``)."""
    drawn = []
    for folder, name, task in FIGURE.findall(text):
        rows, _ = rows_of(ROOT / folder)
        drawn.append(plot_pareto(summarize_cells(rows), task, figure_path(name, task)))
    return drawn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only say which blocks differ (exit 1 if any)")
    args = ap.parse_args()
    readme = ROOT / "README.md"
    text = readme.read_text()
    stale = []

    rows_of = functools.cache(load_rows)  # a folder named by a table and a figure is read once

    def fill(m: re.Match) -> str:
        rows, calibrations = rows_of(ROOT / m.group(2))
        table = report_markdown(rows, calibrations)
        if table != m.group(3):
            stale.append(m.group(2))
        return m.group(1) + table + m.group(4)

    new = BLOCK.sub(fill, text)
    if args.check:
        print("\n".join(f"differs: {s}" for s in stale) or "README tables match their rows")
        sys.exit(1 if stale else 0)
    readme.write_text(new)
    drawn = draw_figures(new, rows_of)
    print(f"rewrote {len(stale)} block(s): {', '.join(stale) or 'none changed'}; drew "
          f"{', '.join(str(p.relative_to(ROOT)) for p in drawn) or 'no figure'}")


if __name__ == "__main__":
    main()
