"""``sahorizon collect`` and ``sahorizon inspect``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sahorizon.progress import ProgressBars
from sahorizon.tasks import TASKS


def collect(
    task: Annotated[str, typer.Option(help=f"Task: one of {', '.join(TASKS)}.")],
    episodes: Annotated[int, typer.Option(help="Successful demonstrations wanted in the file, "
                                               "counting those already there.")] = 200,
    out: Annotated[Path, typer.Option(help="Output HDF5 file (robomimic layout). An existing "
                                           "file is resumed after the last seed it holds.")] = Path("data/demos.hdf5"),
    seed: Annotated[int, typer.Option(help="First env seed; attempt i uses seed + i.")] = 0,
    workers: Annotated[int, typer.Option(help="Parallel worker processes.")] = 1,
    max_attempts: Annotated[int | None, typer.Option(help="Give up after this many attempts "
                                                          "(default 3 x episodes + 10).")] = None,
    valid_fraction: Annotated[float, typer.Option(help="Share of demos in mask/valid.")] = 0.1,
) -> None:
    """Collect scripted-expert demonstrations (successful episodes only) into OUT."""
    from sahorizon.experts.collect import CollectConfig
    from sahorizon.experts.collect import collect as run_collect

    try:
        cfg = CollectConfig(task, episodes, out, seed, workers, max_attempts, valid_fraction)
    except (KeyError, ValueError) as err:
        raise typer.BadParameter(str(err)) from None
    try:
        with ProgressBars() as bars:
            summary = run_collect(cfg, bars)
    except (OSError, ValueError) as err:  # a locked, non-HDF5, wrong-task or foreign output file
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    if summary.resumed_from_seed is not None:
        typer.echo(f"resumed at seed {summary.resumed_from_seed}")
    rate = f"{summary.success_rate:.1%}" if summary.attempts else "n/a"
    typer.echo(f"{summary.path}: {summary.demos} demos ({summary.written} new from "
               f"{summary.attempts} attempts, expert success {rate})")
    if summary.failed_seeds:
        typer.echo(f"failed seeds: {summary.failed_seeds[:20]}{' ...' if len(summary.failed_seeds) > 20 else ''}")
    if summary.demos < episodes:
        typer.echo(f"stopped short of {episodes} demos after {cfg.attempt_budget} attempts", err=True)
        raise typer.Exit(1)


def inspect(
    path: Annotated[Path, typer.Argument(help="HDF5 demonstration file.")],
    all_problems: Annotated[bool, typer.Option("--all", help="List every problem, not only the first.")] = False,
) -> None:
    """Validate a demonstration file as training does and print a summary (demos, lengths, keys,
    action ranges); exits 2 with the first problem (every problem with --all)."""
    from sahorizon.data.hdf5 import problems, summarize

    found = problems(path)
    if found:
        for line in found if all_problems else found[:1]:
            typer.echo(f"error: {line}", err=True)
        if not all_problems and len(found) > 1:
            typer.echo(f"({len(found) - 1} more; --all lists them)", err=True)
        raise typer.Exit(2)
    typer.echo(summarize(path))
