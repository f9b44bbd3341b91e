"""Action conventions of demonstration files: absolute OSC poses (ours) or delta ones (robomimic's).

sahorizon's policies emit *absolute* world-frame poses ``[x, y, z, ax, ay, az, gripper]``
(``envs.robosuite_env``). robomimic's published ``low_dim.hdf5`` / ``image.hdf5`` hold *delta*
OSC actions instead: ``a ∈ [-1, 1]^6`` (plus the gripper), scaled by the controller to a step
from the *achieved* pose at that control step (robosuite's ``goal_update_mode="achieved"``)::

    s(a)   = (clip(a, in_min, in_max) − (in_max + in_min)/2) · |out_max − out_min| / |in_max − in_min|
             + (out_max + out_min)/2                      (robosuite's ``scale_action``; defaults
                                                          0.05 m and 0.5 rad per unit)
    p_goal = p_site + R_b · s(a)[0:3]
    R_goal = R_b · Rot(s(a)[3:6]) · R_bᵀ · R_site

``p_site, R_site`` the gripper site's pose when the action is applied, ``R_b`` the orientation of
the frame the deltas are expressed in: the robot base for robosuite 1.5's ``input_ref_frame
"base"``, the world for ``"world"`` and for robosuite ≤ 1.4 (whose OSC added deltas in the world
frame). The Panda's base is not rotated in these tasks, so both give the same numbers there.
:func:`delta_to_absolute` is this map: the absolute action *the controller reached for*, which an
absolute-input OSC with the same gains tracks the same way. :func:`absolute_to_delta` inverts it
(clipped to the input range), for experts recording under a delta controller.

Where a file declares its convention (``env_args["env_kwargs"]["controller_configs"]``: robosuite
≤ 1.4's flat ``{"type": "OSC_POSE", "control_delta": ...}`` or 1.5's composite ``{"type": "BASIC",
"body_parts": {"right": {..., "input_type": ...}}}``), :func:`declared` reads it; the actions are
checked against the end-effector path as well (:func:`measured`), since a file may say one thing
and hold another.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sahorizon.data.hdf5 import DemoFile, DemoFileError
from sahorizon.data.rotation import axis_angle_to_matrix, matrix_to_axis_angle

ABSOLUTE, DELTA, UNKNOWN = "absolute", "delta", "unknown"
FIX = "sahorizon data to-absolute {path} OUT.hdf5"  # the command a refusal names


@dataclass(frozen=True)
class DeltaScale:
    """How a delta OSC controller scales its input (robosuite's ``scale_action``) and its frame."""

    input_min: tuple[float, ...] = (-1.0,) * 6
    input_max: tuple[float, ...] = (1.0,) * 6
    output_min: tuple[float, ...] = (-0.05,) * 3 + (-0.5,) * 3
    output_max: tuple[float, ...] = (0.05,) * 3 + (0.5,) * 3
    ref_frame: str = "world"  # "base" or "world"

    def __post_init__(self) -> None:
        for name in ("input_min", "input_max", "output_min", "output_max"):
            value = np.broadcast_to(np.asarray(getattr(self, name), dtype=np.float64), (6,))
            object.__setattr__(self, name, tuple(float(v) for v in value))
        if any(hi <= lo for lo, hi in zip(self.input_min, self.input_max)):
            raise ValueError(f"delta controller: input_max {self.input_max} must exceed input_min {self.input_min}")
        if self.ref_frame not in ("base", "world"):
            raise ValueError(f"delta controller: input_ref_frame {self.ref_frame!r} is neither 'base' nor 'world'")

    @classmethod
    def from_controller(cls, cfg: Mapping[str, Any], ref_frame: str = "world") -> DeltaScale:
        """From one arm's OSC settings (robosuite's ``input_min``/``max``, ``output_min``/``max``)."""
        defaults = cls()
        return cls(cfg.get("input_min", defaults.input_min), cfg.get("input_max", defaults.input_max),
                   cfg.get("output_min", defaults.output_min), cfg.get("output_max", defaults.output_max),
                   str(cfg.get("input_ref_frame", ref_frame)))

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.asarray(v) for v in (self.input_min, self.input_max, self.output_min, self.output_max))

    def scale(self, delta: np.ndarray) -> np.ndarray:
        """``(..., 6)`` controller input -> metres and radians (clipped to the input range first)."""
        lo, hi, out_lo, out_hi = self._arrays()
        gain = np.abs(out_hi - out_lo) / np.abs(hi - lo)
        return (np.clip(delta, lo, hi) - (hi + lo) / 2) * gain + (out_hi + out_lo) / 2

    def unscale(self, step: np.ndarray) -> np.ndarray:
        """``(..., 6)`` metres and radians -> controller input, clipped to its range."""
        lo, hi, out_lo, out_hi = self._arrays()
        gain = np.abs(out_hi - out_lo) / np.abs(hi - lo)
        return np.clip((step - (out_hi + out_lo) / 2) / gain + (hi + lo) / 2, lo, hi)


