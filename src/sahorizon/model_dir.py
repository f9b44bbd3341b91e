"""A saved model folder: ``model.safetensors`` + ``config.json``, loadable without training code.

Every trained network of the library (policies, score models, forecasters) is stored so::

    config.json        {..., "format_version": 1}  what to rebuild (the caller's keys)
    model.safetensors  network weights (state_dict keys) and the normaliser's statistics
                       under "normalizer.<field>.min" / "normalizer.<field>.max"

Tensors and JSON only, so loading never runs pickled code (DESIGN.md, "Checkpoints"), and the
statistics cannot be separated from the weights they were trained with. Files are written to
temporaries and renamed, so a reader never sees half a file. This module knows the layout; each
model's ``save``/``load`` knows its own meta keys and how to rebuild itself.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
NORMALIZER_PREFIX = "normalizer."


class CheckpointError(ValueError):
    """A model folder's files exist but do not describe a loadable model."""


def save_model_dir(directory: str | Path, weights: Mapping[str, torch.Tensor],
                   normalizer_state: Mapping[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    """Write weights, normaliser statistics and ``meta`` (+ ``format_version``) to ``directory``."""
    tensors: dict[str, torch.Tensor] = {}
    for key, value in weights.items():
        if key.startswith(NORMALIZER_PREFIX):
            raise ValueError(f"weight name {key!r} collides with the reserved prefix {NORMALIZER_PREFIX!r}")
        tensors[key] = value.detach().to("cpu", copy=True).contiguous()
    for key, value in normalizer_state.items():
        tensors[NORMALIZER_PREFIX + key] = value.detach().to("cpu", copy=True).contiguous()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    with _atomic(directory / WEIGHTS_FILE) as tmp:
        save_file(tensors, str(tmp), metadata={"format": "pt"})
    with _atomic(directory / CONFIG_FILE) as tmp:
        tmp.write_text(json.dumps({**meta, "format_version": FORMAT_VERSION}, indent=2) + "\n")
    return directory


def load_model_dir(directory: str | Path, what: str, required: tuple[str, ...] = (), hint: str = ""
                   ) -> tuple[dict[str, Any], dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """``(meta, weights, normalizer_state)`` of the model folder ``directory``.

    ``what`` names the kind of model in messages ("policy checkpoint", "forecaster"); ``required``
    are meta keys the caller needs; ``hint`` is appended to a missing-file message (how to make
    one). Raises ``FileNotFoundError`` naming the missing folder or file, ``CheckpointError`` for
    bad JSON, missing keys, another format version, an unreadable weights file or no statistics.
    """
    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
    if not directory.is_dir():
        raise FileNotFoundError(f"{what} directory {directory} does not exist{hint}")
    for path in (config_path, weights_path):
        if not path.is_file():
            raise FileNotFoundError(f"{what} {directory} lacks {path.name} (expected {path}){hint}")
    meta = _read_meta(config_path, required)
    try:
        tensors = load_file(str(weights_path))
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{weights_path}: not a readable safetensors file ({e})") from e
    norm_state = {k[len(NORMALIZER_PREFIX):]: v for k, v in tensors.items() if k.startswith(NORMALIZER_PREFIX)}
    weights = {k: v for k, v in tensors.items() if not k.startswith(NORMALIZER_PREFIX)}
    if not norm_state:
        raise CheckpointError(f"{weights_path}: no normaliser statistics ({NORMALIZER_PREFIX}* tensors)")
    return meta, weights, norm_state


def _read_meta(path: Path, required: tuple[str, ...]) -> dict[str, Any]:
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    missing = [k for k in (*required, "format_version") if k not in meta]
    if missing:
        raise CheckpointError(f"{path}: lacks {', '.join(missing)}")
    if meta["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"{path}: format_version {meta['format_version']!r}; this library reads {FORMAT_VERSION}")
    return meta


@contextmanager
def _atomic(target: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success."""
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o644)  # mkstemp makes it owner-only
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(target: str | Path, text: str) -> Path:
    """Write ``text`` to ``target`` through a temporary beside it and a rename: a reader (or a kill)
    never sees half a file."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    with _atomic(target) as tmp:
        tmp.write_text(text)
    return target


_IDS: dict[tuple[str, int, int, int, int], str] = {}


def model_id(directory: str | Path) -> str | None:
    """A content identity of a model folder: sha256 of its ``config.json`` and ``model.safetensors``
    bytes (16 hex digits), so result rows know *which* weights made them, not only where they were.
    None when the folder is not a model folder. Cached per file size and modification time."""
    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
    try:
        c, w = config_path.stat(), weights_path.stat()
    except OSError:
        return None
    key = (str(directory.resolve()), c.st_size, c.st_mtime_ns, w.st_size, w.st_mtime_ns)
    if key not in _IDS:
        digest = hashlib.sha256(config_path.read_bytes())
        with weights_path.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
        _IDS[key] = digest.hexdigest()[:16]
    return _IDS[key]

