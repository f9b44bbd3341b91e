"""Diagnostics of SA labels: where along a demonstration SA sits, and what carries it.

- **Held-out gain per σ**: weighted DSM loss of the conditional vs the unconditional score on the
  held-out demos (from the score model's fit report). SA is meaningful only where the condition
  helps on trajectories the model did not see.
- **Group shares**: fraction of ``Σ ||∇_x log π||²`` carried by each feature group (e.g. the
  cube position, the gripper quaternion) over all held-out steps; a near-constant group with a
  large share points at a normalisation artefact rather than at the demonstrator.
- **Decision-point ratio**: mean SA within ``radius`` steps of a *gripper command change* (the
  grasp: open → closed; the place/release: closed → open) over mean SA elsewhere. These are the
  steps where the paper's Fig. 4 peaks (grasp, insert); a ratio near 1 means SA has no structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sahorizon.attention.features import group_shares
from sahorizon.attention.labels import CrossFitScores, ScoreModel
from sahorizon.data.hdf5 import Episode


def gripper_events(actions: np.ndarray) -> list[tuple[int, str]]:
    """``[(step, "grasp" | "release")]``: steps where the gripper command changes sign."""
    closed = np.asarray(actions)[:, -1] > 0
    change = np.flatnonzero(closed[1:] != closed[:-1]) + 1
    return [(int(t), "grasp" if closed[t] else "release") for t in change]


def event_mask(length: int, events: list[tuple[int, str]], radius: int, kind: str | None = None) -> np.ndarray:
    """``(T,)`` bool: within ``radius`` steps of an event (of ``kind``, or any)."""
    mask = np.zeros(length, dtype=bool)
    for t, k in events:
        if kind is None or k == kind:
            mask[max(0, t - radius): t + radius + 1] = True
    return mask


@dataclass
class Diagnosis:
    label_sigma: float
    heldout: list  # HeldoutRow per σ
    shares: dict[str, float]
    near_ratio: dict[str, float]  # "any", "grasp", "release" -> mean SA near / mean SA elsewhere
    demos: int
    steps: int
    truth: dict[str, float] | None = None  # vs the expert's ground truth, where given
    fold_gains: list[float] | None = None  # cross-fitted: each fold's held-out gain at the label σ

    def lines(self) -> list[str]:
        out = [f"held-out DSM loss per sigma (conditional vs unconditional; labels at sigma {self.label_sigma:g}):"]
        for r in self.heldout:
            mark = "  <- labels" if np.isclose(r.sigma, self.label_sigma) else ""
            out.append(f"  sigma {r.sigma:6.3f}: cond {r.conditional:.4f}  uncond {r.unconditional:.4f}  "
                       f"gain {r.gain:+.2%} (± {r.gain_stderr:.2%}){mark}")
        if self.fold_gains:
            gains = ", ".join(f"{g:+.2%}" for g in self.fold_gains)
            out.append(f"  (fold 0 above; held-out gain at the label sigma per fold: {gains})")
        out.append(f"SA share per feature group ({self.demos} held-out demos, {self.steps} steps):")
        for name, share in sorted(self.shares.items(), key=lambda kv: -kv[1]):
            out.append(f"  {name:<34} {share:6.1%}")
        out.append("mean SA near gripper decisions / elsewhere:")
        for name, ratio in self.near_ratio.items():
            out.append(f"  {name:<8} {ratio:.2f}")
        if self.truth:
            out.append("against the expert's ground truth (steps where it is > 0):")
            for name, value in self.truth.items():
                out.append(f"  {name:<34} {value:.3g}")
        return out


def near_ratio(att: np.ndarray, near: np.ndarray) -> float:
    """Mean SA where ``near`` over mean SA elsewhere (NaN when either side is empty)."""
    return float(att[near].mean() / att[~near].mean()) if near.any() and (~near).any() else float("nan")


def compare_with_truth(att: np.ndarray, truth: np.ndarray, kinds: np.ndarray) -> dict[str, float]:
    """Spearman of labels vs truth, and the median label/truth ratio per expert phase kind."""
    from scipy.stats import spearmanr

    pos = truth > 0
    out = {"Spearman (labels, truth)": float(spearmanr(att[pos], truth[pos]).statistic),
           "truth near / elsewhere (grasp window)": float("nan")}
    for kind in ("transit", "contact", "hold", "pause"):
        m = pos & (kinds == kind)
        if m.sum() >= 5:
            out[f"median label/truth, {kind} ({int(m.sum())} steps)"] = float(np.median(att[m] / truth[m]))
    out["share of steps with truth 0 (open loop)"] = float(np.mean(~pos))
    return out


def diagnose(models: ScoreModel | CrossFitScores, episodes: list[Episode], names: list[str], radius: int = 8,
             truth: list[np.ndarray] | None = None, kinds: list[list[str]] | None = None) -> Diagnosis:
    """``names``: the episodes' demo names (each is read by the model of its fold when cross-fitted);
    ``truth``/``kinds``: per episode, the expert's ground-truth SA ``(T,)`` and phase kinds."""
    grads, atts, masks = [], [], {"any": [], "grasp": [], "release": []}
    for name, ep in zip(names, episodes, strict=True):
        model = models.for_demo(name)
        x, c = model.pairs(ep)
        g = model.estimator.log_prob_gradient(x, c, space="normalized")  # (T, D_x)
        grads.append(g**2)
        atts.append(np.sum(g**2, axis=1))
        events = gripper_events(ep.actions)
        for kind in masks:
            masks[kind].append(event_mask(ep.length, events, radius, None if kind == "any" else kind))
    sq = np.concatenate(grads)
    att = np.concatenate(atts)
    ratios = {kind: near_ratio(att, np.concatenate(parts)) for kind, parts in masks.items()}
    r = models.estimator.report
    result = Diagnosis(r.label_sigma, r.heldout, group_shares(models.features.groups(), sq), ratios,
                       len(episodes), len(att))
    if isinstance(models, CrossFitScores):
        result.fold_gains = [_gain_at(m.estimator.report, r.label_sigma) for m in models.models]
    if truth is not None and kinds is not None:
        t = np.concatenate(truth)
        result.truth = compare_with_truth(att, t, np.concatenate([np.asarray(k) for k in kinds]))
        near = np.concatenate(masks["grasp"])
        result.truth["truth near / elsewhere (grasp window)"] = float(t[near].mean() / max(t[~near].mean(), 1e-12))
    return result


