"""Compress the plain row files of finished benchmark folders into xz segments, so that
``results/`` stays small in git (the README's rule: under about 20 MB).

    .venv/bin/python benchmarks/compact_results.py [results/<name> ...] [--min-mb 0.25] [--drop-info [--unfinished]]   # default: every folder

A benchmark's row files (``results.jsonl``, ``calibration_episodes.jsonl``) are rolled into the next
``<stem>.NNNN.jsonl.xz`` segment (:meth:`RowLog.roll`, atomic), which every reader already reads
before the plain file, so the rows, their order and every report stay the same; gzip segments of
earlier sessions are stored again as xz (same rows, about 40 % of the bytes). Only folders with a
benchmark ``config.yaml`` are touched (scripts' own rows are left as they are), and a folder whose
rows another process is writing is skipped, not waited for.

``--drop-info`` also empties the per-chunk ``info`` (SA forecasts, DVAC variances: most of a row's
bytes) where no report reads it back, so the rows that stay in the tree are the outcomes, and the
full rows stay in git history (the commit before the one that dropped them):

- a calibration episode's, once its calibration is finished (only an unfinished calibration's next
  try is proposed from the forecasts its tries logged; one without them bisects plainly) and its
  cell is not due to be recalibrated on widened seeds (``off_target_keys``: that calibration starts
  again from the same episodes); such an episode also loses its chunks' wall times and their gaps
  to the previous plan (``jump``, ``gripper_flip``: ``None``), which no report reads of a
  calibration (it pools its chunks' T_a; the tables time test episodes and measure their gaps);
- with ``--unfinished`` too, a calibration episode's whose calibration is under way or due to be
  widened (its forecasts are only what steers its next tries: resumed, it bisects plainly from the
  start and may run its tries again, so use it where the rows weigh more than those tries' time);
- a test episode's, except the one episode per task and disturbance whose SA forecast
  ``plots/sa_episode_*.png`` draws (the SA cell's lowest seed).

It also keeps the chunks' wall times of rows written before the executor rounded them to 4 significant
digits (:func:`sahorizon.execution.timed`) to those digits, as it writes them now: 17-digit times were
half of a compressed test row's bytes, and no table prints more than 4 digits of a time.

Every success, T_a and sampling count stays, and every test episode's timing and gaps, so every table and
figure reads the same.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

from sahorizon.evaluation.benchmark import CALIBRATION_EPISODES, BenchmarkConfig, off_target_keys
from sahorizon.evaluation.results import EpisodeRow, RowsBusyError, calibration_log, episode_log
from sahorizon.execution import ChunkRecord, timed
from sahorizon.rules import rule_from_dict

ROOT = Path(__file__).resolve().parents[1]
# what a finished calibration's episode loses beyond its info: wall times and gaps to the previous plan
CALIBRATION_ONLY = {"sample_seconds": None, "rule_seconds": None, "jump": None, "gripper_flip": None}


def _rounded(chunk: ChunkRecord) -> ChunkRecord:
    """The chunk with its wall times to the 4 significant digits the executor keeps."""
    return replace(chunk, **{k: timed(v) for k in ("sample_seconds", "rule_seconds")
                             if (v := getattr(chunk, k)) is not None})


def _bare(row: EpisodeRow, calibration: bool = False, keep_info: bool = False) -> EpisodeRow | None:
    """The row without its chunks' ``info`` (unless ``keep_info``; and for a finished ``calibration``'s
    episode, their wall times and gaps to the previous plan too), its times rounded as the executor
    rounds them; None: nothing to change."""
    drop = {} if keep_info else {"info": {}, **(CALIBRATION_ONLY if calibration else {})}
    chunks = [replace(_rounded(c), **drop) for c in row.chunks]
    return None if chunks == row.chunks else replace(row, chunks=chunks)


def _calibrating(spec: dict[str, Any]) -> str:
    """What an episode of a calibration and the calibration's row share: the spec, threshold aside."""
    rule = rule_from_dict(spec["rule"])
    if rule.calibration == "threshold":
        rule = rule.with_threshold(1.0)
    return json.dumps({**spec, "rule": rule.to_dict()}, sort_keys=True)


