"""Disturbances (paper §V-C): env wrappers that edit the simulator state between control steps.

- ``moving``: while the gripper is commanded open and the gripper site is within
  ``trigger_distance`` of the object, the object slides horizontally at ``speed`` m/s along
  the gripper frame's x-axis projected on the table (orthogonal to the top-down approach).
- ``jumping``: once per episode, when the gripper site first comes within ``trigger_distance``
  of the object, the object is displaced by ``magnitude`` m in that direction.

The direction's sign is drawn per episode from ``(seed, episode seed)``, so a disturbance pushes
left or right but the same episode is always disturbed the same way. "Open" means the last
commanded gripper action is open (< 0): once the policy decides to close, the object stops,
which is the behaviour a grasp should be able to react to. The object is moved by editing its
free joint's position (``qpos``) and the state is re-observed, so the next observation shows it.

Every parameter, and what happened (trigger step, number of disturbed steps, total displacement),
is in :meth:`DisturbedEnv.episode_record`, which the rollout stores in each result.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from sahorizon.envs.protocol import Obs, StepResult
from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.tasks import CONTROL_FREQ_HZ, TASKS

KINDS = ("none", "moving", "jumping")


@dataclass(frozen=True)
class DisturbanceConfig:
    """``trigger_distance`` (m, gripper site to object centre), ``speed`` (m/s, moving),
    ``magnitude`` (m, jumping); ``seed`` picks each episode's push direction sign. Defaults: the
    settings at which the fixed-T_a 16 Lift baseline fails visibly but not always on calibration
    seeds (``benchmarks/disturbance_strength.py``; README)."""

    kind: str = "none"
    trigger_distance: float = 0.06
    speed: float = 0.05
    magnitude: float = 0.06
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"disturbance kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        for name in ("trigger_distance", "speed", "magnitude"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"disturbance {name} must be finite and >= 0, got {value}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DisturbanceConfig:
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown disturbance settings {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}")
        return cls(**data)


class DisturbedEnv:
    """A :class:`RobosuiteEnv` whose object is moved by a disturbance; same protocol as the env."""

    def __init__(self, env: RobosuiteEnv, config: DisturbanceConfig):
        if config.kind != "none" and env.spec.object_joint is None:
            defined = ", ".join(name for name, spec in TASKS.items() if spec.object_joint is not None)
            raise ValueError(f"disturbances are defined for {defined}, not {env.spec.name!r}")
        self.env = env
        self.config = config
        self.spec = env.spec
        self._joint = env.spec.object_joint  # the task table's free joint of the moved object
        self._reset_record(0)

    # ----------------------------------------------------------------- protocol
    @property
    def max_steps(self) -> int:
        return self.env.max_steps

    def reset(self, seed: int) -> Obs:
        self._reset_record(seed)
        return self.env.reset(seed)

    def step(self, action: np.ndarray) -> StepResult:
        result = self.env.step(action)
        self._step += 1
        if self.config.kind == "none" or result.done:
            return result
        gripper_open = float(np.asarray(action)[-1]) < 0
        if self._should_move(gripper_open):
            result.obs = self._displace()
        return result

    def get_state(self) -> np.ndarray:
        return self.env.get_state()

    def set_state(self, state: np.ndarray) -> Obs:
        return self.env.set_state(state)

    def close(self) -> None:
        self.env.close()

    # ----------------------------------------------------------------- disturbance
    def object_position(self) -> np.ndarray:
        """``(3,)`` world position of the disturbed object's free joint."""
        sim = self.env.raw.sim
        addr = sim.model.get_joint_qpos_addr(self._joint)[0]
        return np.array(sim.data.qpos[addr: addr + 3])

    def gripper_position(self) -> np.ndarray:
        return self.env.eef_site_pose()[0]

    def push_direction(self) -> np.ndarray:
        """``(3,)`` unit vector: the gripper site's x-axis projected on the table, times the episode's sign."""
        xmat = self.env.eef_site_pose()[1]
        axis = np.array([xmat[0, 0], xmat[1, 0], 0.0])
        norm = np.linalg.norm(axis)
        axis = np.array([1.0, 0.0, 0.0]) if norm < 1e-6 else axis / norm  # gripper pointing along x: any horizontal
        return self._sign * axis

    def _should_move(self, gripper_open: bool) -> bool:
        near = np.linalg.norm(self.gripper_position() - self.object_position()) <= self.config.trigger_distance
        if self.config.kind == "moving":
            return near and gripper_open
        return near and self._trigger_step is None  # jumping: the first time only

    def _displace(self) -> Obs:
        if self._trigger_step is None:
            self._trigger_step = self._step
        dist = self.config.speed / CONTROL_FREQ_HZ if self.config.kind == "moving" else self.config.magnitude
        delta = dist * self.push_direction()
        self._moved_steps += 1
        self._displacement += delta
        return self.env.set_state(displaced_state(self.env, self.env.get_state(), delta))

    def _reset_record(self, seed: int) -> None:
        rng = np.random.default_rng([self.config.seed, int(seed)])
        self._sign = 1.0 if rng.random() < 0.5 else -1.0
        self._step = 0
        self._trigger_step: int | None = None
        self._moved_steps = 0
        self._displacement = np.zeros(3)

    def episode_record(self) -> dict[str, Any]:
        """The disturbance's settings and what it did in the current episode."""
        return {**self.config.to_dict(), "sign": self._sign, "trigger_step": self._trigger_step,
                "moved_steps": self._moved_steps, "displacement": self._displacement.round(5).tolist()}


def displaced_state(env: RobosuiteEnv, state: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """A copy of the flattened ``state`` ``(S,)`` with the task's object moved by ``delta`` ``(3,)`` m."""
    joint = env.spec.object_joint
    if joint is None:
        raise ValueError(f"no disturbable object is defined for {env.spec.name!r}")
    addr = env.raw.sim.model.get_joint_qpos_addr(joint)[0]
    out = np.array(state, dtype=np.float64)
    out[1 + addr: 1 + addr + 3] += delta  # flattened state: (time, qpos, qvel, ...)
    return out


def make_env(task: str, disturbance: DisturbanceConfig | None = None, cameras: tuple[str, ...] = (),
             image_size: int = 84) -> RobosuiteEnv | DisturbedEnv:
    """The task's env (rendering ``cameras``' frames, for a vision policy), wrapped in
    ``disturbance`` unless it is ``none``."""
    from sahorizon.envs.robosuite_env import EnvConfig

    env = RobosuiteEnv(EnvConfig(task, cameras=tuple(cameras), image_size=image_size))
    if disturbance is None or disturbance.kind == "none":
        return env
    return DisturbedEnv(env, disturbance)
