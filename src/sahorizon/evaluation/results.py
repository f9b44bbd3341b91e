"""Every row that evaluation, calibration and the benchmark write and read, typed (DESIGN.md, Results).

Rows are JSON lines with a ``schema`` version; paths inside them are relative to the project
root (:func:`sahorizon.paths.project_path`), so rows can be committed to ``results/<name>/`` and a
table rebuilt from them on another machine (``sahorizon report``).

Row kinds:

- :class:`EpisodeRow`: one finished episode (``sahorizon eval``, selection rollouts, benchmark
  cells): the :class:`EpisodeResult` of the rollout, the identity of its :class:`EpisodeSpec`
  (``spec``), and for a benchmark its :class:`CellKey` (``cell``), for ``eval`` the evaluation's
  identity (``eval``), for the paper's per-episode protocol its ``calibration``.
- :class:`CalibrationRow`: one calibrated cell, a :class:`CalibrationKey` and its :class:`Calibration`.

A :class:`RowLog` is one appendable file of rows, ``<stem>.jsonl``; once it passes ``roll_bytes``
it is compressed into the next ``<stem>.<n>.jsonl.xz`` segment and a fresh plain file starts, so
a long benchmark can commit its rows as it goes and stay small. Reading yields the segments, then
the plain file. A line an interrupt cut off is skipped (its work is redone by whoever resumes).
Segments were gzip (``.jsonl.gz``) until session 24; those are read as before, and a rewrite
stores them as xz (LZMA, about 40 % of gzip's size on our rows).
"""

from __future__ import annotations

import fcntl
import gzip
import json
import lzma
import os
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from sahorizon.execution import ChunkRecord
from sahorizon.paths import project_path

SCHEMA_VERSION = 1
ROLL_BYTES = 1 << 20  # a plain segment above this is compressed (rows with forecasts compress ~9x); 1 MiB, so a
# running benchmark's committed plain files stay small (4 MiB pieces compress 10 % better: 432 against 474 KB)
SEGMENT_SUFFIXES = (".jsonl.gz", ".jsonl.xz")  # read both; xz is written, and wins over a gz of its number


def _read_segment(path: Path):
    """A segment opened as text in its own compression (by its suffix)."""
    return lzma.open(path, "rt") if path.name.endswith(".xz") else gzip.open(path, "rt")


def json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"cannot write {type(x).__name__} to JSON")


def _check_schema(data: Mapping[str, Any], kind: str) -> None:
    version = data.get("schema", SCHEMA_VERSION)  # rows written before versioning have this layout
    if not isinstance(version, int) or version > SCHEMA_VERSION:
        raise ValueError(f"{kind} row of schema {version!r}; this sahorizon reads up to {SCHEMA_VERSION} (upgrade it)")


def _known(cls: type, data: Mapping[str, Any]) -> dict[str, Any]:
    names = {f.name for f in fields(cls)}
    return {k: v for k, v in data.items() if k in names}


class _Key:
    """What the key types share: a JSON dict, its canonical string (for lookups), and the inverse."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def key(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Any:
        return cls(**_known(cls, data))


# ------------------------------------------------------------------ episodes
@dataclass(frozen=True)
class CellKey(_Key):
    """One benchmark table cell before seeds: ``horizon`` is T_a for fixed, T_avg for adaptive rules."""

    task: str
    disturbance: str  # the config's name for it
    rule: str
    horizon: int
    checkpoint: str
    protocol: str = "global"
    disturbance_config: Mapping[str, Any] = field(default_factory=dict)
    coherence: str = "none"  # the config's name for the coherence option (sahorizon.coherence)

    def __post_init__(self) -> None:
        object.__setattr__(self, "checkpoint", project_path(self.checkpoint))
        object.__setattr__(self, "horizon", int(self.horizon))
        object.__setattr__(self, "disturbance_config", dict(self.disturbance_config))

    def __hash__(self) -> int:  # disturbance_config is a dict
        return hash(self.key())

    @property
    def variant(self) -> str:
        """The rule and its coherence option: ``sa``, or ``sa + inpaint``."""
        return self.rule if self.coherence == "none" else f"{self.rule} + {self.coherence}"

    @property
    def label(self) -> str:
        """The rule as tables name it: ``sa``, ``sa + inpaint``, or ``sa (per-episode)`` for the paper's protocol."""
        return self.variant if self.protocol == "global" else f"{self.variant} ({self.protocol})"


@dataclass
class EpisodeResult:
    """What one closed-loop episode did (:func:`sahorizon.evaluation.rollout.rollout`)."""

    seed: int
    success: bool
    length: int  # control steps taken
    num_samplings: int  # chunks sampled
    mean_exec_horizon: float  # mean T_a over the episode's chunks
    mean_sample_seconds: float
    chunks: list[ChunkRecord] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)  # e.g. meta["disturbance"]: what the disturbance did
    episode_seconds: float | None = None  # wall clock of reset + every step (one core); None in older rows

    @property
    def trigger_step(self) -> int | None:
        return self.meta.get("disturbance", {}).get("trigger_step")


