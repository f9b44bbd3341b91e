"""``sahorizon serve``."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer


def serve(
    checkpoint: Annotated[Path, typer.Option(help="Policy checkpoint folder (model.safetensors + config.json).")],
    exec_horizon: Annotated[int | None, typer.Option(help="Serve a fixed T_a (instead of SA).")] = None,
    forecaster: Annotated[Path | None, typer.Option(help="SA forecaster folder: serve the SA rule (eq. 21).")] = None,
    c_att: Annotated[float | None, typer.Option(help="SA threshold C_att (from `sahorizon calibrate`).")] = None,
    gamma: Annotated[float, typer.Option(help="SA exponent γ of eq. 21.")] = 0.5,
    task: Annotated[str | None, typer.Option(help="Task the policy is for, told to clients and checked against "
                                                  "the policy's observations.")] = None,
    host: Annotated[str, typer.Option(help="Address to listen on (127.0.0.1: this machine only).")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port (websocket and GET /healthz).")] = 8000,
    max_message_bytes: Annotated[int, typer.Option(help="Largest request accepted; a larger one closes its "
                                                        "connection (code 1009).")] = 1 << 20,
    threads: Annotated[int, typer.Option(help="torch threads of the sampling thread.")] = 1,
    sampler: Annotated[str | None, typer.Option(help="Override the checkpoint's sampler (ddim, ddpm, cp).")] = None,
    num_inference_steps: Annotated[int | None, typer.Option(help="Override DDIM steps or CP jumps (1 or 3).")] = None,
) -> None:
    """Serve chunks and their adaptive T_a over a websocket (msgpack; protocol in sahorizon.serving.protocol)."""
    from sahorizon.rules import FixedSpec, SASpec
    from sahorizon.serving.server import ServeConfig, ServeError, serve_forever

    if (exec_horizon is None) == (forecaster is None) or (forecaster is not None) != (c_att is not None):
        raise typer.BadParameter("give --exec-horizon N, or --forecaster F with --c-att C")
    try:
        rule = FixedSpec(exec_horizon) if exec_horizon is not None else SASpec(str(forecaster), c_att, gamma)
        cfg = ServeConfig(str(checkpoint), rule, task, host, port, max_message_bytes, threads, sampler,
                          num_inference_steps)
    except (TypeError, ValueError) as err:
        raise typer.BadParameter(str(err)) from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")

    def ready(url: str, meta: dict) -> None:
        typer.echo(f"serving {meta['checkpoint']} ({meta['policy']}, rule {meta['rule']['name']}) on {url}; "
                   f"health: {url.replace('ws://', 'http://')}/healthz", err=True)

    try:
        serve_forever(cfg, ready)
    except ServeError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        typer.echo("\nstopped", err=True)
        raise typer.Exit(130) from None
