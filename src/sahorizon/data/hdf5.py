"""robomimic's HDF5 demonstration layout: a validating reader and a crash-tolerant writer.

Layout (robomimic v0.x, what its published PH/MH datasets contain)::

    data/                       attrs: total (int, sum of num_samples),
    │                                  env_args (JSON: {"env_name", "env_version", "type", "env_kwargs"})
    ├── demo_0/                 attrs: num_samples (int), optional model_file (MJCF XML), seed (ours)
    │   ├── obs/<key>           (T, ...)  o_0 .. o_{T-1}
    │   ├── next_obs/<key>      (T, ...)  o_1 .. o_T (optional for us)
    │   ├── actions             (T, 7)    a_t applied after observing o_t
    │   ├── states              (T, S)    flattened MuJoCo state at o_t
    │   ├── rewards             (T,)
    │   └── dones               (T,)
    └── demo_1/ ...
    mask/train, mask/valid      1-D fixed-length byte strings (b"demo_0", ...); other masks
                                (e.g. 20_percent) may exist and are accepted.

Why validate on open: a file with one short obs array otherwise fails deep inside a training
loop with an index error; here it fails at once naming the file, the demo and the key.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sahorizon.tasks import ENV_NAME_TO_TASK, LOW_DIM_KEYS, TASKS, get_task

ACTION_DIM = 7  # OSC pose: pos(3), axis-angle(3), gripper(1)
IMAGE_SUFFIX = "_image"  # robomimic's key of a camera's frames: obs/<camera>_image
_DEMO_RE = re.compile(r"^demo_(\d+)$")


class DemoFileError(ValueError):
    """A demonstration file does not follow the layout; the message names file, demo and key."""


# ---------------------------------------------------------------------------- episode


@dataclass
class Episode:
    """One demonstration, ``T`` steps; arrays are indexed by control step (see timeline.py)."""

    obs: dict[str, np.ndarray]  # key -> (T, ...)
    actions: np.ndarray  # (T, 7)
    states: np.ndarray  # (T, S)
    rewards: np.ndarray  # (T,)
    dones: np.ndarray  # (T,)
    next_obs: dict[str, np.ndarray] | None = None  # key -> (T, ...)
    attrs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.actions = np.asarray(self.actions)
        self.states = np.asarray(self.states)
        self.rewards = np.asarray(self.rewards)
        self.dones = np.asarray(self.dones)
        self.obs = {k: np.asarray(v) for k, v in self.obs.items()}
        if self.next_obs is not None:
            self.next_obs = {k: np.asarray(v) for k, v in self.next_obs.items()}
        if self.actions.ndim != 2 or self.actions.shape[1] != ACTION_DIM:
            raise ValueError(f"Episode: actions must have shape (T, {ACTION_DIM}), got {self.actions.shape}")
        t = self.actions.shape[0]
        if t == 0:
            raise ValueError("Episode: actions has 0 rows; an episode needs at least one step")
        expected_ndim = {"states": 2, "rewards": 1, "dones": 1}
        for name, ndim in expected_ndim.items():
            arr = getattr(self, name)
            if arr.ndim != ndim or arr.shape[0] != t:
                want = f"({t}, S)" if ndim == 2 else f"({t},)"
                raise ValueError(
                    f"Episode: {name} has shape {arr.shape}, expected {want} to match actions {self.actions.shape}"
                )
        for group_name, group in (("obs", self.obs), ("next_obs", self.next_obs or {})):
            for key, arr in group.items():
                if arr.ndim == 0 or arr.shape[0] != t:
                    raise ValueError(
                        f"Episode: {group_name}/{key} has shape {arr.shape}, "
                        f"expected {t} rows to match actions {self.actions.shape}"
                    )

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])


# ---------------------------------------------------------------------------- writer


class DemoWriter:
    """Appends episodes to a robomimic-layout file, so that an interrupted collection resumes.

    Each ``append`` writes all datasets, then the ``num_samples`` attribute *last*, then
    flushes: a demo group without ``num_samples`` was cut off mid-write and is deleted the
    next time the file is opened (listed in ``removed_incomplete``). Masks are rewritten on
    ``close`` so that they always cover every finished demo; with ``keep_split`` a file whose split
    was drawn with another ``valid_fraction`` is refused on open instead (``split_settings``).
    """

    def __init__(
        self,
        path: str | Path,
        env_args: Mapping[str, Any],
        compression: str | None = "gzip",
        valid_fraction: float = 0.1,
        mask_seed: int = 0,
        keep_split: bool = False,
    ) -> None:
        if "env_name" not in env_args:
            raise ValueError(f"env_args must contain 'env_name'; got keys {sorted(env_args)}")
        self._path = Path(path)
        self._compression = compression
        self._compression_opts = 1 if compression == "gzip" else None  # level 1: fast, most of the gain
        self._mask_args = (valid_fraction, mask_seed)
        self._path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file: h5py.File | None = h5py.File(self._path, "a")
        except OSError as err:
            raise OSError(f"{self._path}: cannot open as HDF5 for appending ({err})") from err
        try:
            self._data = self._file.require_group("data")
            if "env_args" in self._data.attrs:
                existing = _parse_env_args(self._data.attrs["env_args"], self._path)
                if existing["env_name"] != env_args["env_name"]:
                    raise ValueError(
                        f"{self._path}: file holds env_name {existing['env_name']!r}, "
                        f"cannot append demos for {env_args['env_name']!r}"
                    )
            else:
                self._data.attrs["env_args"] = json.dumps(dict(env_args))
            drawn = self._file["mask"].attrs.get("valid_fraction") if "mask" in self._file else None
            if keep_split and drawn is not None and float(drawn) != valid_fraction:
                raise ValueError(f"{self._path}: its train/valid split was drawn with --valid-fraction {float(drawn):g}; "
                                 f"pass that to add demos (another fraction would silently change which demos "
                                 f"training holds out)")
            self._removed = [n for n in _sorted_demo_names(self._data) if "num_samples" not in self._data[n].attrs]
            for name in self._removed:
                del self._data[name]
            self._data.attrs["total"] = int(sum(int(self._data[n].attrs["num_samples"]) for n in self.demo_names))
            self._file.flush()
        except BaseException:
            self._file.close()
            self._file = None
            raise

    @property
    def path(self) -> Path:
        return self._path

    @property
    def removed_incomplete(self) -> list[str]:
        """Demo groups deleted on open because an earlier run was interrupted while writing them."""
        return list(self._removed)

    @property
    def demo_names(self) -> list[str]:
        return _sorted_demo_names(self._open_data())

    @property
    def num_demos(self) -> int:
        return len(self.demo_names)

    def demo_seeds(self) -> list[int]:
        """The ``seed`` attribute of every finished demo that has one (how collection resumes)."""
        data = self._open_data()
        return [int(data[n].attrs["seed"]) for n in self.demo_names if "seed" in data[n].attrs]

    @property
    def env_args(self) -> dict[str, Any]:
        """The file's ``env_args`` (those given, or those it already held)."""
        return _parse_env_args(self._open_data().attrs["env_args"], self._path)

    def append(self, episode: Episode, name: str | None = None) -> str:
        """Write ``episode`` as ``name`` (default ``demo_<max index + 1>``) and flush; returns the
        demo name."""
        data = self._open_data()
        names = self.demo_names
        if name is None:
            name = f"demo_{(_demo_index(names[-1]) + 1) if names else 0}"
        elif not _DEMO_RE.match(name) or name in data:
            raise ValueError(f"{self._path}: cannot add demo {name!r} (a name demo_<n> not in the file)")
        group = data.create_group(name)
        try:
            for key, arr in episode.obs.items():
                self._write(group, f"obs/{key}", arr)
            for key, arr in (episode.next_obs or {}).items():
                self._write(group, f"next_obs/{key}", arr)
            self._write(group, "actions", np.asarray(episode.actions, dtype=np.float64))
            self._write(group, "states", np.asarray(episode.states, dtype=np.float64))
            self._write(group, "rewards", np.asarray(episode.rewards, dtype=np.float64))
            self._write(group, "dones", np.asarray(episode.dones, dtype=np.int64))
            for key, value in episode.attrs.items():
                if key == "num_samples":
                    continue  # ours to write, last
                group.attrs[key] = value
            group.attrs["num_samples"] = episode.length  # last: marks the group complete
        except BaseException:
            del data[name]
            raise
        data.attrs["total"] = int(data.attrs.get("total", 0)) + episode.length
        self._file.flush()  # type: ignore[union-attr]
        return name

    def write_masks(self, valid_fraction: float | None = None, seed: int | None = None) -> None:
        """(Re)write ``mask/train`` and ``mask/valid``, split by episode, deterministically.

        ``round(valid_fraction · N)`` demos, at least one when ``N >= 2`` and never all, go to
        ``valid``, drawn by a seeded permutation. Other masks (e.g. ``20_percent``) are kept.
        """
        valid_fraction = self._mask_args[0] if valid_fraction is None else valid_fraction
        seed = self._mask_args[1] if seed is None else seed
        if not 0.0 <= valid_fraction < 1.0:
            raise ValueError(f"valid_fraction must be in [0, 1), got {valid_fraction}")
        self._mask_args = (valid_fraction, seed)
        names = self.demo_names
        n = len(names)
        n_valid = int(round(valid_fraction * n))
        if n >= 2 and valid_fraction > 0:
            n_valid = min(max(n_valid, 1), n - 1)
        else:
            n_valid = 0
        order = np.random.default_rng(seed).permutation(n)
        valid_set = {names[i] for i in order[:n_valid]}
        valid = [nm for nm in names if nm in valid_set]
        train = [nm for nm in names if nm not in valid_set]
        mask = self._file.require_group("mask")  # type: ignore[union-attr]
        for split, members in (("train", train), ("valid", valid)):
            if split in mask:
                del mask[split]
            mask.create_dataset(split, data=np.array(members, dtype="S") if members else np.zeros((0,), dtype="S1"))
        mask.attrs["valid_fraction"], mask.attrs["seed"] = float(valid_fraction), int(seed)  # see split_settings
        self._file.flush()  # type: ignore[union-attr]

    def close(self) -> None:
        if self._file is None:
            return
        try:
            self.write_masks()
        finally:
            self._file.close()
            self._file = None

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _open_data(self) -> h5py.Group:
        if self._file is None:
            raise ValueError(f"{self._path}: DemoWriter is closed")
        return self._data

    def _write(self, group: h5py.Group, name: str, arr: np.ndarray) -> None:
        arr = np.asarray(arr)
        # Compressing scalars per step costs more than it saves; chunked gzip only pays off for arrays.
        if self._compression and arr.size > 64:
            group.create_dataset(name, data=arr, compression=self._compression, compression_opts=self._compression_opts)
        else:
            group.create_dataset(name, data=arr)


