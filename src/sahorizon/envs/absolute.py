"""``sahorizon data to-absolute``: a delta-action demo file rewritten with the absolute poses its
controller reached for (issue M), as Diffusion Policy's ``*_abs.hdf5`` files are made.

For every demo and step the simulator is put in the recorded state, the gripper site's pose is
read there, and the delta input is mapped through the file's own controller scaling and frame to
the absolute pose it set as the OSC goal (:func:`sahorizon.data.actions.delta_to_absolute`). The
copy keeps every demo's name, observations (``obs`` and ``next_obs``, every key), states,
rewards, dones and attributes and every mask of the source (the same split and filter keys).
What changes: ``actions``; ``env_args`` (our absolute controller, the source's controller and
version under ``converted_from``); and, for a file written by robosuite ≤ 1.4, the observations our
policies read (``OBS_KEYS``), re-derived from the states in robosuite 1.5's conventions, since 1.4
differs (Lift's ``gripper_to_cube_pos`` is ``eef − cube`` there, ``cube − eef`` in 1.5): each
key's largest change from the stored values is reported. (Re-derived observations match their
state exactly; those a step returns lag it by one 2 ms physics substep, up to 0.66 mm for a
settling cube in our Lift demos, so a 1.5 file keeps the ones it recorded.) A file of absolute
actions written by robosuite ≤ 1.4 (Diffusion Policy's ``*_abs.hdf5``) goes through for the
observations alone. An interrupted conversion resumes: finished demos are kept.

Verification: each converted demo is executed again, open loop, from its first state with the
absolute actions under our absolute OSC, and the gripper site's path is compared with the
recorded one (its pose at every recorded state after the first): position error in mm and
rotation error in degrees per step, kept per demo in ``data/<demo>.attrs["to_absolute"]``.
Open-loop, so contacts may make a path drift even where each step is right; the summary says
whether the replayed demo still succeeds.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from sahorizon.data.actions import ABSOLUTE, DELTA, declared, delta_to_absolute, recorded_before_15
from sahorizon.data.hdf5 import DemoFile, DemoFileError, DemoWriter, Episode, copy_masks
from sahorizon.data.rotation import matrix_to_axis_angle
from sahorizon.outputs import DEMOS, guard_output
from sahorizon.progress import Progress, emit
from sahorizon.tasks import LOW_DIM_KEYS

OBS_KEYS = LOW_DIM_KEYS  # what our policies read and `collect` writes


@dataclass
class ConversionSummary:
    path: Path
    demos: int  # in the output
    converted: int  # by this call
    seconds: float
    position_mm: list[np.ndarray] = field(default_factory=list)  # per converted demo: (T-1,) errors
    rotation_deg: list[np.ndarray] = field(default_factory=list)
    replay_success: list[bool] = field(default_factory=list)
    obs_change: dict[str, float] = field(default_factory=dict)  # re-derived key -> largest change from the file's

    def stats(self) -> dict[str, float]:
        """Median and max of the replayed path's errors over every step of the demos converted now."""
        pos = np.concatenate(self.position_mm) if self.position_mm else np.zeros(0)
        rot = np.concatenate(self.rotation_deg) if self.rotation_deg else np.zeros(0)
        if not pos.size:
            return {}
        return {"position_mm_median": float(np.median(pos)), "position_mm_max": float(pos.max()),
                "rotation_deg_median": float(np.median(rot)), "rotation_deg_max": float(rot.max()),
                "replay_success": float(np.mean(self.replay_success)), "steps": int(pos.size)}


