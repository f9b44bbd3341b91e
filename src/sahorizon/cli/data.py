"""``sahorizon data``: users' own demonstration files (action conventions, conversion)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sahorizon.progress import ProgressBars

app = typer.Typer(help="Users' own demonstration files: which action convention they hold, conversion to ours.",
                  no_args_is_help=True, add_completion=False)


@app.command("convention")
def convention(
    path: Annotated[Path, typer.Argument(help="Demonstration file (robomimic layout).")],
    demos: Annotated[int, typer.Option(help="Demos checked against the end-effector path.")] = 20,
) -> None:
    """Say whether PATH holds absolute or delta OSC actions: what its env_args declares and what its
    actions against the end-effector path show."""
    from sahorizon.data.actions import convention as detect
    from sahorizon.data.hdf5 import DemoFileError

    if demos < 1:
        raise typer.BadParameter(f"--demos must be at least 1, got {demos}")
    try:
        found = detect(path, demos)
    except DemoFileError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{path}: {found.describe()}")


@app.command("to-absolute")
def to_absolute(
    source: Annotated[Path, typer.Argument(help="Demonstration file with delta OSC actions (e.g. robomimic's "
                                                "published low_dim.hdf5).")],
    out: Annotated[Path, typer.Argument(help="Output file: the same demos, keys and masks with absolute actions. "
                                             "An existing one is resumed.")],
) -> None:
    """Replay SOURCE's states and write the absolute poses its delta controller reached for (its own
    scaling and frame), in our axis-angle convention, with our observations re-derived from the states
    (robosuite <= 1.4's differ); each converted demo is executed again from its first state and the
    end-effector path compared with the recorded one."""
    from sahorizon.data.hdf5 import DemoFileError
    from sahorizon.envs.absolute import to_absolute as convert

    try:
        with ProgressBars() as bars:
            summary = convert(source, out, bars)
    except (OSError, ValueError, DemoFileError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{summary.path}: {summary.demos} demos ({summary.converted} converted now in {summary.seconds:.0f} s)")
    stats = summary.stats()
    if stats:
        typer.echo(f"  replayed end-effector path vs recorded, {stats['steps']} steps: position median "
                   f"{stats['position_mm_median']:.2f} mm, max {stats['position_mm_max']:.2f} mm; rotation median "
                   f"{stats['rotation_deg_median']:.3f} deg, max {stats['rotation_deg_max']:.3f} deg; replayed demos "
                   f"succeed {stats['replay_success']:.0%}")
    if summary.obs_change:
        typer.echo("  observations re-derived from the states (largest change from the file's): "
                   + ", ".join(f"{k} {v:.3g}" for k, v in sorted(summary.obs_change.items())))


@app.command("from-lerobot")
def from_lerobot(
    source: Annotated[str, typer.Argument(help="LeRobot dataset folder (meta/info.json, data/**/*.parquet), or a "
                                               "Hub dataset id (needs huggingface_hub and the network).")],
    out: Annotated[Path, typer.Argument(help="Output HDF5 file (robomimic layout); must not exist.")],
    task: Annotated[str, typer.Option(help="Our task the dataset was recorded in (lift, can, square, tool_hang).")],
    obs: Annotated[list[str] | None, typer.Option(help="KEY=FEATURE[:START:STOP]: where one of our observation "
                                                       "keys (object, robot0_eef_pos, robot0_eef_quat, "
                                                       "robot0_gripper_qpos) or `states` comes from (repeat; "
                                                       "default observation.<key>).")] = None,
    valid_fraction: Annotated[float, typer.Option(help="Share of demos in mask/valid.")] = 0.1,
) -> None:
    """Convert a LeRobot dataset with a 7-D absolute OSC pose action space at 20 Hz into our HDF5 layout,
    or say in one line why its action space cannot be executed in our tasks (needs pyarrow: the lerobot extra)."""
    from sahorizon.data.hdf5 import DemoFileError
    from sahorizon.envs.lerobot import from_lerobot as convert
    from sahorizon.envs.lerobot import parse_mapping, resolve
    from sahorizon.tasks import get_task

    try:
        get_task(task)
        mapping = parse_mapping(obs or [])
    except KeyError as err:
        raise typer.BadParameter(err.args[0]) from None
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    try:
        summary = convert(resolve(source), out, task, mapping, valid_fraction)
    except (OSError, ValueError, RuntimeError, DemoFileError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{summary.path}: {summary.demos} demos, {summary.frames} frames")
    typer.echo("  keys: " + ", ".join(f"{k} <- {v}" for k, v in summary.keys.items()))
    if summary.skipped:
        typer.echo("  not converted: " + ", ".join(summary.skipped))
