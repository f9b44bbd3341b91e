"""``sahorizon attention label | plot | diagnose | replay | encode``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sahorizon.labelling import LABEL_SOURCES, LabelRequest, get_label_source
from sahorizon.progress import ProgressBars

app = typer.Typer(help="Spatial Attention labels for demonstrations: write, plot, diagnose, replay.",
                  no_args_is_help=True, add_completion=False)


@app.command("label")
def label(
    data: Annotated[Path, typer.Option(help="Demonstrations (robomimic-layout HDF5).")],
    scores: Annotated[Path, typer.Option(help="Score-model folder from `sahorizon train scores`.")],
    out: Annotated[Path | None, typer.Option(help="Label file (default: <data stem>.sa.hdf5 beside DATA).")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it holds something else "
                                            "(a demo file, a policy, another model, rows); refused otherwise.")] = False,
    norm: Annotated[str, typer.Option(help="'squared' ||∇ log π||² (the paper's) or 'plain' ||∇ log π||.")] = "squared",
    expectation: Annotated[str, typer.Option(help="'dataset': the recorded action; 'policy': mean over policy samples.")] = "dataset",
    policy: Annotated[Path | None, typer.Option(help="Policy checkpoint for --expectation policy.")] = None,
    n_samples: Annotated[int, typer.Option(help="Policy samples per step for --expectation policy.")] = 8,
    seed: Annotated[int, typer.Option(help="Seed of the policy samples.")] = 0,
    source: Annotated[str, typer.Option(help="; ".join(f"'{s.name}': {s.summary}" for s in LABEL_SOURCES.values())
                                        + ".")] = "scores",
) -> None:
    """Write SA for every demo step (in the score model's normalised feature space) to a sidecar file.

    Interrupted (Ctrl-C or killed), the scores source resumes: rerun the same command and the demos
    already labelled (kept in OUT.partial) are not labelled again."""
    from sahorizon.attention.labels import LabelOptions

    try:
        spec = get_label_source(source)
        options = LabelOptions(norm, expectation, n_samples, seed)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    request = LabelRequest(data, scores, out, options, policy, overwrite)
    try:
        with ProgressBars() as bars:
            path = spec.write(request, bars)
    except (FileExistsError, FileNotFoundError, KeyError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"wrote {path}")


@app.command("plot")
def plot(
    data: Annotated[Path, typer.Option(help="Demonstrations (robomimic-layout HDF5).")],
    demo: Annotated[int, typer.Option(help="Demo index i (data/demo_<i>).")] = 0,
    labels: Annotated[Path | None, typer.Option(help="Label file (default: <data stem>.sa.hdf5 beside DATA).")] = None,
    out: Annotated[Path | None, typer.Option(help="PNG to write (default: <labels stem>_demo_<i>.png).")] = None,
) -> None:
    """Draw SA along one demonstration with the gripper command and opening."""
    from sahorizon.attention.plot import plot_demo

    try:
        path = plot_demo(data, demo, labels, out)
    except (FileNotFoundError, KeyError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"wrote {path}")


@app.command("diagnose")
def diagnose(
    data: Annotated[Path, typer.Option(help="Demonstrations; the mask/valid demos are diagnosed.")],
    scores: Annotated[Path, typer.Option(help="Score-model folder from `sahorizon train scores`.")],
    radius: Annotated[int, typer.Option(help="Steps around a gripper command change that count as 'near'.")] = 8,
    split: Annotated[str, typer.Option(help="Which mask's demos to diagnose ('all': every demo; right for "
                                       "cross-fitted scores, whose labels are all out-of-fold).")] = "valid",
    truth: Annotated[bool, typer.Option("--truth", help="Also compare with the scripted expert's ground-truth SA "
                                        "(replays each demo's seed; lift and can).")] = False,
) -> None:
    """Print the held-out gain per σ, SA's share per feature group and SA near gripper decisions."""
    from sahorizon.attention.diagnose import diagnose as run
    from sahorizon.attention.labels import load_scores
    from sahorizon.data.hdf5 import DemoFile

    try:
        models = load_scores(scores)
        with DemoFile(data, obs_keys=models.features.config.keys) as f:
            names = list(f.demo_names) if split == "all" else f.split(split)
            episodes = [f.load(n) for n in names]
        if not episodes:
            raise ValueError(f"{data}: mask/{split} lists no demos")
        true_att = kinds = None
        if truth:
            from sahorizon.experts.truth import truth_and_phases

            true_att, kinds = truth_and_phases(data, scores, names, Path(str(scores)) / f"truth_{split}.sa.hdf5")
        result = run(models, episodes, names, radius, true_att, kinds)
    except (FileNotFoundError, KeyError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo("\n".join(result.lines()))


@app.command("replay")
def replay(
    data: Annotated[Path, typer.Option(help="Demonstrations (robomimic-layout HDF5).")],
    labels: Annotated[Path | None, typer.Option(help="SA label file used as a perfect forecast (or use --forecaster).")] = None,
    forecaster: Annotated[Path | None, typer.Option(help="Forecaster folder: its output on each demo action window.")] = None,
    split: Annotated[str, typer.Option(help="Which mask's demos ('all': every demo).")] = "valid",
    pred_horizon: Annotated[int, typer.Option(help="T_H when replaying labels.")] = 32,
    target_avg_horizon: Annotated[float, typer.Option(help="T_avg the threshold is bisected to.")] = 16.0,
    gamma: Annotated[float, typer.Option(help="γ of eq. 21.")] = 0.5,
    t_min: Annotated[int, typer.Option(help="Shortest T_a.")] = 1,
    window: Annotated[int, typer.Option(help="Steps before a grasp/release that count as 'before'.")] = 20,
) -> None:
    """Step the SA rule offline along demos: are chunks before a grasp shorter than elsewhere?"""
    from sahorizon.evaluation.replay import replay_demos

    try:
        result = replay_demos(data, labels, forecaster, split, pred_horizon, target_avg_horizon, gamma, t_min, window)
    except (FileNotFoundError, KeyError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo("\n".join(result.lines()))


@app.command("encode")
def encode(
    data: Annotated[Path, typer.Option(help="Image demonstrations (`sahorizon render-images`); the latents are "
                                            "written into it as obs/<key>.")],
    vae: Annotated[Path, typer.Option(help="Frame VAE folder from `sahorizon train vae`.")],
    key: Annotated[str, typer.Option(help="Observation key of the latents.")] = "vae_latent",
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Encode again where the key exists.")] = False,
) -> None:
    """Write every demo's frame latents (the VAE's posterior means) as a low-dim observation, the `z`
    in which SA is read for image observations (paper §IV-B)."""
    from sahorizon.attention.vae import encode_demos

    try:
        with ProgressBars() as bars:
            frames = encode_demos(data, vae, key, overwrite, progress=bars)
    except (FileExistsError, KeyError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{data}: obs/{key} written for {frames} frames")