@dataclass
class EpisodeRow(EpisodeResult):
    """An :class:`EpisodeResult` with what it belongs to (see the module docstring)."""

    spec: dict[str, Any] = field(default_factory=dict)  # EpisodeSpec.identity()
    cell: CellKey | None = None
    eval: dict[str, Any] | None = None
    protocol: str | None = None  # "per-episode" for the paper's protocol
    calibration: dict[str, Any] | None = None
    schema: int = SCHEMA_VERSION

    @classmethod
    def of(cls, result: EpisodeResult, **extra: Any) -> EpisodeRow:
        return cls(**{f.name: getattr(result, f.name) for f in fields(EpisodeResult)}, **extra)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["cell"] = None if self.cell is None else self.cell.to_dict()
        return {k: v for k, v in out.items() if v is not None}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeRow:
        _check_schema(data, "episode")
        data = _known(cls, data)
        data["chunks"] = [ChunkRecord(**_known(ChunkRecord, c)) for c in data.get("chunks", [])]
        if data.get("cell") is not None:
            data["cell"] = CellKey.from_dict(data["cell"])
        spec = dict(data.get("spec") or {})
        for key in ("checkpoint", "forecaster"):
            if spec.get(key):
                spec[key] = project_path(spec[key])
        data["spec"] = spec
        if data.get("eval") and data["eval"].get("checkpoint"):
            data["eval"] = {**data["eval"], "checkpoint": project_path(data["eval"]["checkpoint"])}
        return cls(**data)

    def key(self) -> tuple[str, int]:
        """What a resume or a summary counts once: the cell (or evaluation) and the seed."""
        owner = self.cell.key() if self.cell is not None else json.dumps(self.eval or self.spec, sort_keys=True)
        return owner, int(self.seed)


# ------------------------------------------------------------------ calibrations
@dataclass(frozen=True)
class CalibrationKey(_Key):
    """What one C_att is calibrated for; the matched rules of a key share its calibration."""

    task: str
    disturbance: str
    checkpoint: str
    target_avg_horizon: float  # stored as an int when whole, so keys compare as the benchmark wrote them
    rule: str = "sa"
    coherence: str = "none"

    def __post_init__(self) -> None:
        object.__setattr__(self, "checkpoint", project_path(self.checkpoint))
        t = self.target_avg_horizon
        object.__setattr__(self, "target_avg_horizon", int(t) if float(t).is_integer() else float(t))


@dataclass
class Calibration:
    """A rule's threshold (C_att for SA) found on calibration seeds, and how it was reached."""

    c_att: float
    mean_exec_horizon: float  # achieved at c_att on the calibration episodes
    converged: bool
    target_avg_horizon: float
    history: list[tuple[float, float]] = field(default_factory=list)  # (c_att, mean T_a) per try
    horizons: list[int] = field(default_factory=list)  # every chunk's T_a at c_att (the matched rules' pool)
    seeds: list[int] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Calibration:
        data = _known(cls, data)
        data["history"] = [tuple(h) for h in data.get("history", [])]
        return cls(**data)


@dataclass
class CalibrationRow:
    key: CalibrationKey
    calibration: Calibration
    spec: dict[str, Any] = field(default_factory=dict)  # the calibrated EpisodeSpec's identity (CLI runs)
    schema: int = SCHEMA_VERSION

    def to_dict(self) -> dict[str, Any]:
        return {"schema": self.schema, "key": self.key.to_dict(), "calibration": self.calibration.to_dict(),
                **({"spec": self.spec} if self.spec else {})}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CalibrationRow:
        _check_schema(data, "calibration")
        return cls(CalibrationKey.from_dict(data["key"]), Calibration.from_dict(data["calibration"]),
                   dict(data.get("spec") or {}), int(data.get("schema", SCHEMA_VERSION)))


Row = TypeVar("Row", EpisodeRow, CalibrationRow)


class RowsBusyError(RuntimeError):
    """Another process holds a row file's lock."""


