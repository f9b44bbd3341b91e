"""Every README table that names a results folder is exactly what ``sahorizon report`` prints for it.

A table is marked in README.md as::

    <!-- report results/<name> -->
    ...the output of `sahorizon report results/<name>`...
    <!-- /report -->

Figures without rows in ``results/`` are not reported (issue E), so every ``results/<name>`` the
README names must exist and hold rows.
"""

import re
from pathlib import Path

import pytest

from sahorizon.evaluation.report import load_rows, report_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCK = re.compile(r"<!-- report (results/[\w.-]+) -->\n(.*?)<!-- /report -->", re.S)


def test_readme_has_report_blocks():
    assert BLOCK.findall(README), "README.md names no results folder"


@pytest.mark.parametrize("folder, text", BLOCK.findall(README), ids=lambda v: v if v.startswith("results/") else "")
def test_readme_table_is_what_report_prints(folder, text, monkeypatch):
    monkeypatch.chdir(ROOT)  # rows hold paths relative to the project root
    rows, calibrations = load_rows(ROOT / folder)
    assert text == report_markdown(rows, calibrations), f"README's table for {folder} differs from `sahorizon report {folder}`"


def test_every_results_folder_the_readme_names_exists():
    named = set(re.findall(r"\bresults/([\w.-]+)", README))
    missing = [n for n in sorted(named)  # a benchmark's or a script's rows, plain or compressed
               if not any((ROOT / "results" / n).glob(f"*{ext}") for ext in (".jsonl", ".jsonl.gz", ".jsonl.xz"))]
    assert not missing, f"README.md names results folders without rows: {missing}"


FIGURE = re.compile(r"<!-- figure results/([\w.-]+) pareto (\w+) -->\n!\[[^\]]*\]\(([^)]+)\)")


def test_every_figure_is_drawn_from_rows_and_shown_where_it_was_drawn():
    marked = re.findall(r"<!-- figure results/[\w.-]+ ", README)  # not the README's own "results/<name>"
    figures = FIGURE.findall(README)
    assert len(figures) == len(marked), "a figure marker is not followed by its image link"
    for name, task, link in figures:
        assert link == f"docs/{name}_pareto_{task}.png", f"README shows {link} under the marker for {name}/{task}"
        assert (ROOT / link).is_file(), f"{link} is missing: run benchmarks/readme_tables.py"
        assert list((ROOT / "results" / name).glob("results*.jsonl*")), f"results/{name} has no rows for {link}"
