"""What every horizon rule looks like: a frozen spec that builds a stateless rule (DESIGN.md, plug-ins).

A **spec** is the rule's typed, frozen, JSON-able parameters (what a result row records and a
benchmark config names); ``spec.build(seed)`` returns the **rule**, whose
``decide(chunk, obs_history, trace)`` picks T_a for one freshly sampled chunk and holds no state,
so one rule serves every episode and thread. ``seed`` is the episode's: rules that draw use it.

How a spec is calibrated to a target mean horizon T_avg (``calibration``):

- ``"none"``: the spec is complete as built from the cell (fixed T_a = the cell's horizon);
- ``"threshold"``: the spec has a scalar ``threshold`` whose growth lengthens the mean T_a
  (C_att of eq. 21); the benchmark bisects it on calibration seeds (``with_threshold``) and may
  ask ``propose_threshold`` for a next guess from the rows a try logged;
- ``"matched"``: the spec copies the T_a distribution another rule reached at its calibration
  (``matched_to``; the random control of where short chunks fall), via ``matched(horizons)``.

A rule that needs what the sampler saw sets ``needs_trace``; the executor then asks the policy
for ``predict_chunk(..., trace=True)`` and passes the :class:`~sahorizon.policies.base.SamplingTrace`
to ``decide``. No rule reaches into a policy's internals.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from sahorizon.policies.base import SamplingTrace

CALIBRATIONS = ("none", "threshold", "matched")


def chunk_rng(chunk: np.ndarray, seed: int) -> np.random.Generator:
    """A generator fixed by the episode's ``seed`` and the chunk's bytes: rules that draw stay
    stateless, and a seeded episode (whose chunks come from its own generator) draws the same."""
    digest = hashlib.blake2b(np.ascontiguousarray(chunk, dtype=np.float64).tobytes(), digest_size=8).digest()
    return np.random.default_rng([int(seed), int.from_bytes(digest, "little")])


@dataclass(frozen=True)
class HorizonDecision:
    exec_horizon: int  # T_a: how many actions of the chunk to execute
    info: Mapping[str, Any] = field(default_factory=dict)  # e.g. the SA forecast, for the chunk records

    def checked(self, chunk_length: int) -> int:
        """T_a as an int, or ``ValueError`` when it lies outside ``[1, chunk_length]`` (the executor and the
        server both execute only what a chunk holds)."""
        t_a = int(self.exec_horizon)
        if not 1 <= t_a <= chunk_length:
            raise ValueError(f"horizon rule returned T_a={t_a}, outside [1, {chunk_length}]")
        return t_a


class HorizonRule(Protocol):
    """Chooses T_a for a freshly sampled chunk. Holds no per-episode state."""

    needs_trace: bool

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray],
               trace: SamplingTrace | None = None) -> HorizonDecision:
        """``chunk`` ``(T_H, 7)`` in env space; ``obs_history`` ``{key: (To, D)}``."""
        ...


@dataclass(frozen=True)
class RuleSpec:
    """Base of every rule spec: a frozen dataclass with a registered ``name`` (see ``rules.RULES``)."""

    name: ClassVar[str] = ""
    calibration: ClassVar[str] = "none"
    matched_to: ClassVar[str | None] = None  # for calibration "matched": whose horizons are copied

    def build(self, seed: int = 0) -> HorizonRule:
        raise NotImplementedError

    @classmethod
    def for_cell(cls, horizon: int, options: Mapping[str, Any]) -> RuleSpec:
        """The spec of a benchmark cell at ``horizon`` (T_a for fixed, T_avg otherwise) before calibration.

        ``options``: the task's entry and the config's rule settings (``forecaster``, ``gamma``, ...).
        """
        raise NotImplementedError

    def model_paths(self) -> dict[str, str]:
        """Model folders the rule reads, by role (``{"forecaster": ...}``): their content identities
        go into the episode's identity, so rows made with other weights are not mixed in."""
        return {}

    # calibration "threshold"
    @property
    def min_exec_horizon(self) -> int:
        """The shortest T_a the rule returns (at threshold 0): a lower T_avg is out of its reach."""
        return 1

    @property
    def threshold(self) -> float:
        raise TypeError(f"rule {self.name!r} has no threshold")

    def with_threshold(self, value: float) -> RuleSpec:
        raise TypeError(f"rule {self.name!r} has no threshold")

    def propose_threshold(self, chunk_infos: Sequence[Mapping[str, Any]], target: float) -> float | None:
        """A next threshold from the per-chunk ``info`` a try logged (None: plain bisection)."""
        return None

    # calibration "matched"
    def matched(self, horizons: Sequence[int]) -> RuleSpec:
        raise TypeError(f"rule {self.name!r} is not matched to another rule")

    def to_dict(self) -> dict[str, Any]:
        """``{"name": ..., <fields>}``, JSON-ready (tuples as lists)."""
        out: dict[str, Any] = {"name": self.name}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_fields(cls, data: Mapping[str, Any]) -> RuleSpec:
        """The spec from its fields (``to_dict`` without ``name``); unknown keys are refused."""
        from sahorizon.config import check_fields

        check_fields(cls, data)
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name in data:
                value = data[f.name]
                kwargs[f.name] = tuple(value) if isinstance(value, list) else value
        return cls(**kwargs)
