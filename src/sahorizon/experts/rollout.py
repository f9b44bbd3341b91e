"""Run a scripted expert for one seeded episode and record it in robomimic's layout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sahorizon.data.actions import absolute_to_delta, declared
from sahorizon.data.hdf5 import Episode
from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.experts.base import Expert
from sahorizon.tasks import LOW_DIM_KEYS


@dataclass
class ExpertResult:
    seed: int
    success: bool
    length: int
    episode: Episode


def run_expert(env: RobosuiteEnv, expert: Expert, seed: int, extra_steps: int = 0) -> ExpertResult:
    """One episode from ``reset(seed)``; the expert's noise is drawn from the same seed.

    Recording stops at the first successful step (plus ``extra_steps``), as robomimic's PH
    demonstrations end once the task is done, or at the env's step limit. Under a delta controller
    (``EnvConfig(actions="delta")``) each absolute expert action is sent, and recorded, as the delta
    input that reaches for it from the pose at that step (``data.actions.absolute_to_delta``).
    """
    scale = declared(env.env_args()).scale if env.config.actions == "delta" else None
    rng = np.random.default_rng([seed, 1])  # distinct stream from the env's placement draw
    obs = env.reset(seed)
    keys = LOW_DIM_KEYS + env.spec.extra_keys + tuple(f"{c}_image" for c in env.config.cameras)
    frames: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    next_frames: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    actions, states, rewards, dones = [], [], [], []
    success, after = False, 0
    for action in expert.actions(env, obs, rng):
        for k in keys:
            frames[k].append(obs[k])
        states.append(env.get_state())
        if scale is not None:
            pos, rot = env.eef_site_pose()
            action = absolute_to_delta(np.asarray(action)[None], pos[None], rot[None], scale, env.base_rotation())[0]
        step = env.step(action)
        for k in keys:
            next_frames[k].append(step.obs[k])
        actions.append(action)
        rewards.append(step.reward)
        obs = step.obs
        success = success or step.success
        after += success
        finished = (success and after > extra_steps) or len(actions) >= env.max_steps
        dones.append(float(finished))
        if finished:
            break
    if not actions:
        raise RuntimeError(f"{type(expert).__name__} produced no actions for seed {seed}")
    episode = Episode(
        obs={k: np.stack(v) for k, v in frames.items()},
        next_obs={k: np.stack(v) for k, v in next_frames.items()},
        actions=np.stack(actions),
        states=np.stack(states),
        rewards=np.asarray(rewards, dtype=np.float64),
        dones=np.asarray(dones, dtype=np.int64),
        attrs={"seed": seed},
    )
    return ExpertResult(seed, success, len(actions), episode)
