"""Typed result rows: JSON round trips, schema versions, appending after an interrupt, rolling into gzip."""

import gzip
import json
import lzma

import pytest

from sahorizon.evaluation.results import (SCHEMA_VERSION, Calibration, CalibrationKey, CalibrationRow, CellKey,
                                          EpisodeRow, RowLog, calibration_log, episode_log, unique)
from sahorizon.execution import ChunkRecord


def _row(seed, cell=None, **extra):
    chunks = [ChunkRecord(0, 16, 0.05, 0.001, {"forecast": [1.0] * 4}), ChunkRecord(16, 8, 0.05, 0.001)]
    return EpisodeRow(seed, seed % 2 == 0, 24, 2, 12.0, 0.05, chunks, {"disturbance": {"trigger_step": 3}},
                      spec={"task": "lift"}, cell=cell, **extra)


CELL = CellKey("lift", "moving", "sa", 16, "runs/p/best", "global", {"kind": "moving", "speed": 0.05})


def test_missing_file_reads_as_empty(tmp_path):
    log = episode_log(tmp_path)
    assert log.read() == [] and not log.exists()


def test_rows_round_trip_with_their_schema_version(tmp_path):
    log = episode_log(tmp_path)
    rows = [_row(1, CELL), _row(2, eval={"checkpoint": "runs/p/best", "task": "lift"})]
    for r in rows:
        log.append(r)
    assert log.read() == rows
    first = json.loads((tmp_path / "results.jsonl").read_text().splitlines()[0])
    assert first["schema"] == SCHEMA_VERSION and first["cell"]["rule"] == "sa" and "eval" not in first
    assert rows[0].trigger_step == 3 and rows[0].key() == (CELL.key(), 1)


def test_newer_schema_and_foreign_lines_are_refused_with_file_and_line(tmp_path):
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps({**_row(1).to_dict(), "schema": SCHEMA_VERSION + 1}) + "\n")
    with pytest.raises(ValueError, match=r"results.jsonl:1: .*schema"):
        episode_log(tmp_path).read()
    path.write_text('{"seed": 3}\n')
    with pytest.raises(ValueError, match=r"results.jsonl:1: not a EpisodeRow"):
        episode_log(tmp_path).read()


def test_append_after_cut_line_keeps_new_row_whole_and_blank_lines_are_skipped(tmp_path):
    log = episode_log(tmp_path)
    log.append(_row(1))
    with log.path.open("a") as fh:
        fh.write('\n{"seed": 2, "succ')  # a blank line, then an interrupt cut this line off
    log.append(_row(3))
    assert [r.seed for r in log.read()] == [1, 3]
    assert [where.rsplit(":", 1)[1] for where, _ in log.iter()] == ["1", "4"]  # line numbers, for errors


def test_a_large_file_rolls_into_xz_segments_read_in_order(tmp_path):
    log = RowLog(tmp_path / "results.jsonl", EpisodeRow, roll_bytes=1500)
    rows = [_row(s, CELL) for s in range(12)]
    for r in rows:
        log.append(r)
    segments = log.segments()
    assert len(segments) >= 2 and segments[0].name == "results.0001.jsonl.xz"
    assert lzma.decompress(segments[0].read_bytes()).count(b"\n") >= 1
    assert log.read() == rows and log.exists()
    assert unique(log.read() + rows[:3]) == rows  # a roll killed midway repeats rows: counted once


def _as_gzip(seg):
    """An earlier session's segment: the same lines in ``<stem>.NNNN.jsonl.gz``."""
    old = seg.with_name(seg.name[: -len(".xz")] + ".gz")
    old.write_bytes(gzip.compress(lzma.decompress(seg.read_bytes())))
    seg.unlink()
    return old


def test_gzip_segments_of_earlier_runs_are_read_in_number_order_and_rewritten_as_xz(tmp_path):
    log = RowLog(tmp_path / "results.jsonl", EpisodeRow, roll_bytes=1500)
    rows = [_row(s, CELL) for s in range(12)]
    for r in rows:
        log.append(r)
    first, *rest = log.segments()
    old = _as_gzip(first)  # 0001 gz, the rest xz
    assert log.segments() == [old, *rest] and log.read() == rows
    assert log.rewrite(lambda r: None) == 0  # nothing changed, yet the gz is stored as xz
    assert log.segments() == [first, *rest] and not old.exists() and log.read() == rows
    assert len(lzma.decompress(first.read_bytes())) > 0 and not list(tmp_path.glob("*.tmp"))
    # a rewrite stopped after writing the xz and before removing the gz: the xz one is read, once
    old.write_bytes(gzip.compress(b"not rows at all\n"))
    assert log.segments() == [first, *rest] and log.read() == rows


def test_rewrite_changes_segments_atomically_and_leaves_the_plain_file(tmp_path):
    log = RowLog(tmp_path / "results.jsonl", EpisodeRow, roll_bytes=1500)
    rows = [_row(s, CELL) for s in range(12)]
    for r in rows:
        log.append(r)
    plain = log.path.read_text() if log.path.exists() else None
    bare = [c if not c.info else ChunkRecord(c.step, c.exec_horizon, c.sample_seconds, c.rule_seconds)
            for c in rows[0].chunks]
    changed = log.rewrite(lambda r: EpisodeRow(**{**r.__dict__, "chunks": bare}) if r.seed % 2 == 0 else None)
    back = log.read()
    in_segments = len(back) - (len(plain.splitlines()) if plain else 0)
    assert changed == len([r for r in back[:in_segments] if r.seed % 2 == 0]) > 0
    assert [r.seed for r in back] == list(range(12))
    for r, old in zip(back, rows):
        edited = r.seed % 2 == 0 and back.index(r) < in_segments
        assert r.chunks[0].info == ({} if edited else {"forecast": [1.0] * 4})
        assert (r.success, r.num_samplings, r.mean_exec_horizon) == (old.success, old.num_samplings,
                                                                      old.mean_exec_horizon)
    assert (log.path.read_text() if log.path.exists() else None) == plain
    assert not list(tmp_path.glob("*.tmp"))


def test_calibration_rows_and_keys(tmp_path):
    log = calibration_log(tmp_path)
    cal = Calibration(12.5, 16.1, True, 16.0, [(1e12, 32.0), (12.5, 16.1)], [16, 15, 17], [300000])
    row = CalibrationRow(CalibrationKey("lift", "none", "runs/p/best", 16.0), cal)
    log.append(row)
    back = log.read()[0]
    assert back == row and back.key.target_avg_horizon == 16 and isinstance(back.key.target_avg_horizon, int)
    assert back.calibration.history == [(1e12, 32.0), (12.5, 16.1)]


def test_machine_paths_inside_the_project_become_relative(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "p").mkdir(parents=True)
    cell = CellKey("lift", "none", "fixed", 16, str(tmp_path / "runs" / "p"))
    assert cell.checkpoint == "runs/p"
    row = EpisodeRow.from_dict({**_row(1).to_dict(), "spec": {"checkpoint": str(tmp_path / "runs" / "p")}})
    assert row.spec["checkpoint"] == "runs/p"
    assert CellKey("lift", "none", "fixed", 16, "/elsewhere/p").checkpoint == "/elsewhere/p"
