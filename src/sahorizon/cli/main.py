"""``sahorizon`` command line: thin sub-commands over library functions."""

from __future__ import annotations

import signal
from types import FrameType

import typer

from sahorizon.cli import attention as attention_cmd
from sahorizon.cli import benchmark as benchmark_cmd
from sahorizon.cli import collect as collect_cmd
from sahorizon.cli import data as data_cmd
from sahorizon.cli import evaluate as evaluate_cmd
from sahorizon.cli import report as report_cmd
from sahorizon.cli import serve as serve_cmd
from sahorizon.cli import train as train_cmd

app = typer.Typer(
    name="sahorizon",
    help="Adaptive execution horizons for action-chunking policies from Spatial Attention.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("collect")(collect_cmd.collect)
app.command("render-images")(collect_cmd.render_images)
app.command("inspect")(collect_cmd.inspect)
app.add_typer(data_cmd.app, name="data")
app.add_typer(train_cmd.app, name="train")
app.command("eval")(evaluate_cmd.evaluate)
app.add_typer(attention_cmd.app, name="attention")
app.command("calibrate")(benchmark_cmd.calibrate)
app.command("benchmark")(benchmark_cmd.benchmark)
app.command("report")(report_cmd.report)
app.command("serve")(serve_cmd.serve)


def _terminate_as_interrupt(signum: int, frame: FrameType | None) -> None:
    """A SIGTERM (``kill``, a job manager's stop) ends a command as Ctrl-C does: training saves its state,
    a benchmark keeps its finished episodes and releases its lock. It goes through the current SIGINT
    handler where that is a Python function (so a held interrupt waits for the update), and raises at
    once where SIGINT is ignored, as it is for a job started in the background with ``&``."""
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):
        handler(signum, frame)
    else:
        raise KeyboardInterrupt


def main() -> None:
    """The ``sahorizon`` executable: the app, with SIGTERM taken as an interrupt."""
    signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    app()


if __name__ == "__main__":
    main()
