"""``sahorizon data from-lerobot``: a LeRobot dataset on disk written in robomimic's layout (issue M).

A LeRobot dataset (v2.x: ``data/chunk-XXX/episode_XXXXXX.parquet``, one file per episode; v3:
``data/chunk-XXX/file-XXX.parquet``, several episodes a file) keeps its frames as parquet rows with
``episode_index`` and ``frame_index`` columns and describes its features in ``meta/info.json``
(``fps``, ``features: {name: {dtype, shape, names}}``). Only the parquet rows are read (with
``pyarrow``, the extra ``sahorizon[lerobot]``); camera features stored as videos are not converted.

What it takes to become a file our tasks can execute, each refused with a one-line reason
otherwise:

- ``action`` of shape ``(7,)``: an OSC pose ``[x, y, z, ax, ay, az, gripper]``; absolute, as
  :func:`sahorizon.data.actions.measured` judges it against the end-effector path (a dataset of
  delta inputs has no controller settings to convert them with);
- ``fps`` equal to our control frequency (20 Hz);
- our observation keys, each from a feature (``KEY=FEATURE``, or ``KEY=FEATURE:START:STOP`` for a
  slice of one, e.g. of ``observation.state``); by default ``observation.<key>``;
- MuJoCo states from a feature if one is named (``states=FEATURE``; else ``(T, 0)``: commands
  that replay states refuse such a file, training does not need them).

``next.reward`` and ``next.done`` fill rewards and dones where present (else 0, and 1 at the last
step). The train/valid split is drawn as ``collect`` draws it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sahorizon.data.actions import DELTA, measured
from sahorizon.data.hdf5 import ACTION_DIM, DemoFile, DemoFileError, DemoWriter, Episode
from sahorizon.envs.robosuite_env import EnvConfig, task_env_args
from sahorizon.tasks import CONTROL_FREQ_HZ, LOW_DIM_KEYS, get_task

EXTRA = "pip install 'sahorizon[lerobot]'"


@dataclass(frozen=True)
class Source:
    """Where one of our keys comes from: ``feature[start:stop]`` (None: the whole feature)."""

    feature: str
    start: int | None = None
    stop: int | None = None

    @classmethod
    def parse(cls, text: str) -> Source:
        feature, *cut = text.split(":")
        if len(cut) not in (0, 2) or not feature:
            raise ValueError(f"{text!r}: expected FEATURE or FEATURE:START:STOP")
        try:
            return cls(feature, *(int(c) for c in cut)) if cut else cls(feature)
        except ValueError:
            raise ValueError(f"{text!r}: START and STOP must be integers") from None


def parse_mapping(items: Sequence[str]) -> dict[str, Source]:
    """``["object=observation.state:0:10", ...]`` -> ``{"object": Source(...)}``."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{item!r}: expected KEY=FEATURE[:START:STOP]")
        out[key] = Source.parse(text)
    return out


def resolve(repo_or_path: str) -> Path:
    """A dataset folder on disk, or a Hugging Face Hub dataset id fetched into the local cache (needs
    ``huggingface_hub`` and the network)."""
    path = Path(repo_or_path)
    if path.is_dir():
        return path
    if path.exists() or not re.fullmatch(r"[\w.-]+/[\w.-]+", repo_or_path):
        raise DemoFileError(f"{repo_or_path}: no such dataset folder")
    try:
        from huggingface_hub import snapshot_download
    except ImportError:
        raise DemoFileError(f"{repo_or_path}: no such folder; fetching it as a Hub dataset needs huggingface_hub "
                            f"(pip install huggingface_hub), or download it and pass the folder") from None
    try:
        return Path(snapshot_download(repo_or_path, repo_type="dataset", allow_patterns=["meta/*", "data/*"]))
    except Exception as err:  # offline, unknown repo, no access: the hub's own reason, in one line
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DemoFileError(f"{repo_or_path}: no such folder, and fetching it from the Hub failed ({reason})") from None


def _read_rows(root: Path) -> dict[str, np.ndarray]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise RuntimeError(f"reading LeRobot datasets needs pyarrow: {EXTRA}") from None
    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise DemoFileError(f"{root}: no data/**/*.parquet files (not a LeRobot dataset on disk?)")
    table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")
    columns = {}
    for name in table.column_names:
        column = table.column(name)
        if pa.types.is_list(column.type) or pa.types.is_fixed_size_list(column.type):
            columns[name] = np.asarray(column.to_pylist(), dtype=np.float64)
        elif pa.types.is_integer(column.type) or pa.types.is_floating(column.type) or pa.types.is_boolean(column.type):
            columns[name] = column.to_numpy(zero_copy_only=False)
    return columns


@dataclass(frozen=True)
class LeRobotSummary:
    path: Path
    demos: int
    frames: int
    keys: dict[str, str]  # our key -> its source, as text
    skipped: list[str]  # features not converted (videos, images, others)