def drop_info(folder: Path, unfinished: bool = False) -> list[str]:
    """Empty the chunks' ``info`` no report reads (see the module's docstring; ``unfinished``: that of
    calibrations under way or due too); one line per file. Only compressed segments are rewritten:
    call after rolling."""
    widening = off_target_keys(BenchmarkConfig.from_yaml(folder / "config.yaml"))  # due or under way
    finished = {_calibrating(r.spec) for r in calibration_log(folder).read() if r.spec and r.key.key() not in widening}
    tries = episode_log(folder, CALIBRATION_EPISODES)
    dropped = tries.rewrite(lambda r: _bare(r, calibration=True,
                                            keep_info=not unfinished and _calibrating(r.spec) not in finished))
    done = [f"{folder.relative_to(ROOT)}: {dropped} calibration episodes rewritten "
            f"(info, timings and gaps dropped{'' if unfinished else ' where finished'}, times rounded)"]
    tests = episode_log(folder)
    first_sa: dict[tuple[str, str], int] = {}
    for r in tests.read():
        if r.cell is not None and r.cell.rule == "sa":
            where = (r.cell.task, r.cell.disturbance)
            first_sa[where] = min(first_sa.get(where, r.seed), r.seed)

    def change(r: EpisodeRow) -> EpisodeRow | None:
        if r.cell is not None and r.cell.rule == "sa" and first_sa.get((r.cell.task, r.cell.disturbance)) == r.seed:
            return _bare(r, keep_info=True)  # the episode plots/sa_episode_*.png draws
        return _bare(r)

    changed = tests.rewrite(change)
    done.append(f"{folder.relative_to(ROOT)}: {changed} test episodes rewritten (info dropped, times rounded)")
    return done


def compact(folder: Path, min_bytes: int = 256_000, info: bool = True, unfinished: bool = False) -> list[str]:
    """Roll each plain row file of ``folder`` of at least ``min_bytes`` (and, without ``info``, drop
    the info no report reads); what was done, one line per file."""
    if not (folder / "config.yaml").is_file():
        return []
    done = []
    rows = episode_log(folder)
    try:
        with rows.exclusive():  # the lock a running benchmark holds for the whole run
            for log in (rows, episode_log(folder, CALIBRATION_EPISODES)):
                if log.path.is_file() and log.path.stat().st_size >= min_bytes:
                    before = log.path.stat().st_size
                    segment = log.roll()
                    done.append(f"{log.path.relative_to(ROOT)}: {before / 1e6:.1f} MB -> {segment.name} "
                                f"{segment.stat().st_size / 1e6:.1f} MB")
                gz = [seg for seg in log.segments() if seg.name.endswith(".gz")]
                if gz:
                    before, kept = sum(seg.stat().st_size for seg in gz), set(log.segments()) - set(gz)
                    log.rewrite(lambda r: None)  # stores them as xz
                    after = sum(seg.stat().st_size for seg in log.segments() if seg not in kept)
                    done.append(f"{folder.relative_to(ROOT)}: {len(gz)} gzip segments of {log.stem} as xz, "
                                f"{before / 1e6:.1f} -> {after / 1e6:.1f} MB")
            if not info:
                done += drop_info(folder, unfinished)
    except RowsBusyError:
        done.append(f"{folder.relative_to(ROOT)}: a benchmark is writing these rows, skipped")
    return done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="*", type=Path, help="results folders (default: every results/* folder)")
    ap.add_argument("--min-mb", type=float, default=0.25, help="leave smaller plain files as they are (default 0.25)")
    ap.add_argument("--drop-info", action="store_true",
                    help="also empty the per-chunk info no report reads (the full rows stay in git history)")
    ap.add_argument("--unfinished", action="store_true",
                    help="with --drop-info, also that of calibrations under way or due (resumed, they bisect plainly "
                         "and run their tries again)")
    args = ap.parse_args()
    if args.unfinished and not args.drop_info:
        ap.error("--unfinished goes with --drop-info")
    folders = args.folders or sorted(p for p in (ROOT / "results").iterdir() if p.is_dir())
    for folder in folders:
        for line in compact(folder.resolve(), int(args.min_mb * 1e6), not args.drop_info, args.unfinished):
            print(line)


if __name__ == "__main__":
    main()