def delta_to_absolute(delta: np.ndarray, site_pos: np.ndarray, site_rot: np.ndarray, scale: DeltaScale,
                      base_rot: np.ndarray | None = None) -> np.ndarray:
    """Delta actions ``(T, 7)`` applied at site poses ``(T, 3)``, ``(T, 3, 3)`` -> absolute ``(T, 7)``
    (axis-angle with angle in [0, π]; the gripper column unchanged)."""
    delta = np.asarray(delta, dtype=np.float64)
    base = np.eye(3) if base_rot is None or scale.ref_frame == "world" else np.asarray(base_rot, dtype=np.float64)
    step = scale.scale(delta[:, :6])  # (T, 6)
    pos = site_pos + step[:, :3] @ base.T
    rot = base @ axis_angle_to_matrix(step[:, 3:6]) @ base.T @ site_rot  # (T, 3, 3)
    return np.concatenate([pos, matrix_to_axis_angle(rot), delta[:, 6:7]], axis=1)


def absolute_to_delta(absolute: np.ndarray, site_pos: np.ndarray, site_rot: np.ndarray, scale: DeltaScale,
                      base_rot: np.ndarray | None = None) -> np.ndarray:
    """Absolute actions ``(T, 7)`` -> the delta inputs ``(T, 7)`` that reach for them from the site
    poses (clipped to the input range: a target farther than one step is approached, not reached)."""
    absolute = np.asarray(absolute, dtype=np.float64)
    base = np.eye(3) if base_rot is None or scale.ref_frame == "world" else np.asarray(base_rot, dtype=np.float64)
    move = (absolute[:, :3] - site_pos) @ base  # base-frame displacement
    turn = base.T @ axis_angle_to_matrix(absolute[:, 3:6]) @ np.swapaxes(site_rot, -1, -2) @ base
    step = np.concatenate([move, matrix_to_axis_angle(turn)], axis=1)
    return np.concatenate([scale.unscale(step), absolute[:, 6:7]], axis=1)


# ---------------------------------------------------------------------------- detection


@dataclass(frozen=True)
class Declared:
    """What a file's ``env_args`` says: ``kind`` absolute / delta / unknown, the delta scale, and where
    it was read (``source``)."""

    kind: str
    scale: DeltaScale | None
    source: str


def declared(env_args: Mapping[str, Any]) -> Declared:
    """The convention ``env_args`` declares (robosuite ≤ 1.4 or 1.5 controller settings; module docstring)."""
    cfg = (env_args.get("env_kwargs") or {}).get("controller_configs")
    if isinstance(cfg, list):  # robosuite 1.2 files of several robots; one arm here
        cfg = cfg[0] if cfg else None
    if not isinstance(cfg, Mapping):
        return Declared(UNKNOWN, None, "no controller_configs in env_args")
    if "body_parts" in cfg:  # robosuite 1.5 composite controller
        parts = cfg["body_parts"]
        arm = parts.get("right") or (parts.get("arms") or {}).get("right")
        if not isinstance(arm, Mapping):
            return Declared(UNKNOWN, None, f"composite controller without a right arm ({', '.join(parts)})")
        where = "controller_configs.body_parts.right"
        if arm.get("type") != "OSC_POSE":
            return Declared(UNKNOWN, None, f"{where}.type is {arm.get('type')!r}, not OSC_POSE")
        kind = str(arm.get("input_type", "delta"))
        return Declared(kind, DeltaScale.from_controller(arm, "base") if kind == DELTA else None,
                        f"{where}.input_type = {kind!r}")
    if cfg.get("type") != "OSC_POSE":
        return Declared(UNKNOWN, None, f"controller_configs.type is {cfg.get('type')!r}, not OSC_POSE")
    delta = bool(cfg.get("control_delta", True))  # robosuite ≤ 1.4: deltas unless told otherwise
    return Declared(DELTA if delta else ABSOLUTE, DeltaScale.from_controller(cfg, "world") if delta else None,
                    f"controller_configs.control_delta = {str(delta).lower()}")


@dataclass(frozen=True)
class Measured:
    """The end-effector path against the actions: median distances (m) from the position reached one
    step later to the action's position (absolute reading) and to the site plus the scaled step
    (delta reading), and the share of action entries (pose columns) outside the delta input range.
    ``kind``: absolute where over 1 % lie outside (a delta controller's inputs cannot) and the
    absolute reading is the closer; else the reading at most half as far off as the other; else
    unknown."""

    kind: str
    absolute_m: float
    delta_m: float
    outside: float
    steps: int


