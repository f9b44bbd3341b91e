"""The oracle of *where* to resample: short chunks while the hand approaches the object.

It reads what no deployed rule could rely on, the simulator's object position (the first three
numbers of robomimic's ``object`` vector: every task's object pose starts with its world position,
sahorizon.tasks), the end-effector position and the finger opening, from the newest observation
frame. The *contact zone* is where the hand is within ``radius`` of the object and, with
``open_only``, the gripper is still open (finger opening above ``OPEN_OPENING``: before the grasp,
not while carrying the object). In the zone the chunk is cut after ``near`` actions, elsewhere
after ``far``. With ``lookahead`` a far chunk is also cut where its own planned positions first
come within ``radius`` of the object, so no long chunk carries the hand blind into the zone
(where contact, and a disturbance, happens).

``oracle`` calibrates ``near`` (the threshold: a float; a chunk in the zone gets ``floor(near)`` or
``floor(near) + 1`` actions, the latter with probability ``near - floor(near)``, drawn from the
episode's seed and the chunk like the random rule, so the mean T_a grows smoothly with ``near``) with ``far`` = T_H, so it reaches the same T_avg as every other
rule at the same price: the upper bound of what knowing where contact happens can give a horizon
rule (issue G). ``near_far`` is the same rule with both horizons given, no lookahead and no
gripper test, calibrated on nothing: issue G's probe of whether short chunks near the object hurt
(e.g. 2 near, 32 elsewhere).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sahorizon.policies.base import SamplingTrace
from sahorizon.rules.base import HorizonDecision, RuleSpec, chunk_rng
from sahorizon.rules.threshold import offline_threshold

OBJECT_KEY, EEF_KEY, GRIPPER_KEY = "object", "robot0_eef_pos", "robot0_gripper_qpos"
OPEN_OPENING = 0.06  # m between the Panda's fingers: 0.079 open, ~0.04 around Lift's cube, ~0 closed


def object_distance(obs_history: Mapping[str, np.ndarray]) -> float:
    """Metres from the end effector to the object's centre in the newest frame of ``{key: (To, D)}``."""
    missing = [k for k in (OBJECT_KEY, EEF_KEY) if k not in obs_history]
    if missing:
        raise KeyError(f"the oracle rule reads observations {missing}, which the policy does not take")
    obj = np.asarray(obs_history[OBJECT_KEY])[-1, :3]
    eef = np.asarray(obs_history[EEF_KEY])[-1, :3]
    return float(np.linalg.norm(eef - obj))


def gripper_open(obs_history: Mapping[str, np.ndarray]) -> bool:
    if GRIPPER_KEY not in obs_history:
        raise KeyError(f"the oracle rule with open_only reads {GRIPPER_KEY!r}, which the policy does not take")
    fingers = np.asarray(obs_history[GRIPPER_KEY])[-1]
    return bool(fingers[0] - fingers[1] > OPEN_OPENING)


def planned_entry(chunk: np.ndarray, obs_history: Mapping[str, np.ndarray], radius: float,
                  open_only: bool = False) -> int | None:
    """The first step of ``chunk`` ``(T_H, 7)`` whose commanded position lies within ``radius`` of the
    object's current position (None: the plan stays outside); with ``open_only``, only steps whose
    planned gripper command is open (``<= 0``: before the plan grasps) count."""
    chunk = np.asarray(chunk)
    inside = np.linalg.norm(chunk[:, :3] - np.asarray(obs_history[OBJECT_KEY])[-1, :3], axis=-1) < radius
    if open_only:
        inside &= chunk[:, 6] <= 0
    steps = np.flatnonzero(inside)
    return int(steps[0]) if steps.size else None


def dithered(near: float, draw: float) -> int:
    """``floor(near)`` or one more, the latter when ``draw`` (uniform in [0, 1)) < the fraction; >= 1."""
    base = math.floor(near)
    return max(1, int(base + (draw < near - base)))


def oracle_horizon(in_zone: bool, near: float, far: float, pred_horizon: int, enters: int | None = None,
                   draw: float = 0.0) -> int:
    """T_a: ``near`` (dithered by ``draw``, >= 1) in the zone, else ``far`` cut at ``enters`` (the first
    planned step in the zone, lookahead) but not below the short horizon; all at most ``pred_horizon``."""
    short = dithered(near, draw)
    if in_zone:
        return int(min(short, pred_horizon))
    t_a = max(round(far), short)
    if enters is not None:
        t_a = min(t_a, max(enters, short))
    return int(min(t_a, pred_horizon))


