"""Benchmark plots (PNG): the SA forecast along an episode with its sampling instants (paper
Fig. 4), the T_a histogram per rule, and success versus samplings per episode (the Pareto view)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from sahorizon.evaluation.results import EpisodeRow


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_sa_episode(row: EpisodeRow, path: Path) -> Path:
    """The executed part of each chunk's forecast, stitched along the episode; a line per sampling."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for chunk in row.chunks:
        forecast = chunk.info.get("forecast")
        t0, t_a = chunk.step, chunk.exec_horizon
        if forecast is not None:
            steps = np.arange(t0, t0 + len(forecast))
            ax.plot(steps, forecast, color="0.8", lw=0.8)  # the whole forecast, faint
            ax.plot(steps[:t_a], forecast[:t_a], color="C0", lw=1.5)
        ax.axvline(t0, color="C3", lw=0.6, alpha=0.7)
    cell = row.cell
    ax.set_yscale("log")
    ax.set_xlabel("control step (red: chunk sampled)")
    ax.set_ylabel("forecast SA")
    ax.set_title(f"{cell.task} / {cell.disturbance}: seed {row.seed}, "
                 f"{'success' if row.success else 'failure'}, {row.num_samplings} samplings, "
                 f"mean T_a {row.mean_exec_horizon:.1f}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_horizon_histogram(rows_by_rule: dict[str, list[EpisodeRow]], title: str, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.2))
    t_h = max((len(c.info.get("forecast", [])) for rs in rows_by_rule.values() for r in rs for c in r.chunks),
              default=0) or max(c.exec_horizon for rs in rows_by_rule.values() for r in rs for c in r.chunks)
    bins = np.arange(0.5, t_h + 1.5)
    for rule, rows in sorted(rows_by_rule.items()):
        values = [c.exec_horizon for r in rows for c in r.chunks]
        ax.hist(values, bins=bins, histtype="step", lw=1.5, density=True,
                label=f"{rule} (mean {np.mean(values):.1f})")
    ax.set_xlabel("T_a")
    ax.set_ylabel("share of chunks")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_pareto(summaries: list[Any], task: str, path: Path) -> Path:
    """Success against samplings per episode, one panel per disturbance: fixed T_a as the front
    (a line through its horizons), every other rule (and coherence variant) as its own markers, each
    with its 95 % Wilson interval, so a reader sees which rule lies above the fixed front at the same
    cost (the paired table says whether a gap is real; these bars ignore the pairing)."""
    plt = _plt()
    disturbances = sorted({s.disturbance for s in summaries if s.task == task})
    rules = sorted({s.rule for s in summaries if s.task == task and s.protocol == "global"},
                   key=lambda r: (r != "fixed", r))
    markers = "os^Dv<>pPX*h"
    fig, axes = plt.subplots(1, len(disturbances), figsize=(4.6 * len(disturbances), 3.6), squeeze=False)
    for ax, dist in zip(axes[0], disturbances):
        for i, rule in enumerate(rules):
            pts = sorted((s.samplings_per_episode, s.rate, s.horizon, *s.ci95) for s in summaries
                         if s.task == task and s.disturbance == dist and s.rule == rule and s.protocol == "global")
            if not pts:
                continue
            x, y, h, lo, hi = zip(*pts)
            # the 95 % Wilson interval of each cell as a vertical bar (clipped: at 0 or 1 it rounds past the rate)
            bars = np.clip([np.subtract(y, lo), np.subtract(hi, y)], 0.0, None)  # (2, points)
            style = "o-" if rule == "fixed" else markers[i % len(markers)]  # a rule's marker and colour in every panel
            ax.errorbar(x, y, yerr=bars, fmt=style, label=rule, color="black" if rule == "fixed" else f"C{i % 10}",
                        capsize=2, elinewidth=0.8, markersize=5)
            for xi, yi, hi, *_ in pts:
                ax.annotate(str(hi), (xi, yi), textcoords="offset points", xytext=(3, 3), fontsize=7)
        ax.set_title(f"{task} / {dist}")
        ax.set_xlabel("samplings per episode")
        ax.set_ylabel("success")
        ax.set_ylim(-0.02, 1.02)
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_all(rows: list[EpisodeRow], summaries: list[Any], directory: Path) -> dict[str, Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    groups: dict[tuple[str, str], list[EpisodeRow]] = defaultdict(list)
    for r in rows:
        groups[(r.cell.task, r.cell.disturbance)].append(r)
    main = {s.horizon for s in summaries if s.rule == "random"} or {s.horizon for s in summaries}
    for (task, dist), group in sorted(groups.items()):
        sa = sorted((r for r in group if r.cell.rule == "sa"), key=lambda r: r.seed)
        if sa:
            name = f"sa_episode_{task}_{dist}.png"
            paths[name] = plot_sa_episode(sa[0], directory / name)
        by_rule: dict[str, list[EpisodeRow]] = defaultdict(list)
        for r in group:
            if r.cell.horizon in main:
                by_rule[r.cell.variant].append(r)
        if by_rule:
            name = f"horizons_{task}_{dist}.png"
            paths[name] = plot_horizon_histogram(by_rule, f"{task} / {dist}: T_a per chunk", directory / name)
    for task in sorted({s.task for s in summaries}):
        name = f"pareto_{task}.png"
        paths[name] = plot_pareto(summaries, task, directory / name)
    return paths
