"""``sahorizon train policy``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from sahorizon.outputs import no_empty_folder
from sahorizon.progress import ProgressBars

app = typer.Typer(help="Train models: the base policy, its consistency student, the SA score model, the SA forecaster, "
                       "the frame VAE.",
                  no_args_is_help=True, add_completion=False)


# the options every policy training run has (run folder: training/run.py)
RunFolder = Annotated[Path, typer.Option(help="Run folder: config, log, state, checkpoints, best/, final/.")]
EvalEvery = Annotated[int, typer.Option(help="Steps between selection rollouts (0: none; best = final).")]
EvalEpisodes = Annotated[int, typer.Option(help="Selection rollouts per evaluation (seeds 200000+).")]
EvalWorkers = Annotated[int, typer.Option(help="Processes for selection rollouts.")]
ExecHorizon = Annotated[int | None, typer.Option(help="Fixed T_a in selection rollouts (default 16 / 32).")]
KeepBest = Annotated[int, typer.Option(help="Checkpoints kept by selection success.")]
SaveEvery = Annotated[int, typer.Option(help="Steps between resumable-state saves.")]
Threads = Annotated[int, typer.Option(help="torch threads.")]
Device = Annotated[str, typer.Option(help="cpu, or cuda[:N] (under torchrun each process the GPU of its "
                                          "LOCAL_RANK, NCCL; not tested here, where there is no GPU).")]
Resume = Annotated[bool, typer.Option("--resume", help="Continue the interrupted run in OUT exactly.")]
Steps = Annotated[int | None, typer.Option(help="Gradient steps (default: task preset; lift 3000).")]
WarmupSteps = Annotated[int, typer.Option(help="Linear warm-up steps.")]
FilterKey = Annotated[str | None, typer.Option(help="Only the demos of mask/KEY (robomimic's filter keys: MH's "
                                                    "better / okay / worse, 20_percent_train with its _valid "
                                                    "sibling, ...), split by mask/train and mask/valid.")]


@app.command("policy")
def policy(
    data: Annotated[Path, typer.Option(help="Demonstrations (robomimic-layout HDF5).")],
    out: RunFolder,
    seed: Annotated[int, typer.Option(help="Training seed (weights, batches, noise).")] = 0,
    steps: Steps = None,
    batch_size: Annotated[int, typer.Option(help="Batch size.")] = 256,
    lr: Annotated[float, typer.Option(help="Peak AdamW learning rate (warm-up, then cosine); DP uses 1e-4, "
                                            "too slow for a CPU budget of a few thousand steps (README).")] = 5e-4,
    warmup_steps: WarmupSteps = 200,
    pred_horizon: Annotated[int | None, typer.Option(help="T_H (default: 32 lift/can, 64 square/tool_hang).")] = None,
    obs_horizon: Annotated[int, typer.Option(help="T_o: observation frames the policy reads (DP's 2).")] = 2,
    down_dims: Annotated[str, typer.Option(help="UNet widths, comma-separated; 'paper' = 256,512,1024.")] = "64,128,256",
    sampler: Annotated[str, typer.Option(help="Sampler stored with the checkpoint: ddim (16 steps) or ddpm (100).")] = "ddim",
    prediction_type: Annotated[str, typer.Option(help="What the UNet predicts: epsilon (DP's), v_prediction (the "
                                                      "velocity; the teacher of `train consistency --output v`) "
                                                      "or sample.")] = "epsilon",
    camera: Annotated[list[str] | None, typer.Option(help="A vision policy: read this camera's frames "
                                                          "(obs/<camera>_image; repeat the option; `sahorizon "
                                                          "render-images` makes them). Default: low-dim only.")] = None,
    obs_key: Annotated[list[str] | None, typer.Option(help="Low-dim observation key the policy reads (repeat the "
                                                           "option). Default: object + robot state, or the robot's "
                                                           "state only (eef pos, quat, gripper) with --camera.")] = None,
    canonical_quats: Annotated[bool, typer.Option("--canonical-quats", help="Put each quaternion among the keys "
                                                  "(robomimic's object poses, robot0_eef_quat) whose sign flips "
                                                  "between the demos' frames on the hemisphere of its demos' mean "
                                                  "(Square's nut-to-hand quaternion flips at the grasp).")] = False,
    vision_width: Annotated[int, typer.Option(help="Image encoder's first-stage channels (ResNet-18: 64; "
                                                   "32 is the half-width one; a multiple of 16).")] = 64,
    crop: Annotated[int | None, typer.Option(help="Random-crop size while training (default: the frames' size "
                                                  "- 8, DP's 76 of 84; the centre crop at inference).")] = None,
    filter_key: FilterKey = None,
    eval_every: EvalEvery = 0,
    eval_episodes: EvalEpisodes = 10,
    eval_workers: EvalWorkers = 1,
    exec_horizon: ExecHorizon = None,
    keep_best: KeepBest = 5,
    save_every: SaveEvery = 500,
    threads: Threads = 2,
    device: Device = "cpu",
    resume: Resume = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it holds something else "
                                            "(a demo file, a policy, another model, rows); refused otherwise.")] = False,
) -> None:
    """Train a Diffusion Policy (1-D temporal UNet, DDPM training, EMA weights)."""
    from sahorizon.training.policy import TrainConfig, train_policy

    dims = (256, 512, 1024) if down_dims == "paper" else tuple(int(x) for x in down_dims.split(","))
    try:
        cfg = TrainConfig(data=str(data), out=str(out), seed=seed, steps=steps, batch_size=batch_size, lr=lr,
                          warmup_steps=warmup_steps, pred_horizon=pred_horizon, obs_horizon=obs_horizon, down_dims=dims, sampler=sampler,
                          prediction_type=prediction_type, cameras=tuple(camera or ()), vision_width=vision_width,
                          obs_keys=tuple(obs_key) if obs_key else None, canonical_quats=canonical_quats,
                          crop=crop, filter_key=filter_key, eval_every=eval_every, eval_episodes=eval_episodes, eval_workers=eval_workers,
                          exec_horizon=exec_horizon, keep_best=keep_best, save_every=save_every, threads=threads,
                          device=device)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    _run(lambda bars: train_policy(cfg, resume=resume, progress=bars, overwrite=overwrite), out)


def _run(train: Callable[[ProgressBars], Any], out: Path) -> None:
    """A policy training run with progress bars: the summary, or a one-line error (exit 2); a Ctrl-C
    leaves the state saved (exit 130)."""
    try:
        with no_empty_folder(out), ProgressBars() as bars:
            result = train(bars)
    except KeyboardInterrupt:
        typer.echo("\ninterrupted; state saved. Continue with the same command plus --resume", err=True)
        raise typer.Exit(130) from None
    except (FileExistsError, FileNotFoundError, ValueError) as err:  # CheckpointError is a ValueError
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    from sahorizon.training.distributed import is_main

    if not is_main():  # a data-parallel run (torchrun): rank 0 reports
        return
    typer.echo(f"{result.out}: {result.steps} steps in {result.seconds:.0f} s, final loss {result.final_loss:.4f}")
    for row in result.best:
        typer.echo(f"  step {row['step']}: selection success {row['success_rate']:.0%}")
    typer.echo(f"best checkpoint: {result.out / 'best'}")


@app.command("consistency")
def consistency(
    teacher: Annotated[Path, typer.Option(help="The Diffusion Policy checkpoint to distil (e.g. artifacts/lift_policy).")],
    data: Annotated[Path, typer.Option(help="Demonstrations of the teacher's task (robomimic-layout HDF5).")],
    out: RunFolder,
    seed: Annotated[int, typer.Option(help="Distillation seed (batches, noise levels, noise).")] = 0,
    steps: Steps = None,
    batch_size: Annotated[int, typer.Option(help="Batch size (CP's 64; a step costs about 4 teacher passes).")] = 64,
    lr: Annotated[float, typer.Option(help="Peak AdamW learning rate (warm-up, then cosine); CP's 1e-4.")] = 1e-4,
    warmup_steps: WarmupSteps = 200,
    ode_steps: Annotated[int, typer.Option(help="Teacher DDIM steps per distillation target (CP: 1).")] = 1,
    skip: Annotated[int | None, typer.Option(help="Noise levels per teacher DDIM step (default: DDIM-16's "
                                                   "spacing, 6 of 100).")] = None,
    target: Annotated[str, typer.Option(help="Where distilled jumps land: ctm (any lower level, CP's) or cm "
                                              "(clean only: plain consistency distillation, cheaper).")] = "ctm",
    dsm_weight: Annotated[float, typer.Option(help="Weight of the denoising term next to the CTM term (CP: 1).")] = 1.0,
    dsm_level: Annotated[str, typer.Option(help="The denoising term's jumps: clean (CP's code) or same (CTM's "
                                                 "denoiser at its own level, apart from the jump to clean).")] = "clean",
    chain_steps: Annotated[int, typer.Option(help="N > 0: jumps start only from the levels an N-step sampling "
                                                   "starts from (3: 90/60/30, CP-1's top among them); 0: any "
                                                   "level, as CP.")] = 0,
    output: Annotated[str, typer.Option(help="The student's output: epsilon (the teacher's ε; warm start = the "
                                              "teacher's jump), edm (CP's preconditioning: CP-1's clean chunk "
                                              "does not multiply the network's error by 7) or hybrid (edm at the "
                                              "top level, where σ > 2, epsilon below: CP-3's later jumps start "
                                              "from the teacher's own) or v (a v_prediction teacher's velocity: "
                                              "its warm start at every level, without the factor 7).")] = "epsilon",
    init: Annotated[Path | None, typer.Option(help="Start from this consistency student of the same teacher "
                                                   "(e.g. a finished run's final/, with a fresh schedule) instead "
                                                   "of the teacher's warm start.")] = None,
    num_inference_steps: Annotated[int, typer.Option(help="Jumps the checkpoint samples with by default "
                                                          "(1 or 3; `eval --num-inference-steps` overrides).")] = 1,
    eval_every: EvalEvery = 0,
    eval_episodes: EvalEpisodes = 10,
    eval_workers: EvalWorkers = 1,
    exec_horizon: ExecHorizon = None,
    keep_best: KeepBest = 5,
    save_every: SaveEvery = 500,
    threads: Threads = 2,
    device: Device = "cpu",
    resume: Resume = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it holds something else; "
                                            "refused otherwise.")] = False,
) -> None:
    """Distil a Consistency Policy (CTM + DSM, Prasad et al. 2024) from a trained Diffusion Policy."""
    from sahorizon.training.consistency import DistillConfig, distill_consistency

    try:
        cfg = DistillConfig(teacher=str(teacher), data=str(data), out=str(out), seed=seed, steps=steps,
                            batch_size=batch_size, lr=lr, warmup_steps=warmup_steps, ode_steps=ode_steps, skip=skip,
                            target=target, dsm_weight=dsm_weight, dsm_level=dsm_level, chain_steps=chain_steps,
                            output=output, init=None if init is None else str(init),
                            num_inference_steps=num_inference_steps, eval_every=eval_every,
                            eval_episodes=eval_episodes, eval_workers=eval_workers, exec_horizon=exec_horizon,
                            keep_best=keep_best, save_every=save_every, threads=threads,
                            device=device)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    _run(lambda bars: distill_consistency(cfg, resume=resume, progress=bars, overwrite=overwrite), out)


from sahorizon.cli.train_attention import forecaster, scores, vae  # noqa: E402  (registered on the same group)

app.command("scores")(scores)
app.command("forecaster")(forecaster)
app.command("vae")(vae)