@dataclass(frozen=True)
class OracleHorizon:
    near: float
    far: float
    radius: float
    lookahead: bool = True
    open_only: bool = True
    seed: int = 0
    plan_gripper: bool = False
    needs_trace = False

    def decide(self, chunk: np.ndarray, obs_history: Mapping[str, np.ndarray],
               trace: SamplingTrace | None = None) -> HorizonDecision:
        d = object_distance(obs_history)
        opened = gripper_open(obs_history) if self.open_only else True
        in_zone = d < self.radius and opened
        if not self.lookahead:
            enters = None
        elif self.plan_gripper:  # the plan's own gripper command says whether it still approaches
            enters = planned_entry(chunk, obs_history, self.radius, open_only=self.open_only)
        else:
            enters = planned_entry(chunk, obs_history, self.radius) if opened else None
        draw = float(chunk_rng(chunk, self.seed).random()) if self.near != math.floor(self.near) else 0.0
        info = {"distance": float(f"{d:.5g}"), "in_zone": in_zone, "enters": enters, "pred_horizon": len(chunk),
                "draw": float(f"{draw:.6g}")}
        return HorizonDecision(oracle_horizon(in_zone, self.near, self.far, len(chunk), enters, draw), info)


@dataclass(frozen=True)
class OracleSpec(RuleSpec):
    """``near``: T_a in the contact zone (the calibrated threshold); ``far``: T_a elsewhere (beyond
    T_H means T_H); ``radius`` (m); ``lookahead``: cut a far chunk where its plan enters the zone;
    ``open_only``: the zone holds only while the gripper is open; ``plan_gripper``: the lookahead reads
    the plan's gripper command (open steps count) instead of the fingers now. The fingers start
    half closed (Panda's reset opening 0.04 m < ``OPEN_OPENING``), so without it the first chunk of
    every episode had no lookahead and carried the hand blind to the object (issue G, lift_rules)."""

    name = "oracle"
    calibration = "threshold"
    near: float = 4.0
    far: float = 1e6
    radius: float = 0.10
    lookahead: bool = True
    open_only: bool = True
    plan_gripper: bool = False

    def __post_init__(self) -> None:
        for name in ("near", "far"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"the {self.name} rule's {name} horizon must be a finite number >= 0, got {value!r}")
        if not np.isfinite(self.radius) or self.radius <= 0:
            raise ValueError(f"the {self.name} rule's radius must be positive (m), got {self.radius}")

    def build(self, seed: int = 0) -> OracleHorizon:
        return OracleHorizon(float(self.near), float(self.far), float(self.radius), bool(self.lookahead),
                             bool(self.open_only), seed, bool(self.plan_gripper))

    @classmethod
    def for_cell(cls, horizon: int, options: Mapping[str, Any]) -> OracleSpec:
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in options.items() if k in fields})

    @property
    def threshold(self) -> float:
        return float(self.near)

    def with_threshold(self, value: float) -> OracleSpec:
        return dataclasses.replace(self, near=float(value))

    def propose_threshold(self, chunk_infos: Sequence[Mapping[str, Any]], target: float) -> float | None:
        logged = [(i["in_zone"], i["pred_horizon"], i.get("enters"), i.get("draw", 0.0)) for i in chunk_infos
                  if "in_zone" in i]
        if not logged:
            return None
        return offline_threshold(
            lambda near: [oracle_horizon(z, near, self.far, h, e, u) for z, h, e, u in logged], target,
            initial=float(self.near) or 4.0, max_iterations=60)


@dataclass(frozen=True)
class NearFarSpec(OracleSpec):
    """The oracle with both horizons given (``rule_options``), calibrated on nothing, by default without
    lookahead or gripper test (the issue's probe); the cell's horizon is only a label."""

    name = "near_far"
    calibration = "none"
    near: float = 2.0
    far: float = 32.0
    lookahead: bool = False
    open_only: bool = False

    @property
    def threshold(self) -> float:
        raise TypeError("the near_far rule has no threshold (the oracle rule calibrates its near horizon)")

    def with_threshold(self, value: float) -> OracleSpec:
        raise TypeError("the near_far rule has no threshold (the oracle rule calibrates its near horizon)")
