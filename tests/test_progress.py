"""The one progress adapter: plain, throttled lines off a terminal; nested tqdm bars on one."""

import io

from sahorizon.progress import ProgressBars, ProgressEvent, emit


def test_log_mode_prints_plain_throttled_lines_and_the_last_state():
    out = io.StringIO()
    with ProgressBars(out, interval=3600, terminal=False) as bars:
        emit(bars, "calibrate", 0, 2, "C_att 1602", unit="cell")
        for i in range(1, 40):
            emit(bars, "episodes", i, 40, unit="ep")
        emit(bars, "episodes", 40, 40, unit="ep")
        emit(bars, "calibrate", 1, 2, "C_att 900", unit="cell")
    lines = out.getvalue().splitlines()
    assert lines == ["calibrate: 0/2 cell (0 %)  C_att 1602", "episodes: 1/40 ep (2 %)", "episodes: 40/40 ep (100 %)",
                     "calibrate: 1/2 cell (50 %)  C_att 900"]
    assert "\r" not in out.getvalue() and "\x1b" not in out.getvalue()


def test_terminal_mode_draws_one_bar_per_name():
    out = io.StringIO()
    bars = ProgressBars(out, terminal=True)
    bars(ProgressEvent("train", 5, 10, "loss 0.1"))
    bars(ProgressEvent("episodes", 1, 4))
    bars(ProgressEvent("train", 6, 10, "loss 0.09"))
    assert list(bars._bars) == ["train", "episodes"] and bars._bars["train"].n == 6
    bars.close()
    assert "train" in out.getvalue() and "loss 0.09" in out.getvalue()


def test_emit_without_a_callback_is_a_no_op():
    emit(None, "x", 1, 2)
