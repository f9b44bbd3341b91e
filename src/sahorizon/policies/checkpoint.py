"""Policy checkpoints: ``model.safetensors`` + ``config.json``, loadable without training code.

Layout of a checkpoint directory::

    config.json        {"policy": "<name in POLICIES>", "config": {...}, "format_version": 1}
    model.safetensors  network weights (state_dict keys) and the normaliser's statistics
                       under "normalizer.<field>.min" / "normalizer.<field>.max"

Why this shape: tensors and JSON only, so loading never runs pickled code (DESIGN.md,
"Checkpoints"), and the statistics cannot be separated from the weights they were trained
with (style 8). A policy class is checkpointable when it is an ``nn.Module`` registered in
``POLICIES`` with class attributes ``name`` and ``config_class`` (``from_dict``), instance
attributes ``config`` (``to_dict``) and ``normalizer``, and ``__init__(config, normalizer)``.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from sahorizon.data.normalizer import MinMaxNormalizer

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
NORMALIZER_PREFIX = "normalizer."


class CheckpointError(ValueError):
    """A checkpoint file exists but does not describe a loadable policy."""


def save_policy(policy: nn.Module, directory: str | Path) -> Path:
    """Write ``policy`` to ``directory`` (created if needed); returns the directory.

    Files are written to temporaries and renamed, so a reader never sees half a file.
    """
    from sahorizon.policies import POLICIES  # the registry imports this module

    name = getattr(type(policy), "name", None)
    if POLICIES.get(name) is not type(policy):
        raise TypeError(
            f"{type(policy).__name__} is not registered in sahorizon.policies.POLICIES under its name {name!r}; "
            "a checkpoint of it could not be loaded"
        )
    tensors: dict[str, torch.Tensor] = {}
    for key, value in policy.state_dict().items():
        if key.startswith(NORMALIZER_PREFIX):
            raise ValueError(f"weight name {key!r} collides with the reserved prefix {NORMALIZER_PREFIX!r}")
        tensors[key] = value.detach().to("cpu", copy=True).contiguous()
    for key, value in policy.normalizer.state_dict().items():
        tensors[NORMALIZER_PREFIX + key] = value.detach().to("cpu", copy=True).contiguous()
    meta = {"policy": name, "config": policy.config.to_dict(), "format_version": FORMAT_VERSION}

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    with _atomic(directory / WEIGHTS_FILE) as tmp:
        save_file(tensors, str(tmp), metadata={"format": "pt"})
    with _atomic(directory / CONFIG_FILE) as tmp:
        tmp.write_text(json.dumps(meta, indent=2) + "\n")
    return directory


def load_policy(directory: str | Path, device: str | torch.device = "cpu") -> nn.Module:
    """Rebuild the policy saved in ``directory``, in eval mode on ``device``.

    Raises ``FileNotFoundError`` naming a missing file, ``CheckpointError`` (a ``ValueError``)
    for an unknown policy name (with a suggestion), a bad config, missing/unexpected weights or
    a shape mismatch (naming the weight), or normaliser statistics that do not fit the config.
    """
    from sahorizon.policies import get_policy_class  # the registry imports this module

    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
    if not directory.is_dir():
        raise FileNotFoundError(f"policy checkpoint directory {directory} does not exist")
    for path in (config_path, weights_path):
        if not path.is_file():
            raise FileNotFoundError(f"policy checkpoint {directory} lacks {path.name} (expected {path})")

    meta = _read_meta(config_path)
    try:
        cls = get_policy_class(meta["policy"])
        config = cls.config_class.from_dict(meta["config"])
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"{config_path}: {_message(e)}") from e

    try:
        tensors = load_file(str(weights_path))
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{weights_path}: not a readable safetensors file ({e})") from e
    norm_state = {k[len(NORMALIZER_PREFIX) :]: v for k, v in tensors.items() if k.startswith(NORMALIZER_PREFIX)}
    weights = {k: v for k, v in tensors.items() if not k.startswith(NORMALIZER_PREFIX)}
    if not norm_state:
        raise CheckpointError(f"{weights_path}: no normaliser statistics ({NORMALIZER_PREFIX}* tensors)")
    try:
        policy = cls(config, MinMaxNormalizer.from_state_dict(norm_state))
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"{weights_path}: normaliser statistics do not fit {config_path.name}: {_message(e)}") from e

    _check_weights(policy.state_dict(), weights, weights_path)
    policy.load_state_dict(weights, strict=True)
    return policy.to(device).eval()


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    missing = [k for k in ("policy", "config", "format_version") if k not in meta]
    if missing:
        raise CheckpointError(f"{path}: lacks {', '.join(missing)}")
    if meta["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"{path}: format_version {meta['format_version']!r}; this library reads {FORMAT_VERSION}")
    return meta


def _check_weights(expected: dict[str, torch.Tensor], found: dict[str, torch.Tensor], path: Path) -> None:
    missing = [k for k in expected if k not in found]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise CheckpointError(f"{path}: weight {missing[0]!r} is missing{more}; the config's network expects it")
    unexpected = [k for k in found if k not in expected]
    if unexpected:
        more = f" (and {len(unexpected) - 1} more)" if len(unexpected) > 1 else ""
        raise CheckpointError(f"{path}: unexpected weight {unexpected[0]!r}{more}; the config's network has no such weight")
    for key, want in expected.items():
        got = found[key]
        if got.shape != want.shape:
            raise CheckpointError(
                f"{path}: weight {key!r} has shape {tuple(got.shape)}, the config's network expects {tuple(want.shape)}"
            )


def _message(e: BaseException) -> str:
    # KeyError's str() is the repr of its argument; show the message itself.
    return str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)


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
