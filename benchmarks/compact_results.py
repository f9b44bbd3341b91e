"""Compress the plain row files of finished benchmark folders into gzip segments, so that
``results/`` stays small in git (the README's rule: under about 20 MB).

    .venv/bin/python benchmarks/compact_results.py [results/<name> ...] [--min-mb 0.25]   # default: every folder

A benchmark's row files (``results.jsonl``, ``calibration_episodes.jsonl``) are rolled into the next
``<stem>.NNNN.jsonl.gz`` segment (:meth:`RowLog.roll`, atomic), which every reader already reads
before the plain file, so the rows, their order and every report stay the same. Only folders with a
benchmark ``config.yaml`` are touched (scripts' own rows are left as they are), and a folder whose
rows another process is writing is skipped, not waited for.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sahorizon.evaluation.benchmark import CALIBRATION_EPISODES
from sahorizon.evaluation.results import RowsBusyError, episode_log

ROOT = Path(__file__).resolve().parents[1]


def compact(folder: Path, min_bytes: int = 256_000) -> list[str]:
    """Roll each plain row file of ``folder`` of at least ``min_bytes``; what was done, one line per file."""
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
    except RowsBusyError:
        done.append(f"{folder.relative_to(ROOT)}: a benchmark is writing these rows, skipped")
    return done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="*", type=Path, help="results folders (default: every results/* folder)")
    ap.add_argument("--min-mb", type=float, default=0.25, help="leave smaller plain files as they are (default 0.25)")
    args = ap.parse_args()
    folders = args.folders or sorted(p for p in (ROOT / "results").iterdir() if p.is_dir())
    for folder in folders:
        for line in compact(folder.resolve(), int(args.min_mb * 1e6)):
            print(line)


if __name__ == "__main__":
    main()
