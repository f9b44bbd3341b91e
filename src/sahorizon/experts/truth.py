"""Ground-truth Spatial Attention of a scripted expert at its recorded states (issue C, item 7).

The experts are known functions: within a phase, the commanded position is a min-jerk path
between poses that were computed from the object's observed position (before the grasp) plus
random offsets of known spread, bent by a random via-point and jittered (``ExpertNoise``). So,
at fixed phase, the action is Gaussian around a mean ``μ(o)`` with ``∂μ/∂p_obj = w·I`` and a
per-axis std ``σ`` (``TraceStep``), and

    Att(o) = ||Σ^{-1/2} J||²_F = Σ_axis (w · scale_axis / σ_axis)²

with ``J`` taken with respect to the *normalised* observation: ``scale_axis`` is the raw size of
one normalised unit of the object-position feature (``(hi − lo) / 2`` of the estimator's
normaliser), so the truth lives in the same space as the labels. Modelling limits, stated: only
the position part of the action and the object-position part of the observation enter (yaw and
gripper commands are left out), and after the grasp the expert is open loop (``w = 0``).

The trace is recovered by replaying the expert with the demo's seed; the replayed actions must
equal the recorded ones, otherwise the demo was not made by this expert and this code refuses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sahorizon.outputs import LABELS, guard_output
from sahorizon.data.hdf5 import DemoFile, Episode
from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.experts import get_expert
from sahorizon.experts.base import TraceStep
from sahorizon.experts.rollout import run_expert
from sahorizon.progress import Progress, emit
from sahorizon.tasks import TASKS

# experts whose plans declare what follows the object (the task table's expert_truth)
TRUTH_TASKS = tuple(name for name, spec in TASKS.items() if spec.expert_truth)


def replay_trace(env: RobosuiteEnv, episode: Episode, name: str = "demo") -> list[TraceStep]:
    """The expert's trace for a recorded demo, one step per recorded action."""
    task = env.config.task
    if task not in TRUTH_TASKS:
        raise ValueError(f"ground-truth SA is available for {', '.join(TRUTH_TASKS)}, not {task!r}")
    if "seed" not in episode.attrs:
        raise ValueError(f"{name} has no 'seed' attribute: ground truth needs a demo made by our scripted expert")
    expert = get_expert(task)
    result = run_expert(env, expert, int(episode.attrs["seed"]))
    replayed = result.episode.actions
    if replayed.shape != episode.actions.shape or not np.allclose(replayed, episode.actions, atol=1e-9):
        raise ValueError(f"{name}: replaying the {task} expert with seed {episode.attrs['seed']} does not "
                         "reproduce its actions; it was not made by this expert (or its settings changed)")
    return expert.trace[: episode.length]


def true_attention(trace: list[TraceStep], scale: np.ndarray, min_std: float = 1e-4) -> np.ndarray:
    """``(T,)`` SA per step from a trace and the object position's normalised-unit size ``(3,)``."""
    w = np.array([s.weight for s in trace])  # (T,)
    std = np.maximum(np.array([s.pos_std for s in trace]), min_std)  # (T, 3)
    return np.sum((w[:, None] * np.asarray(scale)[None] / std) ** 2, axis=1)


def expert_labels(data: str | Path, scores: str | Path, out: str | Path | None = None, norm: str = "squared",
                  demos: list[str] | None = None,
                  progress: Progress | None = None, overwrite: bool = False
                  ) -> tuple[Path, dict[str, list[TraceStep]]]:
    """Ground-truth SA labels for ``data``'s demos in ``scores``' normalised space, as a label sidecar
    (a ``replay expert`` progress event per demo; ``out``: see ``attention.labels.label_demos``).

    Returns the file and the traces (for per-phase diagnostics). ``demos``: a subset (default all).
    """
    from sahorizon.attention.labels import expert_label_path, load_scores, object_position_scale, write_labels
    from sahorizon.envs.robosuite_env import EnvConfig

    if norm not in ("squared", "plain"):
        raise ValueError(f"norm must be 'squared' or 'plain', got {norm!r}")
    out = Path(out) if out is not None else expert_label_path(data)
    guard_output(out, LABELS, overwrite=overwrite, inputs=(data, scores))
    model = load_scores(scores)
    scale = object_position_scale(model)
    labels, traces = {}, {}
    with DemoFile(data) as f:
        task = f.task
        if task not in TRUTH_TASKS:
            raise ValueError(f"{data}: ground-truth SA is available for {', '.join(TRUTH_TASKS)}, not {task!r}")
        names = demos if demos is not None else f.demo_names
        env = RobosuiteEnv(EnvConfig(task))
        try:
            for i, name in enumerate(names):
                traces[name] = replay_trace(env, f.load(name), f"{data}: data/{name}")
                att = true_attention(traces[name], scale)
                labels[name] = att if norm == "squared" else np.sqrt(att)
                emit(progress, "replay expert", i + 1, len(names), unit="demo")
        finally:
            env.close()
    attrs = {"source": Path(data).name, "scores": str(scores), "label_sigma": float("nan"), "norm": norm,
             "expectation": "expert", "space": "normalized", "n_samples": 0}
    return write_labels(out, labels, attrs), traces


def truth_and_phases(data: str | Path, scores: str | Path, names: list[str],
                     out: str | Path) -> tuple[list[np.ndarray], list[list[str]]]:
    """Per demo of ``names``: the expert's ground-truth SA ``(T,)`` and its phase kinds (for diagnose)."""
    from sahorizon.attention.labels import read_labels

    path, traces = expert_labels(data, scores, out=out, demos=names)
    found = read_labels(path, names)
    return [found[n] for n in names], [[step.kind for step in traces[n]] for n in names]
