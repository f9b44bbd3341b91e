"""One progress-callback shape for every long step, and the one adapter that draws it.

Library functions take ``progress: Progress | None`` and call it with a :class:`ProgressEvent`
(which bar, how far, of how much, a short status). The CLI passes a :class:`ProgressBars`: on a
terminal, one tqdm bar per name, nested in the order they first appear; on anything else (a log
file, a pipe, CI) plain lines — one per bar at most every ``interval`` seconds, and its last —
so a log never fills with carriage returns and cursor escapes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO


@dataclass(frozen=True)
class ProgressEvent:
    name: str  # which bar: "episodes", "calibrate", "train", ...
    done: int
    total: int | None = None
    status: str = ""  # e.g. "loss 0.031" or "C_att 1602 -> mean T_a 15.92"
    unit: str = "it"


Progress = Callable[[ProgressEvent], None]


def emit(progress: Progress | None, name: str, done: int, total: int | None = None, status: str = "",
         unit: str = "it") -> None:
    """Call ``progress`` (when given) with one event."""
    if progress is not None:
        progress(ProgressEvent(name, done, total, status, unit))


class ProgressBars:
    """Draws :class:`ProgressEvent`s: tqdm bars on a terminal, throttled plain lines elsewhere."""

    def __init__(self, stream: TextIO | None = None, interval: float = 10.0, terminal: bool | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self.interval = interval
        self._bars: dict[str, Any] = {}
        self._printed: dict[str, float] = {}  # line mode: when each bar last printed
        self._pending: dict[str, ProgressEvent] = {}  # line mode: a throttled last state

    def __call__(self, event: ProgressEvent) -> None:
        if self.terminal:
            self._draw(event)
            return
        now = time.monotonic()
        last = self._printed.get(event.name)
        final = event.total is not None and event.done >= event.total
        if last is None or final or now - last >= self.interval:
            self._line(event)
            self._printed[event.name] = now
            self._pending.pop(event.name, None)
        else:
            self._pending[event.name] = event

    def _draw(self, event: ProgressEvent) -> None:
        from tqdm import tqdm

        bar = self._bars.get(event.name)
        if bar is None or (event.total is not None and bar.total != event.total):
            if bar is not None:
                bar.close()
            bar = tqdm(total=event.total, desc=event.name, unit=event.unit, position=len(self._bars),
                       leave=True, file=self.stream, dynamic_ncols=True)
            self._bars[event.name] = bar
        bar.n = event.done
        bar.set_postfix_str(event.status, refresh=False)
        bar.refresh()

    def _line(self, event: ProgressEvent) -> None:
        of = f"/{event.total}" if event.total is not None else ""
        pct = f" ({100 * event.done / event.total:.0f} %)" if event.total else ""
        status = f"  {event.status}" if event.status else ""
        unit = f" {event.unit}" if event.unit else ""
        self.stream.write(f"{event.name}: {event.done}{of}{unit}{pct}{status}\n")
        self.stream.flush()

    def close(self) -> None:
        """Close the bars (innermost first); in line mode, print each throttled last state."""
        for bar in reversed(list(self._bars.values())):
            bar.close()
        self._bars.clear()
        for event in self._pending.values():
            self._line(event)
        self._pending.clear()

    def __enter__(self) -> ProgressBars:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
