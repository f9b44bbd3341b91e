"""Offline replay of the SA rule along demonstrations: where would it resample?

Along each demo, with a forecast ``(T_H,)`` for the chunk that would start at each step ``t`` —
the labels themselves, ``att[t : t + T_H]`` (the last value repeated past the end; labels, or the
expert's ground truth), or the forecaster's output on the demo's own action window — the rule is
stepped as in closed loop: at ``t`` it executes ``T_a = sa_horizon(forecast_t)`` and resamples
at ``t + T_a``, with one C_att bisected
so the mean T_a over all chunks is ``T_avg``. It then reports the mean T_a of chunks that start
in the ``window`` steps before a grasp (gripper command open -> closed) or a release, against
the rest. If SA is to help against disturbances near the object, chunks before the grasp must
come out shorter than elsewhere; issue D's probe found them the same length (16-17 of 16).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sahorizon.attention.diagnose import gripper_events
from sahorizon.horizon import sa_horizon, sa_rate
from sahorizon.rules.threshold import bisect_threshold
from sahorizon.timeline import chunk_index_matrix


def label_windows(att: np.ndarray, pred_horizon: int) -> np.ndarray:
    """Per-step labels ``(T,)`` -> the forecast a perfect forecaster would give at each step ``(T, T_H)``."""
    att = np.asarray(att, dtype=np.float64)
    return att[chunk_index_matrix(len(att), pred_horizon)]


def replay_schedule(forecasts: np.ndarray, c_att: float, gamma: float = 0.5, t_min: int = 1) -> list[tuple[int, int]]:
    """``[(t, T_a)]`` for one demo from its per-step forecasts ``(T, T_H)``: the chunks the rule would execute."""
    t, out = 0, []
    while t < len(forecasts):
        t_a = sa_horizon(forecasts[t], c_att, gamma, t_min)
        out.append((t, t_a))
        t += t_a
    return out


@dataclass
class ReplayResult:
    c_att: float
    mean_exec_horizon: float
    converged: bool
    before: dict[str, float]  # event kind -> mean T_a of chunks starting in the window before it
    before_chunks: dict[str, int]
    elsewhere: float  # mean T_a of all other chunks
    demos: int
    window: int
    schedules: dict[str, list[tuple[int, int]]] = field(default_factory=dict)

    def lines(self) -> list[str]:
        out = [f"{self.demos} demos, C_att {self.c_att:.4g} -> mean T_a {self.mean_exec_horizon:.2f}"
               f"{'' if self.converged else ' (bisection did not reach the target)'}"]
        for kind, value in self.before.items():
            label = f"chunks starting in the {self.window} steps before a {kind}"
            out.append(f"  {label:<48}: mean T_a {value:5.2f} ({self.before_chunks[kind]} chunks)")
        out.append(f"  {'all other chunks':<48}: mean T_a {self.elsewhere:5.2f}")
        return out


def replay(forecasts: dict[str, np.ndarray], actions: dict[str, np.ndarray], target_avg_horizon: float = 16.0,
           gamma: float = 0.5, t_min: int = 1, window: int = 20) -> ReplayResult:
    """``forecasts``/``actions``: per demo, ``(T, T_H)`` forecasts and the recorded actions ``(T, 7)``."""
    names = sorted(forecasts)
    if not names:
        raise ValueError("no demos to replay")

    def measure(c_att: float):
        schedules = {n: replay_schedule(forecasts[n], c_att, gamma, t_min) for n in names}
        horizons = [t_a for s in schedules.values() for _, t_a in s]
        return float(np.mean(horizons)), horizons, schedules

    typical = float(np.median(sa_rate(np.concatenate([forecasts[n][:, 0] for n in names]), gamma)))
    cal, schedules = bisect_threshold(measure, target_avg_horizon, 0.5, max_iterations=40,
                                      initial=max(typical * target_avg_horizon, 1e-12))
    groups: dict[str, list[int]] = {"grasp": [], "release": [], "other": []}
    for n in names:
        events = gripper_events(actions[n])
        for t, t_a in schedules[n]:
            kind = next((k for e, k in events if e - window <= t < e), "other")
            groups[kind].append(t_a)
    before = {k: float(np.mean(v)) for k, v in groups.items() if k != "other" and v}
    return ReplayResult(cal.threshold, cal.mean_exec_horizon, cal.converged, before,
                        {k: len(groups[k]) for k in before}, float(np.mean(groups["other"])),
                        len(names), window, schedules)


def forecaster_windows(forecaster, episode) -> np.ndarray:
    """The forecaster's output ``(T, T_H)`` on each step's own dataset action window (padded past the end)."""
    t_h = forecaster.config.pred_horizon
    x = forecaster.features.episode(episode.obs)  # (T, D_x)
    chunks = episode.actions[chunk_index_matrix(episode.length, t_h)]  # (T, T_H, 7)
    return forecaster.predict(x, chunks)


def replay_demos(data, labels=None, forecaster=None, split: str = "valid", pred_horizon: int | None = None,
                 target_avg_horizon: float = 16.0, gamma: float = 0.5, t_min: int = 1, window: int = 20) -> ReplayResult:
    """Replay over ``data``'s ``split`` demos ("all" for every demo) with SA from a label file
    (a perfect forecast of those labels) or from a forecaster folder."""
    from sahorizon.data.hdf5 import DemoFile

    if (labels is None) == (forecaster is None):
        raise ValueError("give exactly one of labels (a label file) or forecaster (a forecaster folder)")
    model = None
    if forecaster is not None:
        from sahorizon.attention.forecaster import Forecaster

        model = Forecaster.load(forecaster)
        pred_horizon = model.config.pred_horizon
    elif pred_horizon is None:
        raise ValueError("replaying labels needs pred_horizon (T_H)")
    with DemoFile(data) as f:
        names = list(f.demo_names) if split == "all" else f.split(split)
        if not names:
            raise ValueError(f"{data}: mask/{split} lists no demos")
        episodes = {n: f.load(n) for n in names}
    if model is not None:
        forecasts = {n: forecaster_windows(model, ep) for n, ep in episodes.items()}
    else:
        from sahorizon.attention.labels import read_labels

        found = read_labels(labels, names)
        forecasts = {n: label_windows(found[n], pred_horizon) for n in names}
    return replay(forecasts, {n: ep.actions for n, ep in episodes.items()}, target_avg_horizon, gamma, t_min, window)
