"""``sahorizon collect``, ``sahorizon render-images`` and ``sahorizon inspect``."""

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
    actions: Annotated[str, typer.Option(help="absolute (what sahorizon trains on) or delta: record under "
                                              "robosuite's delta OSC, the convention of robomimic's published "
                                              "files (`sahorizon data to-absolute` converts).")] = "absolute",
) -> None:
    """Collect scripted-expert demonstrations (successful episodes only) into OUT."""
    from sahorizon.experts.collect import CollectConfig
    from sahorizon.experts.collect import collect as run_collect

    try:
        cfg = CollectConfig(task, episodes, out, seed, workers, max_attempts, valid_fraction, actions)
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


def render_images(
    source: Annotated[Path, typer.Argument(help="Low-dim demonstration file (robomimic layout) whose states are "
                                                "replayed.")],
    out: Annotated[Path, typer.Option(help="Output HDF5 file: the same demos with obs/<camera>_image frames. "
                                           "An existing one is resumed.")],
    camera: Annotated[list[str] | None, typer.Option(help="robosuite camera to render (repeat the option); "
                                                          "default agentview and robot0_eye_in_hand.")] = None,
    size: Annotated[int, typer.Option(help="Frame height and width in pixels (robomimic's image datasets: 84).")] = 84,
) -> None:
    """Render camera frames for existing demonstrations by replaying their states (as robomimic's
    dataset_states_to_obs does): same demos, same split, plus obs/<camera>_image (uint8, row 0 on top).
    Needs MUJOCO_GL=egl (or osmesa) without a display."""
    from sahorizon.data.hdf5 import DemoFileError
    from sahorizon.envs.render import render_demos

    if size < 8:
        raise typer.BadParameter(f"--size must be at least 8 pixels, got {size}")
    cameras = tuple(camera or ("agentview", "robot0_eye_in_hand"))
    try:
        with ProgressBars() as bars:
            summary = render_demos(source, out, cameras, size, bars)
    except (OSError, ValueError, DemoFileError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    rate = f", {summary.frames / summary.seconds:.1f} frames/s" if summary.frames else ""
    typer.echo(f"{summary.path}: {summary.demos} demos ({summary.rendered} rendered now: {summary.frames} frames "
               f"in {summary.seconds:.0f} s{rate})")


def inspect(
    path: Annotated[Path, typer.Argument(help="HDF5 demonstration file.")],
    all_problems: Annotated[bool, typer.Option("--all", help="List every problem, not only the first.")] = False,
    check_frames: Annotated[int, typer.Option(help="Image files: render this many seeded (demo, step) states "
                                                   "again and compare them with the stored frames (0: skip).")] = 0,
) -> None:
    """Validate a demonstration file as training does and print a summary (demos, lengths, keys,
    action ranges); exits 2 with the first problem (every problem with --all)."""
    from sahorizon.data.actions import convention
    from sahorizon.data.hdf5 import DemoFileError, problems, stored_image_keys, summarize
    from sahorizon.envs.render import check_frames as rerender
    from sahorizon.tasks import LOW_DIM_KEYS

    found = problems(path, (*LOW_DIM_KEYS, *stored_image_keys(path)))  # frames are checked too where there are any
    if not found and check_frames > 0:
        try:
            found = rerender(path, check_frames)
        except DemoFileError as err:
            found = [str(err)]
    if found:
        for line in found if all_problems else found[:1]:
            typer.echo(f"error: {line}", err=True)
        if not all_problems and len(found) > 1:
            typer.echo(f"({len(found) - 1} more; --all lists them)", err=True)
        raise typer.Exit(2)
    typer.echo(summarize(path))
    typer.echo(f"  action convention: {convention(path).describe()}")
    if check_frames > 0:
        typer.echo(f"  frames: {check_frames} re-rendered states match their stored frames")
