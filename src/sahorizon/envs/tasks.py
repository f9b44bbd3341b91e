"""The four robomimic tasks: names, episode limits and how robomimic's ``object`` vector is built."""

from __future__ import annotations

import difflib
from dataclasses import dataclass

LOW_DIM_KEYS: tuple[str, ...] = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
CONTROL_FREQ_HZ = 20


@dataclass(frozen=True)
class TaskSpec:
    """One task.

    ``object_observables`` are robosuite observable names concatenated, in this order, into
    robomimic's ``object`` key. robosuite 1.5 orders its own ``object-state`` differently
    (relative poses first); robomimic's published datasets (robosuite 1.2/1.3) put each object's
    world pose first, then its pose relative to the end effector, which is what we write.
    """

    name: str
    env_name: str  # robosuite environment class, also robomimic's env_args["env_name"]
    horizon: int  # episode limit in control steps (robomimic's)
    object_observables: tuple[str, ...]
    object_dim: int
    env_kwargs: tuple[tuple[str, object], ...] = ()


def _pose_obs(obj: str) -> tuple[str, ...]:
    return (f"{obj}_pos", f"{obj}_quat", f"{obj}_to_robot0_eef_pos", f"{obj}_to_robot0_eef_quat")


TASKS: dict[str, TaskSpec] = {
    "lift": TaskSpec("lift", "Lift", 400, ("cube_pos", "cube_quat", "gripper_to_cube_pos"), 10),
    "can": TaskSpec("can", "PickPlaceCan", 400, _pose_obs("Can"), 14),
    "square": TaskSpec("square", "NutAssemblySquare", 400, _pose_obs("SquareNut"), 14),
    "tool_hang": TaskSpec(
        "tool_hang",
        "ToolHang",
        700,
        _pose_obs("base") + _pose_obs("frame") + _pose_obs("tool") + ("frame_is_assembled", "tool_on_frame"),
        44,
    ),
}

ENV_NAME_TO_TASK = {spec.env_name: name for name, spec in TASKS.items()}


def get_task(name: str) -> TaskSpec:
    """Look a task up by our name (``lift``) or robosuite's (``Lift``), with a did-you-mean error."""
    if name in TASKS:
        return TASKS[name]
    if name in ENV_NAME_TO_TASK:
        return TASKS[ENV_NAME_TO_TASK[name]]
    options = list(TASKS) + list(ENV_NAME_TO_TASK)
    close = difflib.get_close_matches(name, options, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    raise KeyError(f"unknown task {name!r}; known: {', '.join(TASKS)}.{hint}")