def measured(actions: list[np.ndarray], eef_pos: list[np.ndarray], scale: DeltaScale | None = None) -> Measured:
    """Which convention the actions ``[(T, 7)]`` follow, given ``robot0_eef_pos`` ``[(T, 3)]`` of the same demos."""
    scale = scale or DeltaScale()
    as_abs, as_delta, outside, entries = [], [], 0, 0
    lo, hi = np.asarray(scale.input_min), np.asarray(scale.input_max)
    for a, p in zip(actions, eef_pos):
        outside += int(((a[:, :6] < lo - 1e-6) | (a[:, :6] > hi + 1e-6)).sum())
        entries += a[:, :6].size
        if len(a) < 2:
            continue
        reached = p[1:]  # (T-1, 3): where the site was one step after each action
        as_abs.append(np.linalg.norm(a[:-1, :3] - reached, axis=1))
        as_delta.append(np.linalg.norm(p[:-1] + scale.scale(a[:-1, :6])[:, :3] - reached, axis=1))
    if not as_abs:
        return Measured(UNKNOWN, float("nan"), float("nan"), float("nan"), 0)
    d_abs, d_delta = float(np.median(np.concatenate(as_abs))), float(np.median(np.concatenate(as_delta)))
    share = outside / max(1, entries)
    if share > 0.01:
        kind = ABSOLUTE if d_abs < d_delta else UNKNOWN
    else:
        kind = ABSOLUTE if d_abs <= 0.5 * d_delta else DELTA if d_delta <= 0.5 * d_abs else UNKNOWN
    return Measured(kind, d_abs, d_delta, share, int(sum(len(x) for x in as_abs)))


@dataclass(frozen=True)
class Convention:
    path: Path
    declared: Declared
    measured: Measured  # unknown over 0 steps where the file has no robot0_eef_pos to check against
    env_args: dict[str, Any]

    @property
    def kind(self) -> str:
        """delta where either says delta, absolute where one says absolute and neither delta, else unknown."""
        kinds = {self.declared.kind, self.measured.kind}
        return DELTA if DELTA in kinds else ABSOLUTE if ABSOLUTE in kinds else UNKNOWN

    def describe(self) -> str:
        m = self.measured
        if not m.steps:
            return f"{self.kind} (env_args: {self.declared.source}; no robot0_eef_pos to check the actions against)"
        return (f"{self.kind} (env_args: {self.declared.source}; actions vs end-effector path over {m.steps} steps: "
                f"{m.absolute_m * 1000:.1f} mm off as absolute, {m.delta_m * 1000:.1f} mm as delta, {m.outside:.0%} of "
                f"entries outside the delta input range)")


def convention(path: str | Path, demos: int = 20) -> Convention:
    """Detect the action convention of ``path`` from its env_args and its first ``demos`` demos (by
    their env_args alone where they have no ``robot0_eef_pos``)."""
    with DemoFile(path, obs_keys=()) as f:  # validated once, then read through the same handle
        env_args = f.env_args
        groups = [f._h5["data"][n] for n in f.demo_names[:demos]]  # noqa: SLF001
        if all("obs" in g and "robot0_eef_pos" in g["obs"] for g in groups):
            actions = [g["actions"][()] for g in groups]
            eef = [g["obs"]["robot0_eef_pos"][()] for g in groups]
        else:
            actions, eef = [], []
    said = declared(env_args)
    return Convention(Path(path), said, measured(actions, eef, said.scale), env_args)


def recorded_before_15(env_args: Mapping[str, Any]) -> str | None:
    """The robosuite version a file was written by, where that is before 1.5 (none recorded: robomimic
    v0.1's 1.2), else None. Those versions' observations differ from ours (Lift's
    ``gripper_to_cube_pos`` is ``eef − cube`` there, ``cube − eef`` in 1.5)."""
    if "converted_from" in env_args:  # our conversion re-derived them
        return None
    version = str(env_args.get("env_version") or "1.2 (none recorded)")
    try:
        major, minor = (int(x) for x in version.split()[0].split(".")[:2])
    except ValueError:
        return None
    return version if (major, minor) < (1, 5) else None


def require_absolute(path: str | Path) -> None:
    """Raise :class:`DemoFileError` naming the file and the fix unless its actions are absolute poses
    and its observations robosuite 1.5's (a file of robosuite ≤ 1.4 is converted first too).

    A file without ``robot0_eef_pos`` cannot be checked against its path and is judged by its
    env_args alone.
    """
    found = convention(path)
    if found.kind == DELTA:
        note = "" if found.declared.kind == DELTA else f" although env_args says {found.declared.kind}"
        raise DemoFileError(f"{path}: holds delta OSC actions{note}: {found.describe()}; sahorizon's policies execute "
                            f"absolute poses: convert it first with `{FIX.format(path=path)}`")
    old = recorded_before_15(found.env_args)
    if old is not None:
        raise DemoFileError(f"{path}: written by robosuite {old}, whose observations differ from 1.5's (e.g. Lift's "
                            f"gripper_to_cube_pos has the opposite sign); `{FIX.format(path=path)}` re-derives them "
                            f"from the states (and converts delta actions)")