def _gain_at(report, sigma: float) -> float:
    rows = [row for row in report.heldout if np.isclose(row.sigma, sigma)]
    return rows[0].gain if rows else float("nan")


def label_agreement(labels: dict[str, dict[str, np.ndarray]], actions: dict[str, np.ndarray],
                    radius: int = 8) -> tuple[dict, list[dict]]:
    """Two (or more) label sets on the same demos, e.g. state SA and latent SA (issue J).

    ``labels``: ``{set name: {demo: (T,)}}``, every set holding the demos of ``actions``
    (``{demo: (T, D_a)}``, the recorded actions, whose gripper command marks the grasp). Returns the
    summary (pooled and per-demo median Spearman of each pair of sets; each set's mean SA within
    ``radius`` steps of the grasp over its mean elsewhere) and one row per demo with the same
    figures for that demo alone. Spearman is rank based, so the sets' scales do not matter."""
    from itertools import combinations

    from scipy.stats import spearmanr

    names = list(labels)
    if len(names) < 2:
        raise ValueError(f"label_agreement needs two label sets, got {names}")
    for name in names:
        for demo, a in actions.items():
            if demo not in labels[name]:
                raise KeyError(f"label set {name!r} has no labels for {demo}")
            if labels[name][demo].shape != (len(a),):
                raise ValueError(f"label set {name!r}, {demo}: labels of shape {labels[name][demo].shape}, "
                                 f"the demo has {len(a)} steps")

    rows, near_all = [], []
    for demo, a in actions.items():
        near = event_mask(len(a), gripper_events(a), radius, "grasp")
        near_all.append(near)
        row = {"kind": "demo", "demo": demo, "steps": len(a), "grasp_steps": int(near.sum())}
        for x, y in combinations(names, 2):
            row[f"spearman {x}~{y}"] = float(spearmanr(labels[x][demo], labels[y][demo]).statistic)
        for name in names:
            row[f"near_grasp_ratio {name}"] = near_ratio(labels[name][demo], near)
        rows.append(row)
    near = np.concatenate(near_all)
    pooled = {name: np.concatenate([labels[name][d] for d in actions]) for name in names}  # (sum T,)
    summary = {"kind": "summary", "demos": len(actions), "steps": int(near.size), "radius": radius}
    for x, y in combinations(names, 2):
        summary[f"spearman {x}~{y}"] = float(spearmanr(pooled[x], pooled[y]).statistic)
        summary[f"spearman {x}~{y} per-demo median"] = float(np.nanmedian([r[f"spearman {x}~{y}"] for r in rows]))
    for name in names:
        summary[f"near_grasp_ratio {name}"] = near_ratio(pooled[name], near)
    return summary, rows
