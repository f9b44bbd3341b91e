"""The one task table (DESIGN.md, "Plug-in points"): the four robomimic tasks, their episode
limits, how robomimic's ``object`` vector is built, the object a disturbance moves, whether the
scripted expert gives ground-truth SA, and the presets (T_H, fixed T_a, training steps).

It sits below data, envs, attention and training and imports none of them, so each of those
reads the same table instead of keeping its own per-task dictionary.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from sahorizon.config import did_you_mean

# what a vision policy reads beside its cameras: the robot's own state, not the object's (robomimic's
# image configs and Diffusion Policy's image policies read these three; the object is seen, not given)
PROPRIO_KEYS: tuple[str, ...] = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
LOW_DIM_KEYS: tuple[str, ...] = ("object", *PROPRIO_KEYS)
CONTROL_FREQ_HZ = 20


@dataclass(frozen=True)
class TaskPreset:
    """Per-task defaults of policy training and of the forecaster (DESIGN.md, index conventions)."""

    pred_horizon: int  # T_H
    exec_horizon: int  # fixed T_a used for selection rollouts (the paper's T_avg)
    steps: int  # policy training steps

    def __post_init__(self) -> None:
        if not 1 <= self.exec_horizon <= self.pred_horizon:
            raise ValueError(f"exec_horizon must lie in [1, pred_horizon={self.pred_horizon}], got {self.exec_horizon}")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")


@dataclass(frozen=True)
class TaskSpec:
    """One task.

    ``object_observables`` are robosuite observable names concatenated, in this order, into
    robomimic's ``object`` key. robosuite 1.5 orders its own ``object-state`` differently
    (relative poses first); robomimic's published datasets (robosuite 1.2/1.3) put each object's
    world pose first, then its pose relative to the end effector, which is what we write.

    ``site_keys`` are extra low-dim keys, each ``(key, site)``: the world position ``(3,)`` of a
    MuJoCo site, observed and written beside robomimic's keys (not among them: a policy reads one
    only when ``train policy --obs-key`` names it). Square's is its nut's handle, where the expert
    grasps; the ``object`` vector gives the nut's centre and orientation, from which a policy must
    otherwise work the handle out.

    ``object_joint`` is the free joint of the object a disturbance moves (None: no disturbance
    is defined). ToolHang's is the tool's: the gripper first comes near it at the tool grasp,
    after the frame stands, where a grasp must be precise (the frame it nears at the start;
    ``benchmarks/trigger_steps.py``). ``expert_truth`` says whether the scripted expert's plan
    declares what follows the object, so that ground-truth SA can be computed (experts.truth).
    """

    name: str
    env_name: str  # robosuite environment class, also robomimic's env_args["env_name"]
    horizon: int  # episode limit in control steps (robomimic's)
    object_observables: tuple[str, ...]
    object_dim: int
    preset: TaskPreset
    object_joint: str | None
    expert_truth: bool
    env_kwargs: tuple[tuple[str, object], ...] = ()
    site_keys: tuple[tuple[str, str], ...] = ()

    @property
    def extra_keys(self) -> tuple[str, ...]:
        """The low-dim keys this task writes beside ``LOW_DIM_KEYS`` (``site_keys``' keys)."""
        return tuple(key for key, _ in self.site_keys)


def _pose_obs(obj: str) -> tuple[str, ...]:
    return (f"{obj}_pos", f"{obj}_quat", f"{obj}_to_robot0_eef_pos", f"{obj}_to_robot0_eef_quat")


TASKS: dict[str, TaskSpec] = {
    "lift": TaskSpec("lift", "Lift", 400, ("cube_pos", "cube_quat", "gripper_to_cube_pos"), 10,
                     preset=TaskPreset(32, 16, 3000), object_joint="cube_joint0", expert_truth=True),
    "can": TaskSpec("can", "PickPlaceCan", 400, _pose_obs("Can"), 14,
                    preset=TaskPreset(32, 16, 6000), object_joint="Can_joint0", expert_truth=True),
    "square": TaskSpec("square", "NutAssemblySquare", 400, _pose_obs("SquareNut"), 14,
                       preset=TaskPreset(64, 32, 10000), object_joint="SquareNut_joint0", expert_truth=False,
                       site_keys=(("SquareNut_handle_pos", "SquareNut_handle_site"),)),
    "tool_hang": TaskSpec(
        "tool_hang",
        "ToolHang",
        700,
        _pose_obs("base") + _pose_obs("frame") + _pose_obs("tool") + ("frame_is_assembled", "tool_on_frame"),
        44,
        preset=TaskPreset(64, 32, 10000),
        object_joint="tool_joint0",
        expert_truth=False,
    ),
}

ENV_NAME_TO_TASK = {spec.env_name: name for name, spec in TASKS.items()}


def obs_layout(key: str, dim: int, task: str | None) -> list[tuple[str, int]]:
    """``[(kind, width), ...]`` covering the ``dim`` columns of observation ``key``, kind ``"pos"``,
    ``"quat"`` (``x, y, z, w``) or ``"other"``: ``*_pos`` and 4-D ``*_quat`` keys whole, and ``object``
    by the task's observables (``*_pos`` 3-D, ``*_quat`` 4-D, flags 1-D) when their widths add up to
    ``dim`` (no guessing otherwise)."""
    if key.endswith("_pos"):
        return [("pos", dim)]
    if key.endswith("_quat"):
        return [("quat", dim)] if dim == 4 else [("other", dim)]
    if key == "object" and task is not None:
        spec = get_task(task)
        if spec.object_dim == dim:
            parts = [("pos", 3) if name.endswith("_pos") else ("quat", 4) if name.endswith("_quat") else ("other", 1)
                     for name in spec.object_observables]
            if sum(w for _, w in parts) == dim:
                return parts
    return [("other", dim)]


def quaternion_starts(obs_dims: Mapping[str, int], task: str | None) -> tuple[tuple[str, int], ...]:
    """``(key, start)`` of each quaternion among the keys ``obs_dims`` names (:func:`obs_layout`)."""
    found = []
    for key, dim in obs_dims.items():
        col = 0
        for kind, width in obs_layout(key, dim, task):
            if kind == "quat":
                found.append((key, col))
            col += width
    return tuple(found)


def get_task(name: str) -> TaskSpec:
    """Look a task up by our name (``lift``) or robosuite's (``Lift``), with a did-you-mean error."""
    if name in TASKS:
        return TASKS[name]
    if name in ENV_NAME_TO_TASK:
        return TASKS[ENV_NAME_TO_TASK[name]]
    hint = did_you_mean(str(name), list(TASKS) + list(ENV_NAME_TO_TASK))
    raise KeyError(f"unknown task {name!r}{hint}; known: {', '.join(TASKS)}")
