"""``sahorizon report``: a benchmark's tables and plots rebuilt from its rows alone."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def report(
    results: Annotated[Path, typer.Argument(help="A folder of benchmark rows: results/<name> (or a benchmark's out).")],
    plots: Annotated[Path | None, typer.Option(help="Where the plots go (default: RESULTS/plots).")] = None,
) -> None:
    """Print the tables of RESULTS (as the README shows them) and write table.md, table.csv and plots."""
    from sahorizon.evaluation.report import load_rows, report_markdown, write_report

    try:
        rows, calibrations = load_rows(results)
    except (FileNotFoundError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    paths = write_report(results, rows, calibrations, plots)
    typer.echo(report_markdown(rows, calibrations), nl=False)
    typer.echo(f"\ntables: {paths['table.md']}, {paths['table.csv']}; plots: {plots or results / 'plots'}", err=True)
