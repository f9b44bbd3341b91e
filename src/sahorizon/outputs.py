"""What an output path already holds, and the one guard every writing command calls (issue F).

A command that writes refuses a path that holds something of another kind — a demonstration
file, SA labels, a policy checkpoint or training run, a score model, a forecaster, a frame VAE,
result rows — naming what is there, unless the user passes ``--overwrite``; a path that holds the
command's own kind is left to the command (resume, re-label, append rows). An input is never an
output.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

DEMOS, LABELS = "a demonstration file", "an SA label file"
POLICY, POLICY_RUN = "a policy checkpoint", "a policy training run"
DISTILL_RUN = "a consistency distillation run"
SCORES, CROSSFIT, FORECASTER = "a score model", "cross-fitted score models", "a forecaster"
VAE = "a frame VAE"
ROWS, BENCHMARK = "result rows", "benchmark rows"
BUSY = "an HDF5 file that cannot be opened now"  # e.g. locked by a process writing it
TRAINING = "an unfinished training state"  # state/ (and a log) before the first model is saved
_STATE_ONLY = {"state", "state.tmp", "state.old", "log.jsonl"}


class OutputExistsError(FileExistsError):
    """The output path holds something the command would destroy."""


def kind_of(path: str | Path) -> str | None:
    """A short description of what ``path`` holds (None: nothing, or an empty folder)."""
    path = Path(path)
    if not path.exists():
        return None
    if path.is_dir():
        return _folder_kind(path)
    if path.suffix in (".jsonl", ".gz", ".xz"):  # plain rows or a compressed segment (*.jsonl.gz, *.jsonl.xz)
        return ROWS
    return _hdf5_kind(path) or f"a file ({path.stat().st_size} bytes)"


def _folder_kind(path: Path) -> str | None:
    names = {p.name for p in path.iterdir()}
    if not names:
        return None
    if "crossfit.json" in names or any(n.startswith("fold_") for n in names):
        return CROSSFIT
    if {"results.jsonl", "calibration.jsonl", "config.yaml"} & names or any(n.startswith("results.0") for n in names):
        return BENCHMARK
    if "state" in names and names <= _STATE_ONLY:
        return TRAINING
    meta = _json(path / "config.json")
    if isinstance(meta, dict):
        if "policy" in meta:
            return POLICY
        if "estimator" in meta:
            return SCORES
        if "features" in meta and "config" in meta:
            return FORECASTER
        if "vae" in meta:
            return VAE
        if "data" in meta and "out" in meta:
            return DISTILL_RUN if "teacher" in meta else POLICY_RUN
    if {"checkpoints", "best", "final"} & names:
        return POLICY_RUN
    return f"a folder of other files ({', '.join(sorted(names)[:4])}{', ...' if len(names) > 4 else ''})"


def _json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _hdf5_kind(path: Path) -> str | None:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            data = f.get("data")
            if data is not None and "env_args" in data.attrs:
                return DEMOS
            if "label_sigma" in f.attrs or "source" in f.attrs:
                return LABELS
            return "an HDF5 file"
    except OSError:
        with path.open("rb") as fh:
            return BUSY if fh.read(8) == b"\x89HDF\r\n\x1a\n" else None


def guard_output(out: str | Path, writes: str, *, overwrite: bool = False, inputs: tuple[str | Path, ...] = (),
                 also: tuple[str, ...] = ()) -> None:
    """Refuse ``out`` when it holds something other than ``writes`` (or the ``also`` kinds).

    ``inputs`` are the command's inputs: writing over one of them is refused even with
    ``overwrite``; otherwise ``overwrite`` removes what is there. Raises
    :class:`OutputExistsError` with what is there and how to proceed.
    """
    out = Path(out)
    for source in inputs:
        if Path(source).exists() and out.exists() and out.resolve() == Path(source).resolve():
            raise OutputExistsError(f"{out} is also an input of this command; the output must go elsewhere")
    there = kind_of(out)
    if there == BUSY:
        raise OutputExistsError(f"{out}: {there} (is another process writing it?); wait for it or use another output")
    if there is None or there == writes or there in also:
        return
    if overwrite:
        shutil.rmtree(out) if out.is_dir() else out.unlink()
        return
    raise OutputExistsError(f"{out} holds {there}, not {writes}; choose another output path, "
                            f"or pass --overwrite to replace it")


@contextmanager
def no_empty_folder(out: str | Path) -> Iterator[None]:
    """If the wrapped work fails, remove ``out`` when it did not exist before and is left empty."""
    out = Path(out)
    existed = out.exists()
    try:
        yield
    except BaseException:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise
