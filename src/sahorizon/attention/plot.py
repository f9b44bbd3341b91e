"""SA along one demonstration, with the gripper, to see where it peaks (the paper's Fig. 4 shape)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sahorizon.attention.diagnose import gripper_events
from sahorizon.attention.labels import default_label_path, label_attrs, read_labels
from sahorizon.data.hdf5 import DemoFile


def plot_demo(data: str | Path, demo: int, labels: str | Path | None = None, out: str | Path | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")  # off-screen, no display needed
    import matplotlib.pyplot as plt

    labels = Path(labels) if labels is not None else default_label_path(data)
    name = f"demo_{demo}"
    att = read_labels(labels, [name])[name]
    attrs = label_attrs(labels)
    with DemoFile(data, obs_keys=("robot0_gripper_qpos",)) as f:
        episode = f.load(name)
    out = Path(out) if out is not None else labels.with_name(f"{labels.stem}_{name}.png")

    t = np.arange(episode.length)
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=120)
    ax.semilogy(t, np.maximum(att, 1e-12), color="tab:red", lw=1.5, label="Spatial Attention")
    ax.set_xlabel("control step (20 Hz)")
    ax.set_ylabel(f"SA ({attrs.get('norm', 'squared')} norm, σ={attrs.get('label_sigma', float('nan')):.3g})")
    twin = ax.twinx()
    opening = episode.obs["robot0_gripper_qpos"][:, 0] - episode.obs["robot0_gripper_qpos"][:, 1]
    twin.plot(t, opening, color="tab:blue", lw=1, label="gripper opening (m)")
    twin.step(t, 0.02 + 0.02 * (episode.actions[:, -1] > 0), color="tab:gray", lw=1, ls="--", where="post",
              label="gripper command (closed high)")
    twin.set_ylabel("gripper")
    return _finish(fig, ax, twin, episode.actions, f"{Path(data).name} {name}: Spatial Attention along the demonstration",
                   out)


def _finish(fig, ax, twin, actions: np.ndarray, title: str, out: str | Path) -> Path:
    """The grasp/release lines of ``actions`` ``(T, D_a)``, one legend for both axes, the title; saved to ``out``."""
    import matplotlib.pyplot as plt

    for step, kind in gripper_events(actions):
        ax.axvline(step, color="k", lw=0.6, alpha=0.5)
        ax.text(step, ax.get_ylim()[1], kind, rotation=90, va="top", ha="right", fontsize=7)
    lines, names = ax.get_legend_handles_labels()
    more, more_names = twin.get_legend_handles_labels()
    ax.legend(lines + more, names + more_names, fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_label_traces(demo: str, labels: dict[str, np.ndarray], gripper: np.ndarray, out: str | Path,
                      title: str = "") -> Path:
    """Several label sets along one demo (each divided by its own median, so their shapes compare),
    with the gripper command and the grasp/release lines: issue J's state SA against latent SA."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gripper = np.asarray(gripper)
    t = np.arange(len(gripper))
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=120)
    for name, att in labels.items():
        att = np.maximum(np.asarray(att, dtype=np.float64), 1e-12)
        ax.semilogy(t, att / np.median(att), lw=1.4, label=f"{name} SA / its median")
    ax.set_xlabel("control step (20 Hz)")
    ax.set_ylabel("SA / median over the demo")
    twin = ax.twinx()
    twin.step(t, (gripper > 0).astype(float), color="tab:gray", lw=1, ls="--", where="post",
              label="gripper command (1 closed)")
    twin.set_ylim(-0.1, 3)
    twin.set_yticks([0, 1])
    return _finish(fig, ax, twin, gripper[:, None], title or f"{demo}: Spatial Attention along the demonstration", out)
