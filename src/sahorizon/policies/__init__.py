"""Action-chunking policies: one explicit registry, checkpoint I/O, the shared protocol.

Add a policy by importing its class here and listing it in ``POLICIES`` (DESIGN.md, style 6:
no registration by import side effect).
"""

from __future__ import annotations

from sahorizon.policies._config import did_you_mean
from sahorizon.policies.base import ChunkPolicy, PolicySpec
from sahorizon.policies.checkpoint import CheckpointError, load_policy, save_policy
from sahorizon.policies.diffusion import DiffusionPolicy, DiffusionPolicyConfig
from sahorizon.policies.unet import PAPER, ConditionalUnet1D, UNetConfig

POLICIES: dict[str, type] = {
    "diffusion": DiffusionPolicy,
}


def get_policy_class(name: str) -> type:
    """The policy class registered as ``name``; unknown names get a "did you mean" error."""
    try:
        return POLICIES[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown policy {name!r}{did_you_mean(str(name), POLICIES)}; known: {', '.join(POLICIES)}"
        ) from None


__all__ = [
    "PAPER",
    "POLICIES",
    "CheckpointError",
    "ChunkPolicy",
    "ConditionalUnet1D",
    "DiffusionPolicy",
    "DiffusionPolicyConfig",
    "PolicySpec",
    "UNetConfig",
    "get_policy_class",
    "load_policy",
    "save_policy",
]
