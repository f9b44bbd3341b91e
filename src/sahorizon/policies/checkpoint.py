"""Policy checkpoints: a model folder (:mod:`sahorizon.model_dir`) naming the policy class.

``config.json`` holds ``{"policy": "<name in POLICIES>", "config": {...}, "format_version": 1}``;
``model.safetensors`` the network weights and the normaliser's statistics. A policy class is
checkpointable when it is an ``nn.Module`` registered in ``POLICIES`` with class attributes
``name`` and ``config_class`` (``from_dict``), instance attributes ``config`` (``to_dict``) and
``normalizer``, and ``__init__(config, normalizer)``.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.model_dir import CONFIG_FILE, WEIGHTS_FILE, CheckpointError, load_model_dir, save_model_dir
from sahorizon.policies.registry import POLICIES, get_policy_class

__all__ = ["CheckpointError", "load_policy", "save_policy"]


def save_policy(policy: nn.Module, directory: str | Path) -> Path:
    """Write ``policy`` to ``directory`` (created if needed); returns the directory."""
    name = getattr(type(policy), "name", None)
    if POLICIES.get(name) is not type(policy):
        raise TypeError(
            f"{type(policy).__name__} is not registered in sahorizon.policies.registry.POLICIES under its name {name!r}; "
            "a checkpoint of it could not be loaded"
        )
    return save_model_dir(directory, policy.state_dict(), policy.normalizer.state_dict(),
                          {"policy": name, "config": policy.config.to_dict()})


def load_policy(directory: str | Path, device: str | torch.device = "cpu") -> nn.Module:
    """Rebuild the policy saved in ``directory``, in eval mode on ``device``.

    Raises ``FileNotFoundError`` naming a missing file, ``CheckpointError`` (a ``ValueError``)
    for an unknown policy name (with a suggestion), a bad config, missing/unexpected weights or
    a shape mismatch (naming the weight), or normaliser statistics that do not fit the config.
    """
    directory = Path(directory)
    meta, weights, norm_state = load_model_dir(directory, "policy checkpoint", required=("policy", "config"))
    config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
    try:
        cls = get_policy_class(meta["policy"])
        config = cls.config_class.from_dict(meta["config"])
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"{config_path}: {_message(e)}") from e
    try:
        policy = cls(config, MinMaxNormalizer.from_state_dict(norm_state))
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"{weights_path}: normaliser statistics do not fit {config_path.name}: {_message(e)}") from e

    _check_weights(policy.state_dict(), weights, weights_path)
    policy.load_state_dict(weights, strict=True)
    return policy.to(device).eval()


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