# ------------------------------------------------------------------ files
class RowLog:
    """An appendable JSON-lines file of one row kind, rolled into compressed segments when large."""

    def __init__(self, path: str | Path, kind: type[Row], roll_bytes: int = ROLL_BYTES):
        self.path = Path(path)
        if not self.path.name.endswith(".jsonl"):
            raise ValueError(f"{self.path}: a row file's name ends in .jsonl")
        self.kind, self.roll_bytes = kind, roll_bytes
        self.stem = self.path.name[: -len(".jsonl")]

    def segments(self) -> list[Path]:
        """The compressed segments, oldest first (``<stem>.0001.jsonl.xz``, ...); where a rewrite was
        stopped between writing a segment's xz copy and removing its gz, the xz one."""
        found: dict[str, Path] = {}
        for suffix in SEGMENT_SUFFIXES:  # xz last, so it replaces a gz of the same number
            for seg in self.path.parent.glob(f"{self.stem}.[0-9][0-9][0-9][0-9]{suffix}"):
                found[seg.name[: -len(suffix)]] = seg
        return [found[k] for k in sorted(found)]

    def exists(self) -> bool:
        return self.path.exists() or bool(self.segments())

    def lines(self) -> Iterator[tuple[str, int, str]]:
        """``(file, line number, text)`` of every line, segments first."""
        for seg in self.segments():
            with _read_segment(seg) as fh:
                for lineno, line in enumerate(fh, 1):
                    yield seg.name, lineno, line
        if self.path.exists():
            for lineno, line in enumerate(self.path.read_text().splitlines(), 1):
                yield self.path.name, lineno, line

    def iter(self) -> Iterator[tuple[str, Row]]:
        """``("file:line", row)`` of every whole line; a line cut off by an interrupt is skipped."""
        for name, lineno, line in self.lines():
            if not line.strip():
                continue
            try:
                data = json.loads(line)
            except json.JSONDecodeError:
                continue
            try:
                yield f"{self.path.parent / name}:{lineno}", self.kind.from_dict(data)
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"{self.path.parent / name}:{lineno}: not a {self.kind.__name__} ({err})") from None

    def read(self) -> list[Row]:
        return [row for _, row in self.iter()]

    @contextmanager
    def exclusive(self) -> Iterator[None]:
        """Hold the file's lock for a whole run: a second writer of the same rows is refused at once
        (two runs at once would both run the seeds neither had finished)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        lock = self.path.with_name(self.path.name + ".lock")
        with lock.open("a") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise RowsBusyError(f"{self.path}: another sahorizon process is writing these rows (it holds {lock}); "
                                    f"wait for it to finish or use another output") from None
            try:
                yield
            finally:
                lock.unlink(missing_ok=True)
                fcntl.flock(fh, fcntl.LOCK_UN)

    def remove(self) -> None:
        """Delete every segment and the plain file (``--overwrite``)."""
        for seg in self.segments():
            seg.unlink()
        self.path.unlink(missing_ok=True)

    def append(self, row: Row) -> None:
        """Append one row; a last line an interrupt cut off is closed first, so it stays alone."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(row.to_dict(), default=json_default) + "\n"
        with self.path.open("a+b") as fh:
            cut = fh.tell() > 0 and (fh.seek(-1, 2), fh.read(1))[1] != b"\n"
            fh.write((("\n" if cut else "") + text).encode())
            size = fh.tell()
        if size > self.roll_bytes:
            self.roll()

    def roll(self) -> Path:
        """Compress the plain file into the next segment (atomically) and start a fresh one."""
        segments = self.segments()
        number = int(segments[-1].name.split(".")[-3]) + 1 if segments else 1
        target = self.path.with_name(f"{self.stem}.{number:04d}{SEGMENT_SUFFIXES[-1]}")
        tmp = target.with_name(target.name + ".tmp")
        with self.path.open("rb") as src, lzma.open(tmp, "wb", preset=6) as dst:
            dst.write(src.read())
        os.replace(tmp, target)
        self.path.unlink()
        return target

    def rewrite(self, change: Callable[[Row], Row | None]) -> int:
        """Rewrite every compressed segment through ``change`` (each segment atomically; a row it
        returns None for is kept as it was); how many rows changed. A gzip segment is stored as xz
        even where no row changed (its gz removed after the xz is in place). The plain file, which a
        running benchmark appends to, is left alone: roll it first to include it. Lines cut off by an
        interrupt are dropped, as every reader skips them."""
        changed = 0
        for seg in self.segments():
            xz = seg.name.endswith(SEGMENT_SUFFIXES[-1])
            lines, dirty = [], not xz
            with _read_segment(seg) as fh:
                for line in fh:
                    try:
                        row = self.kind.from_dict(json.loads(line))
                    except json.JSONDecodeError:
                        dirty = True
                        continue
                    new = change(row)
                    if new is not None:
                        changed, dirty, row = changed + 1, True, new
                        line = json.dumps(row.to_dict(), default=json_default) + "\n"
                    lines.append(line)
            if dirty:
                target = seg if xz else seg.with_name(seg.name[: -len(".gz")] + ".xz")
                tmp = target.with_name(target.name + ".tmp")
                with lzma.open(tmp, "wt", preset=6) as dst:
                    dst.writelines(lines)
                os.replace(tmp, target)
                if target != seg:
                    seg.unlink()
        return changed


def episode_log(directory: str | Path, name: str = "results.jsonl") -> RowLog:
    return RowLog(Path(directory) / name, EpisodeRow)


def calibration_log(directory: str | Path, name: str = "calibration.jsonl") -> RowLog:
    return RowLog(Path(directory) / name, CalibrationRow)


class DuplicateRowsWarning(UserWarning):
    """A row file held the same (cell or evaluation, seed) more than once; it is counted once."""


def unique(rows: list[EpisodeRow], where: str | None = None) -> list[EpisodeRow]:
    """One row per (cell or evaluation, seed), the last written; duplicates (two writers at once
    before rows were locked, or a roll killed midway) are counted once, with a warning naming ``where``."""
    kept = {row.key(): row for row in rows}
    if where is not None and len(kept) < len(rows):
        warnings.warn(f"{where}: {len(rows) - len(kept)} duplicate rows (same cell and seed) counted once",
                      DuplicateRowsWarning, stacklevel=2)
    return list(kept.values())
