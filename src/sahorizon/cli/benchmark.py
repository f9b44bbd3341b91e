"""``sahorizon calibrate`` and ``sahorizon benchmark``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from sahorizon.evaluation.backends import Backend
from sahorizon.progress import ProgressBars, ProgressEvent

BackendOpt = Annotated[str | None, typer.Option(
    help="Where episodes run: local (worker processes, the default) or ray (`pip install 'sahorizon[ray]'`).")]
AddressOpt = Annotated[str | None, typer.Option(
    help="With --backend ray: a running cluster, 'auto' or HOST:PORT (default: start a Ray on this machine).")]
MaxStepsOpt = Annotated[int | None, typer.Option(
    help="Cut episodes at this many steps (default: the task's limit; for smoke runs).")]


def parse_backend(backend: str | None, address: str | None) -> Backend | None:
    """The backend the --backend/--address options name (None: neither given)."""
    if backend is None and address is None:
        return None
    try:
        return Backend(backend or ("ray" if address else "local"), address)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None


def calibrate(
    checkpoint: Annotated[Path, typer.Option(help="Policy checkpoint folder.")],
    forecaster: Annotated[Path, typer.Option(help="Forecaster folder from `sahorizon train forecaster`.")],
    task: Annotated[str, typer.Option(help="Task: lift, can, square.")],
    target_avg_horizon: Annotated[float, typer.Option(help="T_avg: the mean T_a to reach.")] = 16.0,
    disturbance: Annotated[str, typer.Option(help="none, moving or jumping.")] = "none",
    trigger_distance: Annotated[float, typer.Option(help="Disturbance trigger: gripper-object distance (m).")] = 0.06,
    speed: Annotated[float, typer.Option(help="Moving object speed (m/s).")] = 0.05,
    magnitude: Annotated[float, typer.Option(help="Jumping object displacement (m).")] = 0.06,
    disturbance_seed: Annotated[int, typer.Option(help="Seed of the per-episode push direction.")] = 0,
    episodes: Annotated[int, typer.Option(help="Calibration episodes per bisection step (global protocol).")] = 20,
    seed_start: Annotated[int, typer.Option(help="First calibration seed (keep apart from test seeds 100000+).")] = 300_000,
    tolerance: Annotated[float, typer.Option(help="Stop when the mean T_a is within T_avg ± this.")] = 0.5,
    initial_c_att: Annotated[float | None, typer.Option(help="First C_att tried (default: solved offline from the "
                                                         "forecasts of a first run at T_a = T_H).")] = None,
    gamma: Annotated[float, typer.Option(help="γ of eq. 21 (rate Att^(1/(2γ+1))).")] = 0.5,
    t_min: Annotated[int, typer.Option(help="Shortest T_a the rule may return.")] = 1,
    protocol: Annotated[str, typer.Option(help="'global' (one C_att) or 'per-episode' (the paper's: each "
                                          "episode re-run until its own mean T_a is on target; writes those runs).")] = "global",
    workers: Annotated[int, typer.Option(help="Parallel worker processes.")] = 1,
    threads: Annotated[int, typer.Option(help="torch threads per worker.")] = 1,
    max_steps: MaxStepsOpt = None,
    backend: BackendOpt = None,
    address: AddressOpt = None,
    out: Annotated[Path | None, typer.Option(help="Where to save (default: CHECKPOINT/../calibrations/"
                                                  "<task>_<disturbance>_tavg<T_avg>[_per-episode].json[l]).")] = None,
) -> None:
    """Find the SA threshold C_att that gives a mean horizon of T_avg, by bisection."""
    from sahorizon.envs.disturbance import DisturbanceConfig
    from sahorizon.evaluation.calibrate import CalibrationConfig, calibrate_per_episode
    from sahorizon.evaluation.calibrate import calibrate as run
    from sahorizon.evaluation.jobs import EpisodeSpec
    from sahorizon.evaluation.results import CalibrationKey, CalibrationRow, episode_log, json_default
    from sahorizon.model_dir import write_text_atomic
    from sahorizon.rules import SASpec

    where = parse_backend(backend, address)
    try:
        dist = DisturbanceConfig(disturbance, trigger_distance, speed, magnitude, disturbance_seed)
        cfg = CalibrationConfig(target_avg_horizon, tolerance, initial_c_att=initial_c_att, episodes=episodes,
                                seed_start=seed_start)
        spec = EpisodeSpec(task, str(checkpoint), SASpec(str(forecaster), 1.0, gamma, t_min), disturbance=dist,
                           max_steps=max_steps)
        if protocol not in ("global", "per-episode"):
            raise ValueError(f"--protocol must be 'global' or 'per-episode', got {protocol!r}")
        if protocol == "per-episode" and where is not None and where.kind != "local":
            raise ValueError("--protocol per-episode runs its episodes one by one in this process; --backend is "
                             "for the global protocol (a benchmark with protocol: per-episode runs them on its backend)")
    except (KeyError, ValueError) as err:
        raise typer.BadParameter(str(err)) from None
    stem = f"{task}_{disturbance}_tavg{target_avg_horizon:g}"
    if protocol == "per-episode":
        path = out or checkpoint.resolve().parent / "calibrations" / f"{stem}_per-episode.jsonl"
        log = episode_log(path.parent, path.name)
        with ProgressBars() as bars:
            for i, seed in enumerate(cfg.seeds):
                log.append(calibrate_per_episode(spec.with_seed(seed), [seed], cfg, threads)[0])
                bars(ProgressEvent("per-episode calibration", i + 1, cfg.episodes, unit="ep"))
        typer.echo(f"wrote {path} (results labelled protocol: per-episode)")
        return
    try:
        with ProgressBars() as bars:
            result = run(spec, cfg, workers, threads, bars, "bisect C_att", backend=where or Backend())
    except (FileNotFoundError, KeyError, RuntimeError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    path = out or checkpoint.resolve().parent / "calibrations" / f"{stem}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    key = CalibrationKey(task, disturbance, str(checkpoint), target_avg_horizon)
    record = CalibrationRow(key, result, spec.identity())
    write_text_atomic(path, json.dumps(record.to_dict(), indent=1, default=json_default) + "\n")
    state = "converged" if result.converged else "NOT converged (closest kept)"
    typer.echo(f"C_att {result.c_att:.6g}: mean T_a {result.mean_exec_horizon:.2f} on {episodes} calibration "
               f"episodes, {state}, {len(result.history)} tries -> {path}")
    if not result.converged:
        typer.echo(f"error: mean T_a {target_avg_horizon:g} ± {tolerance:g} was not reached (the longest T_a the rule "
                   f"gave averaged {max(m for _, m in result.history):.2f})", err=True)
        raise typer.Exit(1)


def benchmark(
    config: Annotated[Path, typer.Option(help="Benchmark YAML (see benchmarks/lift_can.yaml).")],
    episodes: Annotated[int | None, typer.Option(help="Override the config's test episodes per cell.")] = None,
    workers: Annotated[int | None, typer.Option(help="Override the config's worker processes.")] = None,
    backend: Annotated[str | None, typer.Option(help="Override the config's backend: local or ray "
                                                     "(`pip install 'sahorizon[ray]'`).")] = None,
    address: AddressOpt = None,
    out: Annotated[Path | None, typer.Option(help="Override the config's output folder.")] = None,
    task: Annotated[list[str] | None, typer.Option(help="Run only these of the config's tasks (repeatable).")] = None,
    checkpoint: Annotated[list[str] | None, typer.Option(
        help="Run only these of the config's checkpoints, as paths from here (repeatable); "
             "adds a training seed to a sweep without re-running the others.")] = None,
    disturbance: Annotated[list[str] | None, typer.Option(
        help="Run only these of the config's disturbances (repeatable), e.g. the disturbed cells first.")] = None,
    rule: Annotated[list[str] | None, typer.Option(
        help="Run only these of the config's rules (repeatable), e.g. the fixed horizons first; the pareto "
             "cells go with fixed and sa, and a matched rule (random) needs the one it copies.")] = None,
) -> None:
    """Calibrate, run {task × disturbance × rule × checkpoint × episode}, write tables and plots (resumable)."""
    from dataclasses import replace

    from sahorizon.evaluation.benchmark import BenchmarkConfig, run_benchmark

    try:
        cfg = BenchmarkConfig.from_yaml(config)
        overrides = {k: v for k, v in (("episodes", episodes), ("workers", workers), ("out", str(out) if out else None),
                                       ("backend", parse_backend(backend, address))) if v is not None}
        sweep = cfg = replace(cfg, **overrides)
        if task or checkpoint or disturbance or rule:
            try:  # narrowed whole: the headline keeps only the disturbances that stay
                cfg = cfg.only(task, checkpoint, disturbance, rule)
            except ValueError as err:
                raise ValueError(f"{config}: {err}") from None
    except (FileNotFoundError, KeyError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    try:
        with ProgressBars() as bars:
            path = run_benchmark(cfg, bars, sweep)
    except (FileExistsError, FileNotFoundError, RuntimeError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        typer.echo("\ninterrupted; finished episodes are kept. Re-run the same command to continue.", err=True)
        raise typer.Exit(130) from None
    typer.echo((path / "table.md").read_text())
    typer.echo(f"tables: {path / 'table.md'}, {path / 'table.csv'}; plots: {path / 'plots'}")