# ---------------------------------------------------------------------------- reader


class DemoFile:
    """Read-only view of a robomimic-layout file, validated on open.

    ``obs_keys`` are the observation keys that must be present (with ``T`` rows) in every demo
    and that ``load`` returns. When the task is known (given, or inferred from ``env_name``)
    the ``object`` key must have that task's width.
    """

    def __init__(
        self,
        path: str | Path,
        task: str | None = None,
        obs_keys: Sequence[str] = LOW_DIM_KEYS,
        *,
        collect: list[str] | None = None,
    ) -> None:
        self._path = Path(path)
        self._obs_keys = tuple(obs_keys)
        self._collect = collect  # per-demo and mask problems go here instead of being raised (``problems``)
        expected_env = get_task(task).env_name if task is not None else None
        if not self._path.is_file():
            raise DemoFileError(f"{self._path}: no such file")
        try:
            self._file: h5py.File | None = h5py.File(self._path, "r")
        except OSError as err:
            raise DemoFileError(f"{self._path}: not a readable HDF5 file ({err})") from None
        try:
            self._validate(expected_env)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ validation

    def _fail(self, where: str, what: str) -> DemoFileError:
        return DemoFileError(f"{self._path}: {where}: {what}")

    def _validate(self, expected_env: str | None) -> None:
        f = self._h5
        if "data" not in f or not isinstance(f["data"], h5py.Group):
            raise DemoFileError(f"{self._path}: no 'data' group (top level has: {', '.join(f.keys()) or 'nothing'})")
        data = f["data"]
        if "env_args" not in data.attrs:
            raise self._fail("data", "missing attribute 'env_args'")
        self._env_args = _parse_env_args(data.attrs["env_args"], self._path)
        env_name = self._env_args["env_name"]
        if expected_env is not None and env_name != expected_env:
            raise self._fail("data.attrs['env_args']", f"env_name is {env_name!r}, expected {expected_env!r}")
        task_name = ENV_NAME_TO_TASK.get(env_name)
        object_dim = get_task(task_name).object_dim if task_name is not None else None

        self._demo_names = _sorted_demo_names(data)
        self._lengths: dict[str, int] = {}
        for name in self._demo_names:
            try:
                self._lengths[name] = self._validate_demo(data[name], f"data/{name}", object_dim)
            except DemoFileError as err:
                if self._collect is None:
                    raise
                self._collect.append(str(err))

        self._masks: dict[str, list[str]] = {}
        if "mask" in f:
            known = set(self._demo_names)
            for mask_name, ds in f["mask"].items():
                if not isinstance(ds, h5py.Dataset) or ds.ndim != 1:
                    raise self._fail(f"mask/{mask_name}", "must be a 1-D dataset of demo names")
                members = [_to_str(x) for x in ds[()]]
                for member in members:
                    if member not in known:
                        raise self._fail(f"mask/{mask_name}", f"references {member!r}, which is not a demo in data/")
                self._masks[mask_name] = _sort_names(members)

    def _validate_demo(self, group: h5py.Group, where: str, object_dim: int | None) -> int:
        if not isinstance(group, h5py.Group):
            raise self._fail(where, "is not a group")
        for key in ("actions", "states", "rewards", "dones"):
            if key not in group:
                raise self._fail(f"{where}/{key}", "missing")
        actions = group["actions"]
        if actions.ndim != 2 or actions.shape[1] != ACTION_DIM:
            raise self._fail(f"{where}/actions", f"has shape {actions.shape}, expected (T, {ACTION_DIM})")
        t = actions.shape[0]
        if t == 0:
            raise self._fail(f"{where}/actions", "has 0 rows")
        values = actions[()]
        if not np.all(np.isfinite(values)):
            row = int(np.argwhere(~np.isfinite(values))[0, 0])
            raise self._fail(f"{where}/actions", f"has a non-finite value at step {row}")
        for key, ndim in (("states", 2), ("rewards", 1), ("dones", 1)):
            shape = group[key].shape
            if len(shape) != ndim:
                raise self._fail(f"{where}/{key}", f"has shape {shape}, expected {'(T, S)' if ndim == 2 else '(T,)'}")
            if shape[0] != t:
                raise self._fail(f"{where}/{key}", f"has {shape[0]} rows, actions has {t}")
        obs = group.get("obs")
        for key in self._obs_keys:
            if obs is None or key not in obs:
                available = ", ".join(obs.keys()) if obs is not None else "no obs group"
                if key.endswith(IMAGE_SUFFIX) and not any(k.endswith(IMAGE_SUFFIX) for k in (obs or {})):
                    raise self._fail(f"{where}/obs/{key}", f"missing: a low-dim file, without frames (available: "
                                     f"{available}); `sahorizon render-images` makes an image copy")
                raise self._fail(f"{where}/obs/{key}", f"missing (available: {available})")
            shape = obs[key].shape
            if len(shape) == 0 or shape[0] != t:
                raise self._fail(f"{where}/obs/{key}", f"has {shape[0] if shape else 0} rows, actions has {t}")
            if key.endswith(IMAGE_SUFFIX) and (len(shape) != 4 or shape[3] != 3 or obs[key].dtype != np.uint8):
                raise self._fail(f"{where}/obs/{key}", f"has shape {shape} and dtype {obs[key].dtype}, expected "
                                 f"(T, H, W, 3) uint8 frames")
            if key == "object" and object_dim is not None and shape[1:] != (object_dim,):
                want = f"(T, {object_dim}) for {self.env_name}"
                raise self._fail(f"{where}/obs/object", f"has shape {shape}, expected {want}")
            if np.issubdtype(obs[key].dtype, np.floating):
                bad = np.argwhere(~np.isfinite(obs[key][()]))
                if len(bad):
                    raise self._fail(f"{where}/obs/{key}", f"has a non-finite value at step {int(bad[0, 0])}")
        if "num_samples" in group.attrs and int(group.attrs["num_samples"]) != t:
            raise self._fail(where, f"attribute num_samples is {int(group.attrs['num_samples'])}, actions has {t} rows")
        return t

    # ------------------------------------------------------------------ API

    @property
    def _h5(self) -> h5py.File:
        if self._file is None:
            raise ValueError(f"{self._path}: DemoFile is closed")
        return self._file

    @property
    def path(self) -> Path:
        return self._path

    @property
    def env_args(self) -> dict[str, Any]:
        return json.loads(json.dumps(self._env_args))  # a copy the caller may mutate

    @property
    def env_name(self) -> str:
        return self._env_args["env_name"]

    @property
    def task(self) -> str | None:
        """Our task name (``lift``) for the file's ``env_name``, or None for other environments."""
        return ENV_NAME_TO_TASK.get(self.env_name)

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return self._obs_keys

    @property
    def demo_names(self) -> list[str]:
        """Demo names by numeric index (``demo_2`` before ``demo_10``)."""
        return list(self._demo_names)

    @property
    def lengths(self) -> dict[str, int]:
        return dict(self._lengths)

    @property
    def mask_names(self) -> list[str]:
        return sorted(self._masks)

    def split(self, name: str) -> list[str]:
        """Demo names in ``mask/<name>``, by numeric index."""
        if name not in self._masks:
            raise KeyError(f"{self._path}: no mask {name!r}; available: {', '.join(sorted(self._masks)) or '(none)'}")
        return list(self._masks[name])

    def select(self, split: str, filter_key: str | None = None) -> list[str]:
        """The demos of ``mask/<split>`` (``train``, ``valid``) within the filter key ``mask/<filter_key>``.

        robomimic's own pairs come first: a filter key ``K_train`` (``20_percent_train``,
        ``better_operator_1_train``) with a sibling ``mask/K_<split>`` gives that sibling. Otherwise
        the demos of ``mask/<split>`` that ``mask/<filter_key>`` holds (MH's ``better``, ``okay``,
        ``worse``: that quality's share of the split). ``filter_key`` None: ``mask/<split>`` itself.
        """
        if filter_key is None:
            return self.split(split)
        sibling = self._sibling(filter_key, split)
        if sibling is not None:
            return self.split(sibling)
        keep = set(self.split(filter_key))
        return [n for n in self.split(split) if n in keep]

    def filtered(self, filter_key: str | None) -> list[str]:
        """Every demo (``filter_key`` None), or those :meth:`select` can give for ``filter_key``: its
        mask's, with a ``K_train`` key's ``K_valid`` sibling. A one-line error (a
        :class:`DemoFileError`) naming the masks there are when ``mask/<filter_key>`` is missing."""
        if filter_key is None:
            return self.demo_names
        if filter_key not in self._masks:
            raise DemoFileError(f"{self._path}: no mask/{filter_key} for --filter-key (masks: "
                                f"{', '.join(self.mask_names) or 'none'})")
        sibling = self._sibling(filter_key, "valid")
        keep = set(self.split(filter_key)) | set(self.split(sibling) if sibling else ())
        return [n for n in self._demo_names if n in keep]

    def _sibling(self, filter_key: str, split: str) -> str | None:
        """robomimic's pair of a ``K_train`` filter key for ``split``: ``K_<split>`` where the file has it."""
        base = filter_key.removesuffix("_train")
        return f"{base}_{split}" if base != filter_key and f"{base}_{split}" in self._masks else None

    def obs_shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-frame shape of every obs key in the first demo (all keys, not only ``obs_keys``)."""
        if not self._demo_names:
            return {}
        obs = self._h5["data"][self._demo_names[0]].get("obs")
        return {} if obs is None else {k: tuple(v.shape[1:]) for k, v in obs.items()}

    def load(self, demo: str, next_obs: bool = False) -> Episode:
        """Read one demo: the requested obs keys (float64; frames as stored, uint8), actions, states, rewards, dones, attrs.

        ``next_obs`` is read only when asked for, since robomimic stores it as a second full
        copy of the observations and most consumers never need it.
        """
        if demo not in self._lengths:
            raise KeyError(f"{self._path}: no demo {demo!r}; demos: {_abbrev(self._demo_names)}")
        group = self._h5["data"][demo]
        obs = {k: _read_obs(group["obs"][k]) for k in self._obs_keys}
        nxt = None
        if next_obs:
            if "next_obs" not in group:
                raise self._fail(f"data/{demo}/next_obs", "missing")
            nxt = {}
            for k in self._obs_keys:
                if k not in group["next_obs"]:
                    raise self._fail(f"data/{demo}/next_obs/{k}", "missing")
                nxt[k] = _read_obs(group["next_obs"][k])
        try:
            return Episode(
                obs=obs,
                actions=np.asarray(group["actions"][()], dtype=np.float64),
                states=np.asarray(group["states"][()], dtype=np.float64),
                rewards=np.asarray(group["rewards"][()], dtype=np.float64),
                dones=np.asarray(group["dones"][()]),
                next_obs=nxt,
                attrs={k: _attr_value(v) for k, v in group.attrs.items()},
            )
        except ValueError as err:
            raise self._fail(f"data/{demo}", str(err)) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._demo_names)

    def __len__(self) -> int:
        return len(self._demo_names)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> DemoFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def split_settings(path: str | Path) -> tuple[float, int] | None:
    """``(valid_fraction, seed)`` the train/valid split of ``path`` was drawn with (None: unknown,
    e.g. a file written elsewhere or before the settings were recorded)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with h5py.File(path, "r") as f:
            attrs = f["mask"].attrs if "mask" in f else {}
            if "valid_fraction" in attrs and "seed" in attrs:
                return float(attrs["valid_fraction"]), int(attrs["seed"])
    except OSError:
        return None
    return None


