"""Image observations for existing demonstrations: replay each demo's simulator states with cameras
on and write a copy with ``obs/<camera>_image`` frames (issue J), as robomimic's
``dataset_states_to_obs`` does, so that one set of demos serves both the low-dim and the image path.

The copy keeps every demo's name, low-dim observations, actions, states, rewards, dones and
attributes, and the source's masks (the same train/valid split), and adds per camera
``obs/<camera>_image`` ``(T, H, W, 3)`` uint8, row 0 the top of the picture (the env adapter's
convention), chunked and gzip-compressed by :class:`~sahorizon.data.hdf5.DemoWriter`. Its
``env_args`` records the cameras, so the file says how its frames were made. An interrupted
rendering resumes: finished demos are kept, a half-written one is dropped and rendered again.

:func:`check_frames` is the reader's check that the frames belong to the states: it renders a few
seeded (demo, step) pairs again and compares them with the stored frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sahorizon.data.hdf5 import IMAGE_SUFFIX, DemoFile, DemoFileError, DemoWriter, Episode, copy_masks
from sahorizon.progress import Progress, emit


def image_keys(keys: Sequence[str]) -> list[str]:
    """The image observation keys among ``keys`` (robomimic's ``<camera>_image``)."""
    return [k for k in keys if k.endswith(IMAGE_SUFFIX)]


@dataclass(frozen=True)
class RenderSummary:
    path: Path
    demos: int  # demos in the output
    rendered: int  # of them rendered by this call (the rest were there already)
    frames: int  # frames rendered by this call, all cameras together
    seconds: float


def _camera_env_args(env_args: dict[str, Any], cameras: Sequence[str], size: int) -> dict[str, Any]:
    kwargs = dict(env_args.get("env_kwargs", {}))
    kwargs.update(has_offscreen_renderer=True, use_camera_obs=True, camera_names=list(cameras),
                  camera_heights=size, camera_widths=size)
    return {**env_args, "env_kwargs": kwargs}


def _open_source(source: Path) -> tuple[DemoFile, list[str]]:
    with DemoFile(source, obs_keys=()) as probe:
        shapes = probe.obs_shapes()
    present = image_keys(shapes)
    if present:
        raise DemoFileError(f"{source}: already holds image observations ({', '.join(present)}); "
                            f"render from its low-dim source")
    keys = list(shapes)
    f = DemoFile(source, obs_keys=keys)
    if f.task is None:
        f.close()
        raise DemoFileError(f"{source}: env_name {f.env_name!r} is not one of our tasks")
    return f, keys


def render_demos(source: str | Path, out: str | Path, cameras: Sequence[str] = ("agentview", "robot0_eye_in_hand"),
                 image_size: int = 84, progress: Progress | None = None) -> RenderSummary:
    """Write ``out``: ``source``'s demos with each camera's frames rendered from their states
    (module docstring)."""
    import time

    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv

    source, out = Path(source), Path(out)
    if source.resolve() == out.resolve():
        raise ValueError(f"{out}: the output must be another file than the source")
    cameras = tuple(cameras)
    if not cameras or len(set(cameras)) != len(cameras):
        raise ValueError(f"cameras must be distinct and at least one, got {list(cameras)}")
    start = time.perf_counter()
    src, keys = _open_source(source)
    with src:
        env_args = _camera_env_args(src.env_args, cameras, image_size)
        try:
            env = RobosuiteEnv(EnvConfig(src.task, cameras=cameras, image_size=image_size))  # type: ignore[arg-type]
        except ValueError as err:  # robosuite names an unknown camera
            raise ValueError(f"cannot render cameras {list(cameras)} for {src.task}: {err}") from None
        rendered = frames = 0
        try:
            with DemoWriter(out, env_args) as writer:
                stored = writer.env_args.get("env_kwargs", {})
                if writer.demo_names and (stored.get("camera_names") != list(cameras)
                                          or stored.get("camera_heights") != image_size):
                    raise ValueError(f"{out}: holds frames of cameras {stored.get('camera_names')} at "
                                     f"{stored.get('camera_heights')} px; asked for {list(cameras)} at "
                                     f"{image_size} px (choose another --out)")
                done = set(writer.demo_names)
                todo = [n for n in src.demo_names if n not in done]
                total = sum(src.lengths[n] for n in todo)
                for name in todo:
                    episode = src.load(name)
                    images: dict[str, list[np.ndarray]] = {f"{c}{IMAGE_SUFFIX}": [] for c in cameras}
                    for state in episode.states:
                        obs = env.set_state(state)
                        for key in images:
                            images[key].append(obs[key])
                        frames += len(cameras)
                        emit(progress, "frames", frames // len(cameras), total, name, unit="step")
                    obs = {k: episode.obs[k] for k in keys}
                    obs.update({k: np.stack(v).astype(np.uint8) for k, v in images.items()})
                    writer.append(Episode(obs, episode.actions, episode.states, episode.rewards, episode.dones,
                                          attrs=episode.attrs), name=name)
                    rendered += 1
                demos = len(writer.demo_names)
        finally:
            env.close()
    copy_masks(source, out)
    return RenderSummary(out, demos, rendered, frames, time.perf_counter() - start)


def check_frames(path: str | Path, samples: int = 8, seed: int = 0, tolerance: int = 0) -> list[str]:
    """Render ``samples`` seeded (demo, step) states of the image file ``path`` again and compare
    them with the stored frames; one line per frame whose largest pixel difference exceeds
    ``tolerance`` (empty: all match)."""
    from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv

    path = Path(path)
    with DemoFile(path, obs_keys=()) as probe:
        keys = image_keys(probe.obs_shapes())
        kwargs = probe.env_args.get("env_kwargs", {})
        task = probe.task
    if not keys:
        raise DemoFileError(f"{path}: holds no image observations (a low-dim file); "
                            f"`sahorizon render-images` makes an image copy")
    cameras = tuple(kwargs.get("camera_names") or [k[: -len(IMAGE_SUFFIX)] for k in keys])
    size = int(kwargs.get("camera_heights", 84))
    env = RobosuiteEnv(EnvConfig(task, cameras=cameras, image_size=size))  # type: ignore[arg-type]
    bad = []
    try:
        with DemoFile(path, obs_keys=keys) as f:
            rng = np.random.default_rng(seed)
            names = f.demo_names
            data = f._h5["data"]  # noqa: SLF001
            for _ in range(samples):
                name = names[int(rng.integers(len(names)))]
                step = int(rng.integers(f.lengths[name]))
                obs = env.set_state(data[name]["states"][step])
                for key in keys:
                    stored = data[name]["obs"][key][step]
                    diff = int(np.abs(stored.astype(np.int16) - obs[key].astype(np.int16)).max())
                    if diff > tolerance:
                        bad.append(f"{path}: data/{name}/obs/{key}[{step}] differs from its state's rendering "
                                   f"by up to {diff} (tolerance {tolerance})")
    finally:
        env.close()
    return bad
