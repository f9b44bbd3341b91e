"""``sahorizon eval``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sahorizon.cli.benchmark import AddressOpt, BackendOpt, MaxStepsOpt, parse_backend
from sahorizon.evaluation.backends import LOCAL
from sahorizon.progress import ProgressBars


def evaluate(
    task: Annotated[str, typer.Option(help="Task: lift, can, square or tool_hang.")],
    checkpoint: Annotated[Path | None, typer.Option(help="Policy checkpoint folder (model.safetensors + config.json).")] = None,
    exec_horizon: Annotated[int | None, typer.Option(help="Fixed execution horizon T_a.")] = None,
    remote: Annotated[str | None, typer.Option(help="Instead of --checkpoint and --exec-horizon: a `sahorizon serve` URL "
                                                    "(ws://HOST:PORT) whose chunks and T_a drive the episodes.")] = None,
    episodes: Annotated[int, typer.Option(help="Test episodes.")] = 50,
    seed_start: Annotated[int, typer.Option(help="First test seed (demos use 0+, selection 200000+).")] = 100_000,
    workers: Annotated[int, typer.Option(help="Parallel worker processes.")] = 1,
    threads: Annotated[int, typer.Option(help="torch threads per worker.")] = 1,
    backend: BackendOpt = None,
    address: AddressOpt = None,
    sampler: Annotated[str | None, typer.Option(
        help="Override the checkpoint's sampler: ddim or ddpm (a diffusion policy), cp (a consistency policy).")] = None,
    num_inference_steps: Annotated[int | None, typer.Option(help="Override DDIM steps, or a consistency policy's jumps (1 or 3).")] = None,
    out: Annotated[Path | None, typer.Option(help="JSON-lines results (default: CHECKPOINT/../evals/"
                                                  "<task>_ta<T_a>_<sampler>.jsonl); re-running resumes.")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Start OUT over if it holds rows of another "
                                            "evaluation or other weights (refused otherwise).")] = False,
    max_steps: MaxStepsOpt = None,
) -> None:
    """Roll a policy out with a fixed horizon (or a served one); one JSON line per episode, then a summary table."""
    from sahorizon.evaluation.evaluate import EvalConfig
    from sahorizon.evaluation.evaluate import evaluate as run_eval

    if remote is not None:
        if checkpoint is not None or exec_horizon is not None or sampler is not None \
                or num_inference_steps is not None or workers != 1 or backend or address or out is None:
            raise typer.BadParameter("with --remote the server chooses policy, sampler and T_a, one episode at a "
                                     "time: give --out, not --checkpoint, --exec-horizon, --sampler, "
                                     "--num-inference-steps, --workers or --backend")
        _remote(remote, task, episodes, seed_start, out, overwrite, max_steps)
        return
    if checkpoint is None or exec_horizon is None:
        raise typer.BadParameter("give --checkpoint and --exec-horizon (or --remote URL)")
    try:
        cfg = EvalConfig(checkpoint, task, exec_horizon, episodes, seed_start, workers, threads, sampler,
                         num_inference_steps, max_steps, parse_backend(backend, address) or LOCAL)
    except (KeyError, ValueError) as err:
        raise typer.BadParameter(str(err)) from None
    if out is None:
        out = checkpoint.resolve().parent / "evals" / f"{task}_ta{exec_horizon}_{sampler or 'default'}.jsonl"
    try:
        with ProgressBars() as bars:
            summary, _ = run_eval(cfg, out, bars, overwrite)
    except (FileExistsError, FileNotFoundError, RuntimeError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    _table(summary, out)


def _remote(url: str, task: str, episodes: int, seed_start: int, out: Path, overwrite: bool,
            max_steps: int | None) -> None:
    from sahorizon.serving.remote_eval import evaluate_remote
    from sahorizon.serving.protocol import ServerError

    try:
        with ProgressBars() as bars:
            summary, _ = evaluate_remote(url, task, list(range(seed_start, seed_start + episodes)), out, bars,
                                         max_steps, overwrite)
    except (ConnectionError, FileExistsError, ServerError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    _table(summary, out)


def _table(s, out: Path) -> None:
    typer.echo(f"results: {out}")
    typer.echo(f"{'episodes':>9} {'success':>8} {'95% CI':>13} {'length':>7} {'samplings':>9} {'T_a':>5} {'ms/chunk':>9} {'p95 ms':>7}")
    typer.echo(f"{s.episodes:>9} {s.success_rate:>8.2f} {f'[{s.ci95[0]:.2f}, {s.ci95[1]:.2f}]':>13} {s.mean_length:>7.1f} "
               f"{s.samplings_per_episode:>9.1f} {s.mean_exec_horizon:>5.1f} {s.sample_ms_mean:>9.1f} {s.sample_ms_p95:>7.1f}")