def copy_masks(source: str | Path, out: str | Path) -> None:
    """Make ``out``'s masks ``source``'s, member for member (the same split, every filter key)."""
    with h5py.File(source, "r") as src, h5py.File(out, "a") as dst:
        if "mask" in dst:
            del dst["mask"]
        if "mask" in src:
            src.copy(src["mask"], dst, name="mask")


def stored_image_keys(path: str | Path) -> list[str]:
    """The ``<camera>_image`` keys of the first demo of ``path`` (empty where it has none or cannot be read)."""
    try:
        with DemoFile(path, obs_keys=()) as f:
            return [k for k in f.obs_shapes() if k.endswith(IMAGE_SUFFIX)]
    except DemoFileError:
        return []


def problems(path: str | Path, obs_keys: Sequence[str] = LOW_DIM_KEYS) -> list[str]:
    """Every problem that training would meet in the demo file ``path`` (empty: none), in file order.

    The reader's checks (layout, shapes, the task's ``object`` width, finite actions and
    observations) per demo with ``obs_keys``, plus what training needs besides: a known task and
    the ``mask/train`` and ``mask/valid`` splits. Each message names the file, demo, key and step.
    """
    found: list[str] = []
    try:
        f = DemoFile(path, obs_keys=obs_keys, collect=found)
    except DemoFileError as err:
        return found + [str(err)]
    with f:
        if f.task is None:
            found.insert(0, f"{f.path}: data.attrs['env_args']: env_name {f.env_name!r} is not one of our tasks "
                         f"({', '.join(t.env_name for t in TASKS.values())})")
        missing = [m for m in ("train", "valid") if m not in f.mask_names]
        if missing:
            found.append(f"{f.path}: mask/: no {' or '.join(missing)} split (training holds out mask/valid demos; "
                         f"`sahorizon collect` writes both)")
    return found