def _converted_from(path: Path) -> str | None:
    """The source an existing output was converted from (None: not a conversion), read without the
    reader's checks, which a conversion stopped half-way would fail."""
    try:
        with h5py.File(path, "r") as f:
            raw = f["data"].attrs.get("env_args") if "data" in f else None
        args = json.loads(raw) if raw is not None else {}
    except (OSError, ValueError):
        return None
    return (args.get("converted_from") or {}).get("path")


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` x2 -> ``(T,)`` angles of ``a · bᵀ`` in degrees."""
    return np.degrees(np.linalg.norm(matrix_to_axis_angle(a @ np.swapaxes(b, -1, -2)), axis=-1))


def _site_path(env, states: np.ndarray, demo: str, path: Path) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The gripper site's pose ``(T, 3)``, ``(T, 3, 3)`` and our observations ``{key: (T, d)}`` at
    each recorded state."""
    pos, rot, obs = [], [], []
    for state in states:
        try:
            obs.append(env.set_state(state))
        except ValueError as err:  # another MuJoCo model (state width)
            raise DemoFileError(f"{path}: data/{demo}/states: {err}; the file's simulator model differs from "
                                f"robosuite {_robosuite_version()}'s") from None
        p, r = env.eef_site_pose()
        pos.append(p)
        rot.append(r)
    return np.stack(pos), np.stack(rot), {k: np.stack([o[k] for o in obs]) for k in OBS_KEYS}


def _robosuite_version() -> str:
    import robosuite

    return robosuite.__version__


def _replay(env, episode: Episode, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Execute ``actions`` open loop from the first state; the site poses after each step and success."""
    env.set_state(episode.states[0])
    pos, rot, success = [], [], False
    for action in actions[:-1]:
        success = env.step(action).success or success
        p, r = env.eef_site_pose()
        pos.append(p)
        rot.append(r)
    success = env.step(actions[-1]).success or success
    return np.stack(pos) if pos else np.zeros((0, 3)), np.stack(rot) if rot else np.zeros((0, 3, 3)), success


def _last_next_obs(env, state: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
    """Our observation after the last recorded step (the state after it is not recorded)."""
    env.set_state(state)
    return env.step(action).obs


def _rederived(episode_obs, next_obs, ours, after_last) -> tuple[dict, dict | None, dict[str, float]]:
    """The demo's observations with our keys re-derived from the states (every other key as stored),
    ``next_obs`` likewise, and each re-derived key's largest difference from the stored values."""
    obs = {**episode_obs, **ours}
    nxt = {k: np.concatenate([v[1:], after_last[k][None]]) for k, v in ours.items()}
    changed = {k: float(np.abs(np.asarray(episode_obs[k], dtype=np.float64) - ours[k]).max())
               for k in ours if k in episode_obs and np.shape(episode_obs[k]) == ours[k].shape}
    return obs, (None if next_obs is None else {**next_obs, **nxt}), changed


def to_absolute(source: str | Path, out: str | Path, progress: Progress | None = None) -> ConversionSummary:
    """Write ``out``: ``source``'s demos with absolute actions (module docstring)."""
    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv

    source, out = Path(source), Path(out)
    guard_output(out, DEMOS, inputs=(source,))
    if out.exists():  # only a conversion of this source resumes (DemoWriter would rewrite another file's masks)
        made_from = _converted_from(out)
        if made_from is None or Path(made_from).resolve() != source.resolve():
            raise ValueError(f"{out}: holds demos that are not a conversion of {source} (choose another OUT)")
    start = time.perf_counter()
    with DemoFile(source, obs_keys=()) as probe:
        said = declared(probe.env_args)
        shapes = probe.obs_shapes()
        task = probe.task
        if task is None:
            raise DemoFileError(f"{source}: env_name {probe.env_name!r} is not one of our tasks")
        source_args = probe.env_args
    old = recorded_before_15(source_args)
    if said.kind == ABSOLUTE and old is None:
        raise DemoFileError(f"{source}: already holds absolute actions ({said.source}) and robosuite "
                            f"{source_args.get('env_version')}'s observations; nothing to convert")
    if said.kind not in (ABSOLUTE, DELTA) or (said.kind == DELTA and said.scale is None):
        raise DemoFileError(f"{source}: data.attrs['env_args'] does not declare an OSC_POSE controller "
                            f"({said.source}); the convention of its actions is unknown")
    env = RobosuiteEnv(EnvConfig(task))
    env_args = env.env_args()
    env_args["converted_from"] = {"path": str(source), "env_version": source_args.get("env_version"),
                                  "controller_configs": source_args.get("env_kwargs", {}).get("controller_configs")}
    summary = ConversionSummary(out, 0, 0, 0.0)
    try:
        with DemoFile(source, obs_keys=list(shapes)) as src, DemoWriter(out, env_args) as writer:
            done = set(writer.demo_names)
            todo = [n for n in src.demo_names if n not in done]
            total, steps = sum(src.lengths[n] for n in todo), 0
            emit(progress, "to-absolute", 0, total, unit="step")
            with h5py.File(source, "r") as raw:
                for name in todo:
                    episode = src.load(name)
                    group = raw["data"][name]  # next_obs as stored: its keys need not be obs's
                    next_obs = {k: v[()] for k, v in group["next_obs"].items()} if "next_obs" in group else None
                    pos, rot, ours = _site_path(env, episode.states, name, source)
                    actions = episode.actions if said.kind == ABSOLUTE else \
                        delta_to_absolute(episode.actions, pos, rot, said.scale, env.base_rotation())
                    obs, changed = episode.obs, {}
                    if old is not None:  # robosuite <= 1.4's observations: ours from the states
                        obs, next_obs, changed = _rederived(episode.obs, next_obs, ours,
                                                            _last_next_obs(env, episode.states[-1], actions[-1]))
                    got_pos, got_rot, success = _replay(env, episode, actions)
                    err_mm = 1000 * np.linalg.norm(got_pos - pos[1:], axis=1)
                    err_deg = _rotation_deg(got_rot, rot[1:])
                    attrs = {**episode.attrs, "to_absolute": json.dumps(
                        {"position_mm_median": float(np.median(err_mm)) if err_mm.size else 0.0,
                         "position_mm_max": float(err_mm.max()) if err_mm.size else 0.0,
                         "rotation_deg_max": float(err_deg.max()) if err_deg.size else 0.0,
                         "replay_success": bool(success), "obs_max_change": changed})}
                    for key, value in changed.items():
                        summary.obs_change[key] = max(summary.obs_change.get(key, 0.0), value)
                    writer.append(Episode(obs, actions, episode.states, episode.rewards, episode.dones,
                                          next_obs=next_obs, attrs=attrs), name=name)
                    summary.converted += 1
                    summary.position_mm.append(err_mm)
                    summary.rotation_deg.append(err_deg)
                    summary.replay_success.append(success)
                    steps += episode.length
                    emit(progress, "to-absolute", steps, total, name, unit="step")
            summary.demos = len(writer.demo_names)
    finally:
        env.close()
    copy_masks(source, out)
    summary.seconds = time.perf_counter() - start
    return summary
