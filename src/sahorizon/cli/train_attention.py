"""``sahorizon train scores``, ``sahorizon train forecaster`` and ``sahorizon train vae``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sahorizon.outputs import no_empty_folder
from sahorizon.progress import ProgressBars


def _run(out: Path, fn):
    """``fn(progress bars)``'s result, or a one-line error (exit 2); a Ctrl-C leaves the state saved (exit
    130). In a data-parallel run (torchrun) only rank 0 goes on to report; the others end here."""
    try:
        with no_empty_folder(out), ProgressBars() as bars:
            result = fn(bars)
    except KeyboardInterrupt:
        typer.echo("\ninterrupted; state saved. Continue with the same command plus --resume", err=True)
        raise typer.Exit(130) from None
    except (FileExistsError, FileNotFoundError, KeyError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    from sahorizon.training.distributed import is_main

    if not is_main():
        raise typer.Exit(0)
    return result


def scores(
    data: Annotated[Path, typer.Option(help="Demonstrations (robomimic-layout HDF5); its mask/valid demos are held out.")],
    out: Annotated[Path, typer.Option(help="Score-model folder (config.json, model.safetensors, features.json, state/).")],
    extra_data: Annotated[list[Path] | None, typer.Option(help="More demo files of the same task, all used for training.")] = None,
    window: Annotated[int, typer.Option(help="Conditioning action window a_t..a_{t+w-1}.")] = 1,
    steps: Annotated[int, typer.Option(help="Gradient steps.")] = 4000,
    batch_size: Annotated[int, typer.Option(help="Batch size.")] = 512,
    hidden: Annotated[int, typer.Option(help="MLP width.")] = 512,
    depth: Annotated[int, typer.Option(help="Residual blocks.")] = 4,
    lr: Annotated[float, typer.Option(help="Peak AdamW learning rate.")] = 1e-3,
    weight_decay: Annotated[float, typer.Option(help="AdamW weight decay (regularises the conditional fit).")] = 1e-4,
    label_sigma: Annotated[float | None, typer.Option(help="Read SA at this σ instead of choosing it on held-out demos.")] = None,
    jacobian_penalty: Annotated[float, typer.Option(help="Weight of a Jacobian smoothness term on the score network "
                                                    "(the SA authors' regime, our reading; 0: off).")] = 0.0,
    folds: Annotated[int, typer.Option(help="Cross-fit K > 1 models (OUT/fold_<k>): each demo is labelled by a model "
                                       "that did not train on it (K x the training time).")] = 1,
    obs_key: Annotated[list[str] | None, typer.Option(help="Observation key SA is measured in (repeat the option; "
                                                           "default the low-dim state keys; e.g. vae_latent and the "
                                                           "robot0_* keys for images, `attention encode`).")] = None,
    filter_key: Annotated[str | None, typer.Option(help="Only DATA's demos in mask/KEY (robomimic's filter keys: "
                                                        "MH's better / okay / worse, ...); held out: those of them "
                                                        "in mask/valid.")] = None,
    seed: Annotated[int, typer.Option(help="Training seed (fold k uses seed + k).")] = 0,
    threads: Annotated[int, typer.Option(help="torch threads.")] = 2,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an interrupted run in OUT exactly.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it holds something else "
                                            "(a demo file, a policy, another model, rows); refused otherwise.")] = False,
) -> None:
    """Train the score model (conditional + null condition) whose difference gives Spatial Attention."""
    from sahorizon.attention.estimator import EstimatorConfig
    from sahorizon.attention.features import FeatureConfig
    from sahorizon.training.scores import ScoreTrainConfig, train_scores

    try:
        est = EstimatorConfig(hidden=hidden, depth=depth, steps=steps, batch_size=batch_size, lr=lr,
                              weight_decay=weight_decay, label_sigma=label_sigma, jacobian_penalty=jacobian_penalty,
                              threads=threads)
        features = FeatureConfig(keys=tuple(obs_key)) if obs_key else FeatureConfig()
        cfg = ScoreTrainConfig(str(data), str(out), tuple(str(p) for p in extra_data or ()), window, seed, est,
                               features, folds=folds, filter_key=filter_key)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    result = _run(out, lambda p: train_scores(cfg, resume=resume, progress=p, overwrite=overwrite))
    for k, model in enumerate(getattr(result, "models", [result])):
        r = model.estimator.report
        name = f"{out}/fold_{k}" if folds > 1 else str(out)
        typer.echo(f"{name}: {model.info['train_demos']} training demos, {model.info['heldout_demos']} held out")
        typer.echo(f"{'sigma':>7} {'cond DSM':>9} {'uncond DSM':>10} {'gain':>7}")
        for row in r.heldout:
            typer.echo(f"{row.sigma:7.3f} {row.conditional:9.4f} {row.unconditional:10.4f} {row.gain:+7.1%}")
        typer.echo(f"labels read at sigma {r.label_sigma:g} ({r.chosen_by})")


def forecaster(
    data: Annotated[Path, typer.Option(help="Demonstrations; mask/train for training, mask/valid for validation.")],
    out: Annotated[Path, typer.Option(help="Forecaster folder (config.json, model.safetensors, log.jsonl, state/).")],
    labels: Annotated[str | None, typer.Option(help="SA label file (default: the sidecar beside DATA, <stem>.sa.hdf5); "
                                               "'expert': the expert's ground truth (<stem>.sa.expert.hdf5).")] = None,
    pred_horizon: Annotated[int | None, typer.Option(help="T_H (default: the task preset, as the policy's).")] = None,
    steps: Annotated[int, typer.Option(help="Gradient steps.")] = 3000,
    batch_size: Annotated[int, typer.Option(help="Batch size.")] = 256,
    lr: Annotated[float, typer.Option(help="Peak AdamW learning rate.")] = 1e-3,
    d_model: Annotated[int, typer.Option(help="Transformer width.")] = 64,
    n_layers: Annotated[int, typer.Option(help="Transformer layers.")] = 2,
    eval_every: Annotated[int, typer.Option(help="Steps between held-out validations.")] = 250,
    seed: Annotated[int, typer.Option(help="Training seed.")] = 0,
    threads: Annotated[int, typer.Option(help="torch threads.")] = 2,
    obs_key: Annotated[list[str] | None, typer.Option(help="Observation key the forecaster reads (repeat the option; "
                                                           "default the low-dim state keys).")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an interrupted run in OUT.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it holds something else "
                                            "(a demo file, a policy, another model, rows); refused otherwise.")] = False,
) -> None:
    """Train the transformer that forecasts SA along an action chunk (paper §IV-C)."""
    from sahorizon.training.forecaster import ForecasterTrainConfig, train_forecaster

    try:
        cfg = ForecasterTrainConfig(str(data), str(out), labels, pred_horizon, seed, steps,
                                    batch_size, lr, d_model=d_model, n_layers=n_layers, eval_every=eval_every,
                                    threads=threads, obs_keys=tuple(obs_key or ()))
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    _, summary = _run(out, lambda p: train_forecaster(cfg, resume=resume, progress=p, overwrite=overwrite))
    typer.echo(f"{out}: best step {summary['best_step']}, held-out loss {summary['valid_loss']:.4f}, "
               f"Spearman with held-out labels {summary['valid_spearman']:.3f} "
               f"({summary['valid_windows']} held-out windows, T_H {summary['pred_horizon']})")


def vae(
    data: Annotated[Path, typer.Option(help="Image demonstrations (`sahorizon render-images`); mask/train frames for "
                                            "training, mask/valid for validation.")],
    out: Annotated[Path, typer.Option(help="VAE folder (config.json, model.safetensors, log.jsonl, state/).")],
    camera: Annotated[list[str] | None, typer.Option(help="Camera whose frames to encode (repeat the option); "
                                                          "default agentview and robot0_eye_in_hand.")] = None,
    latent_dim: Annotated[int, typer.Option(help="Latent numbers per camera.")] = 16,
    beta: Annotated[float, typer.Option(help="Weight of the KL term (1: the ELBO).")] = 1.0,
    steps: Annotated[int, typer.Option(help="Gradient steps.")] = 3000,
    batch_size: Annotated[int, typer.Option(help="Frames per step (per camera).")] = 64,
    lr: Annotated[float, typer.Option(help="Peak AdamW learning rate.")] = 1e-3,
    eval_every: Annotated[int, typer.Option(help="Steps between held-out validations.")] = 250,
    seed: Annotated[int, typer.Option(help="Training seed.")] = 0,
    threads: Annotated[int, typer.Option(help="torch threads.")] = 2,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an interrupted run in OUT.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it holds something else "
                                            "(a demo file, a policy, another model, rows); refused otherwise.")] = False,
) -> None:
    """Train the frame VAE in whose latent SA is read for image observations (paper §IV-B)."""
    from sahorizon.training.vae import VAETrainConfig, train_vae

    try:
        cfg = VAETrainConfig(str(data), str(out), tuple(camera or ("agentview", "robot0_eye_in_hand")), latent_dim,
                             beta, seed, steps, batch_size, lr, eval_every=eval_every, threads=threads)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    _, summary = _run(out, lambda p: train_vae(cfg, resume=resume, progress=p, overwrite=overwrite))
    typer.echo(f"{out}: best step {summary.get('step', 0)}, held-out loss per frame {summary['valid_loss']:.1f} "
               f"(reconstruction {summary.get('recon', float('nan')):.1f}, KL {summary.get('kl', float('nan')):.1f}; "
               f"{summary['train_frames']} training frames of {summary['image_size']} px)")