def summarize(path: str | Path) -> str:
    """A short human-readable summary of a demo file (for ``sahorizon data info`` and logs)."""
    with DemoFile(path, obs_keys=()) as f:
        lengths = np.array(list(f.lengths.values()), dtype=np.int64)
        lines = [f"{f.path}", f"  env: {f.env_name} (task: {f.task or 'unknown'})"]
        lines.append(f"  demos: {len(f)}, samples: {int(lengths.sum()) if lengths.size else 0}")
        if lengths.size:
            lines.append(f"  length: min {lengths.min()}, mean {lengths.mean():.1f}, max {lengths.max()}")
        shapes = f.obs_shapes()
        low = {k: v for k, v in shapes.items() if not k.endswith(IMAGE_SUFFIX)}
        frames = {k: v for k, v in shapes.items() if k.endswith(IMAGE_SUFFIX)}
        if low:
            lines.append("  obs: " + ", ".join(f"{k} {shape}" for k, shape in low.items()))
        if frames:
            first = f._h5["data"][f.demo_names[0]]["obs"]
            lines.append("  images: " + ", ".join(f"{k} {shape} {first[k].dtype}" for k, shape in frames.items()))
        if lengths.size:
            data = f._h5["data"]
            acts = [data[n]["actions"][()] for n in f.demo_names]
            lo = np.min([a.min(axis=0) for a in acts], axis=0)
            hi = np.max([a.max(axis=0) for a in acts], axis=0)
            lines.append("  action min: " + " ".join(f"{v:+.3f}" for v in lo))
            lines.append("  action max: " + " ".join(f"{v:+.3f}" for v in hi))
        masks = f.mask_names
        lines.append("  masks: " + (", ".join(f"{m} ({len(f.split(m))})" for m in masks) if masks else "(none)"))
        return "\n".join(lines)