def from_lerobot(root: str | Path, out: str | Path, task: str, mapping: Mapping[str, Source] | None = None,
                 valid_fraction: float = 0.1, seed: int = 0) -> LeRobotSummary:
    """Write ``out`` from the LeRobot dataset folder ``root`` for ``task`` (module docstring)."""
    root, out = Path(root), Path(out)
    spec = get_task(task)
    if out.exists():
        raise FileExistsError(f"{out}: exists; from-lerobot writes a new file (choose another OUT)")
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DemoFileError(f"{root}: no meta/info.json (not a LeRobot dataset on disk?)")
    info = json.loads(info_path.read_text())
    features = info.get("features", {})
    fps = info.get("fps")
    if fps is not None and int(round(float(fps))) != CONTROL_FREQ_HZ:
        raise DemoFileError(f"{info_path}: fps is {fps}; our tasks step at {CONTROL_FREQ_HZ} Hz, so its actions "
                            f"would be executed at another rate than recorded")
    action = features.get("action", {})
    shape = tuple(action.get("shape", ()))
    if shape != (ACTION_DIM,):
        names = action.get("names")
        raise DemoFileError(f"{info_path}: features.action has shape {list(shape)} (names: {names}); our tasks execute "
                            f"a {ACTION_DIM}-D OSC pose [x, y, z, ax, ay, az, gripper], so it cannot be run here")
    wanted = {k: Source(f"observation.{k}") for k in (*LOW_DIM_KEYS, "robot0_eef_quat_site")}
    wanted.update(mapping or {})
    states = wanted.pop("states", None)
    missing = [f"{k} <- {s.feature}" for k, s in wanted.items() if s.feature not in features and k in LOW_DIM_KEYS]
    if missing:
        have = ", ".join(sorted(features))
        raise DemoFileError(f"{info_path}: no feature for {'; '.join(missing)} (features: {have}); map them with "
                            f"--obs KEY=FEATURE[:START:STOP]")
    wanted = {k: s for k, s in wanted.items() if s.feature in features}
    rows = _read_rows(root)
    for need in ("episode_index", "action"):
        if need not in rows:
            raise DemoFileError(f"{root}/data: parquet rows have no {need!r} column")
    order = np.lexsort((rows.get("frame_index", rows.get("index", np.arange(len(rows["action"])))),
                        rows["episode_index"]))
    rows = {k: v[order] for k, v in rows.items()}
    cut = {}
    for key, source in [*wanted.items(), *([("states", states)] if states else [])]:
        if source.feature not in rows:
            raise DemoFileError(f"{root}/data: feature {source.feature!r} (for {key}) is not a numeric parquet column")
        column = rows[source.feature].reshape(len(rows["action"]), -1)
        cut[key] = column[:, source.start:source.stop]
    if "object" in cut and cut["object"].shape[1] != spec.object_dim:
        raise DemoFileError(f"{root}: object <- {keys_text(wanted)['object']} is {cut['object'].shape[1]} wide; "
                            f"{spec.name}'s object vector has {spec.object_dim} numbers")
    episodes = np.unique(rows["episode_index"])
    bounds = {int(e): np.flatnonzero(rows["episode_index"] == e) for e in episodes}
    actions = [rows["action"][bounds[e]].reshape(-1, ACTION_DIM) for e in bounds]
    if "robot0_eef_pos" in cut:
        found = measured(actions, [cut["robot0_eef_pos"][bounds[e]] for e in bounds])
        if found.kind == DELTA:
            raise DemoFileError(f"{root}: its actions look like delta OSC inputs ({found.delta_m * 1000:.1f} mm off the "
                                f"end-effector path as deltas, {found.absolute_m * 1000:.1f} mm as absolute poses); "
                                f"from-lerobot takes absolute poses, and a LeRobot dataset has no controller settings "
                                f"to convert deltas with")
    env_args = task_env_args(EnvConfig(spec.name))
    env_args["converted_from"] = {"lerobot": str(root), "codebase_version": info.get("codebase_version"),
                                  "keys": {k: vars(s) for k, s in wanted.items()}}
    try:
        with DemoWriter(out, env_args, valid_fraction=valid_fraction, mask_seed=seed) as writer:
            for (e, idx), act in zip(bounds.items(), actions):
                t = len(idx)
                rewards = rows["next.reward"][idx].astype(np.float64) if "next.reward" in rows else np.zeros(t)
                dones = rows["next.done"][idx].astype(np.int64) if "next.done" in rows else np.r_[np.zeros(t - 1), 1]
                writer.append(Episode(obs={k: v[idx] for k, v in cut.items() if k != "states"}, actions=act,
                                      states=cut["states"][idx] if "states" in cut else np.zeros((t, 0)),
                                      rewards=rewards, dones=dones.astype(np.int64),
                                      attrs={"lerobot_episode_index": e}), name=f"demo_{e}")
        with DemoFile(out, task=spec.name):  # our reader's checks: object width, finite values
            pass
    except BaseException:
        out.unlink(missing_ok=True)
        raise
    skipped = sorted(f for f in features if f not in {s.feature for s in wanted.values()} | {"action"}
                     and f not in ("episode_index", "frame_index", "index", "timestamp", "task_index")
                     and (states is None or f != states.feature))
    return LeRobotSummary(out, len(bounds), int(len(rows["action"])), keys_text(wanted), skipped)


def keys_text(mapping: Mapping[str, Source]) -> dict[str, str]:
    """``{key: "feature[start:stop]"}``, for messages and the summary."""
    return {k: s.feature + ("" if s.start is None else f"[{s.start}:{s.stop}]") for k, s in mapping.items()}
