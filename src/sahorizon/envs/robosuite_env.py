"""robosuite 1.5 + MuJoCo adapter: Panda, absolute OSC pose actions, robomimic observation keys.

Actions are 7-D and absolute in the world frame: ``[x, y, z, ax, ay, az, gripper]`` with the
rotation as an axis-angle vector of the gripper *site* orientation (the frame robosuite's
absolute OSC tracks) and gripper -1 open / +1 closed. Absolute actions are not clipped to
``action_spec``. ``EnvConfig(actions="delta")`` builds robosuite's default delta OSC instead
(robomimic's published datasets' convention, :mod:`sahorizon.data.actions`), for recording demos
in that convention; policies always run absolute.
"""

from __future__ import annotations

import copy
import json
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from sahorizon.envs.protocol import Obs, StepResult
from sahorizon.tasks import CONTROL_FREQ_HZ, TaskSpec, get_task


class _DropBelowError(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def _quiet_robosuite() -> None:
    """Silence robosuite's per-env controller warnings and import-time notices, in one place.

    robosuite logs through the ``robosuite_logs`` logger, which it configures at import; a filter
    on the logger object survives that configuration. Errors still come through.
    """
    logger = logging.getLogger("robosuite_logs")
    if not any(isinstance(f, _DropBelowError) for f in logger.filters):
        logger.addFilter(_DropBelowError())


_quiet_robosuite()
import robosuite  # noqa: E402  (after the logging filter on purpose)
from robosuite.controllers import load_composite_controller_config  # noqa: E402


@dataclass(frozen=True)
class EnvConfig:
    """How an environment is built. ``cameras`` empty means low-dim only (no renderer at all)."""

    task: str
    cameras: tuple[str, ...] = ()
    image_size: int = 84
    horizon: int | None = None  # None: the task's own limit
    # Seeds what robosuite draws once, when it builds the model (Lift's cube size), so that every
    # process builds the same world; per-episode randomness comes from ``reset(seed)``.
    model_seed: int = 0
    actions: str = "absolute"  # or "delta": robosuite's default delta OSC (module docstring)

    def __post_init__(self) -> None:
        get_task(self.task)  # validates the name
        if self.actions not in ("absolute", "delta"):
            raise ValueError(f"actions must be 'absolute' or 'delta', got {self.actions!r}")
        if self.image_size <= 0:
            raise ValueError(f"image_size must be positive, got {self.image_size}")
        if self.horizon is not None and self.horizon <= 0:
            raise ValueError(f"horizon must be positive, got {self.horizon}")

    @property
    def spec(self) -> TaskSpec:
        return get_task(self.task)

    @property
    def max_steps(self) -> int:
        return self.horizon if self.horizon is not None else self.spec.horizon


def osc_controller_config(delta: bool = False) -> dict[str, Any]:
    """robosuite's BASIC composite config for the Panda: the arm on absolute world-frame poses (ours),
    or with ``delta`` left as robosuite's default, delta poses in the base frame."""
    cfg = load_composite_controller_config(controller="BASIC", robot="Panda")
    cfg = copy.deepcopy(cfg)
    # Drop parts the Panda lacks so robosuite does not warn about them on every env.
    cfg["body_parts"] = {"right": cfg["body_parts"]["right"]}
    if not delta:
        cfg["body_parts"]["right"]["input_type"] = "absolute"
        cfg["body_parts"]["right"]["input_ref_frame"] = "world"
    return cfg


class RobosuiteEnv:
    """One robosuite task behind a small protocol: ``reset(seed)``, ``step``, state get/set.

    ``reset(seed)`` is deterministic: robosuite draws object placements and the robot's initial
    joint noise from one generator (``env.rng``), which we re-seed in place.
    """

    def __init__(self, config: EnvConfig):
        self.config = config
        self.spec = config.spec
        self._env_kwargs = self._make_env_kwargs()
        self._env = robosuite.make(self.spec.env_name, **self._env_kwargs)
        # robosuite renders each camera in every refresh of its observables: in its step (at the
        # first physics substep, a stale state) and twice more in ``_observe``'s forced refresh,
        # three renders per camera per step. Its camera observables are switched off and
        # ``_observe`` renders each camera once, at the state it returns (the same pixels, measured).
        for cam in self.config.cameras:
            self._env.modify_observable(f"{cam}_image", "enabled", False)
        # robosuite also refreshes every observable after each of a step's 25 physics substeps (for
        # sensor delays, noise and sampling rates, none of which we use), then ``_observe`` refreshes
        # them all at the state it returns. The substeps' refreshes are skipped: the same observations
        # (tested), ~3 % of an env step's CPU time (Can: 10.2 against 10.5 ms).
        self._env._update_observables = _forced_only(self._env._update_observables)
        self._steps = 0

    def _make_env_kwargs(self) -> dict[str, Any]:
        cams = list(self.config.cameras)
        kwargs: dict[str, Any] = dict(
            robots=["Panda"],
            controller_configs=osc_controller_config(delta=self.config.actions == "delta"),
            has_renderer=False,
            has_offscreen_renderer=bool(cams),
            use_camera_obs=bool(cams),
            use_object_obs=True,
            reward_shaping=False,
            control_freq=CONTROL_FREQ_HZ,
            horizon=self.config.max_steps,
            ignore_done=True,  # we stop episodes ourselves, on success or at max_steps
            hard_reset=False,
            seed=self.config.model_seed,
        )
        if cams:
            kwargs.update(camera_names=cams, camera_heights=self.config.image_size,
                          camera_widths=self.config.image_size)
        kwargs.update(dict(self.spec.env_kwargs))
        return kwargs

    # ----------------------------------------------------------------- protocol
    @property
    def action_dim(self) -> int:
        return 7

    @property
    def max_steps(self) -> int:
        return self.config.max_steps

    def reset(self, seed: int) -> Obs:
        """Reset to the initial state drawn from ``seed``; same seed, same observation."""
        fresh = np.random.default_rng(seed)
        self._env.rng.bit_generator.state = fresh.bit_generator.state
        with interrupts_pass_through():
            self._env.reset()
        self._steps = 0
        return self._observe()

    def step(self, action: np.ndarray) -> StepResult:
        """Apply one absolute 7-D action ``(7,)``; returns robomimic-keyed observations."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action has non-finite values: {action}")
        with interrupts_pass_through():
            _, reward, _, info = self._env.step(action)
        self._steps += 1
        success = self.is_success()
        done = success or self._steps >= self.max_steps
        return StepResult(self._observe(), float(reward), done, success, info)

    def is_success(self) -> bool:
        return bool(self._env._check_success())

    def get_state(self) -> np.ndarray:
        """Flattened MuJoCo state ``(S,)``: robomimic's ``states`` (time, qpos, qvel, ...)."""
        return np.array(self._env.sim.get_state().flatten())

    def set_state(self, state: np.ndarray) -> Obs:
        """Restore a flattened state and return the observation there (relative obs refreshed)."""
        state = np.asarray(state, dtype=np.float64)
        expected = self.get_state().shape
        if state.shape != expected:
            raise ValueError(f"state must have shape {expected} for {self.spec.name}, got {state.shape}")
        self._env.sim.set_state_from_flattened(state)
        self._env.sim.forward()
        return self._observe()

    def eef_site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The gripper site's world pose now: position ``(3,)`` and rotation matrix ``(3, 3)`` (what
        the OSC tracks and ``robot0_eef_pos`` reports)."""
        data, site = self._env.sim.data, self._env.robots[0].eef_site_id["right"]
        return np.array(data.site_xpos[site]), np.array(data.site_xmat[site]).reshape(3, 3)

    def site_pos(self, name: str) -> np.ndarray:
        """``(3,)``: the world position of the MuJoCo site ``name`` now."""
        sim = self._env.sim
        return np.array(sim.data.site_xpos[sim.model.site_name2id(name)])

    def base_rotation(self) -> np.ndarray:
        """``(3, 3)``: the orientation of the robot base, the frame of robosuite 1.5's delta inputs."""
        return np.array(self._env.robots[0].part_controllers["right"].origin_ori)

    # ----------------------------------------------------------------- helpers
    def _observe(self) -> Obs:
        # Relative observables (``*_to_robot0_eef_*``) read the sensor cache that the same pass
        # is filling, so robosuite's own step/reset observation leaves them one pass stale (by up
        # to ~4e-4 m, measured). Refresh the cache first, then read: obs then match the state.
        self._env._update_observables(force=True)
        raw = self._env._get_observations(force_update=True)
        obs: Obs = {
            "object": np.concatenate([np.atleast_1d(np.asarray(raw[k], dtype=np.float64))
                                      for k in self.spec.object_observables]),
            "robot0_eef_pos": np.asarray(raw["robot0_eef_pos"], dtype=np.float64),
            "robot0_eef_quat": np.asarray(raw["robot0_eef_quat"], dtype=np.float64),
            "robot0_gripper_qpos": np.asarray(raw["robot0_gripper_qpos"], dtype=np.float64),
            # Not robomimic keys, but what absolute actions are expressed in.
            "robot0_eef_quat_site": np.asarray(raw["robot0_eef_quat_site"], dtype=np.float64),
        }
        for key, site in self.spec.site_keys:
            obs[key] = self.site_pos(site)
        size = self.config.image_size
        for cam in self.config.cameras:
            frame = self._env.sim.render(camera_name=cam, width=size, height=size)  # (H, W, 3) uint8
            # MuJoCo renders bottom-up; flip so row 0 is the top of the picture.
            obs[f"{cam}_image"] = np.ascontiguousarray(frame[::-1])
        return obs

    @property
    def raw(self):
        """The underlying robosuite env (experts read true object poses from it)."""
        return self._env

    def env_args(self) -> dict[str, Any]:
        """robomimic's ``env_args`` attribute: what it needs to rebuild this env."""
        kwargs = {k: v for k, v in self._env_kwargs.items() if k != "robots"}
        kwargs["robots"] = list(self._env_kwargs["robots"])
        return {"env_name": self.spec.env_name, "env_version": robosuite.__version__, "type": 1,
                "env_kwargs": json.loads(json.dumps(kwargs))}

    def close(self) -> None:
        self._env.close()


@contextmanager
def interrupts_pass_through() -> Iterator[None]:
    """A Ctrl-C or SIGTERM that lands while robosuite's numba-compiled controller runs Python code of
    its own comes out as ``SystemError(... returned a result with an exception set)`` caused by the
    ``KeyboardInterrupt``; it is raised again as the interrupt it is, so a benchmark or a training
    run stops as an interrupt does (rows kept, state saved, exit 130) rather than with a traceback."""
    try:
        yield
    except SystemError as error:
        cause: BaseException | None = error
        while cause is not None and not isinstance(cause, KeyboardInterrupt):
            cause = cause.__cause__ or cause.__context__
        if cause is None:
            raise
        raise KeyboardInterrupt from error


def _forced_only(update: Callable[..., None]) -> Callable[..., None]:
    """robosuite's ``_update_observables(force=False)`` that does nothing unless forced."""
    def forced(force: bool = False) -> None:
        if force:
            update(force=True)
    return forced


def task_env_args(config: EnvConfig) -> dict[str, Any]:
    """robomimic's ``env_args`` of the env ``config`` builds (built, read and closed): what a writer
    of demonstrations records when it needs no env of its own."""
    env = RobosuiteEnv(config)
    try:
        return env.env_args()
    finally:
        env.close()