# ---------------------------------------------------------------------------- helpers


def _read_obs(ds: h5py.Dataset) -> np.ndarray:
    """A stored observation: frames (``<camera>_image``) as they are stored (uint8), the rest float64."""
    return ds[()] if ds.name.endswith(IMAGE_SUFFIX) else np.asarray(ds[()], dtype=np.float64)


def _parse_env_args(raw: Any, path: Path) -> dict[str, Any]:
    text = _to_str(raw)
    try:
        env_args = json.loads(text)
    except json.JSONDecodeError as err:
        raise DemoFileError(f"{path}: data.attrs['env_args']: not valid JSON ({err})") from None
    if not isinstance(env_args, dict) or "env_name" not in env_args:
        raise DemoFileError(f"{path}: data.attrs['env_args']: JSON object without 'env_name'")
    return env_args


def _to_str(x: Any) -> str:
    if isinstance(x, (bytes, np.bytes_)):
        return x.decode("utf-8")
    return str(x)


def _attr_value(v: Any) -> Any:
    if isinstance(v, (bytes, np.bytes_)):
        return v.decode("utf-8")
    if isinstance(v, np.generic):
        return v.item()
    return v


def _demo_index(name: str) -> int:
    m = _DEMO_RE.match(name)
    assert m is not None, name
    return int(m.group(1))


def _sort_names(names: Sequence[str]) -> list[str]:
    return sorted(names, key=lambda n: (0, _demo_index(n), "") if _DEMO_RE.match(n) else (1, 0, n))


def _sorted_demo_names(data: h5py.Group) -> list[str]:
    return sorted((n for n in data.keys() if _DEMO_RE.match(n)), key=_demo_index)


def _abbrev(names: Sequence[str], n: int = 5) -> str:
    if not names:
        return "(none)"
    return ", ".join(names[:n]) + (f", ... ({len(names)} in all)" if len(names) > n else "")
