"""SA for an anisotropic disturbance: sensitivity to moving the object (issue D, variant (b)).

The paper's SA takes an isotropic observation disturbance ``δo ~ N(0, ε² τ^{2γ} I)``. The same
derivation with ``δo ~ N(0, ε² τ^{2γ} Σ)`` gives ``Att_Σ(o) = E ||Σ^{1/2} ∇_o log π(a|o)||²``
(DESIGN.md). A disturbance that moves the object horizontally by ``d`` changes the observation
by ``J d``, with ``J = ∂x/∂d`` ``(D_x, 2)``: every feature that carries the object's position (its
world position, and its position relative to the gripper, in both history frames). With
``Σ = J Jᵀ``::

    Att_obj(o) = ||Jᵀ ∇_x log π(a|o)||² = Σ_{axis ∈ x, y} (∇_x log π · J[:, axis])²

``J`` is measured, not assumed: each recorded state is restored in the simulator with the object
moved by ±``delta`` along each axis and the features are re-read (central differences), so
relative-pose features in the gripper frame (Can) come out right. Units: normalised features per
metre; like all SA, the scale is absorbed by C_att.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from sahorizon.data.hdf5 import DemoFile, Episode
from sahorizon.envs.disturbance import displaced_state
from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.outputs import LABELS, guard_output
from sahorizon.progress import Progress, emit


def _features_at(env: RobosuiteEnv, states: np.ndarray, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    frames = [env.set_state(s) for s in states]
    return {k: np.stack([f[k] for f in frames]) for k in keys}


def displacement_jacobian(env: RobosuiteEnv, episode: Episode, model, delta: float = 0.005,
                          axes: tuple[int, ...] = (0, 1)) -> np.ndarray:
    """``(T, D_x, len(axes))``: normalised features per metre of object displacement along ``axes``."""
    keys = model.features.config.keys
    cols = []
    for axis in axes:
        shift = np.zeros(3)
        shift[axis] = delta
        plus = _features_at(env, np.stack([displaced_state(env, s, shift) for s in episode.states]), keys)
        minus = _features_at(env, np.stack([displaced_state(env, s, -shift) for s in episode.states]), keys)
        xp, xm = model.features.episode(plus), model.features.episode(minus)  # (T, D_x) raw features
        norm = model.estimator.normalizer
        xp = norm.normalize("obs", torch.from_numpy(xp).float()).double().numpy()
        xm = norm.normalize("obs", torch.from_numpy(xm).float()).double().numpy()
        cols.append((xp - xm) / (2 * delta))
    return np.stack(cols, axis=-1)


def object_attention(model, episode: Episode, jacobian: np.ndarray) -> np.ndarray:
    """``(T,)`` ``||Jᵀ ∇_x log π(a_t|x_t)||²`` at the recorded actions."""
    x, c = model.pairs(episode)
    grad = model.estimator.log_prob_gradient(x, c, space="normalized")  # (T, D_x)
    return np.sum(np.einsum("td,tda->ta", grad, jacobian) ** 2, axis=1)


def object_labels(data: str | Path, scores: str | Path, out: str | Path,
                  progress: Progress | None = None, overwrite: bool = False) -> Path:
    """Label every demo of ``data`` with ``Att_obj`` from the score model(s) in ``scores``
    (``out``: see :func:`sahorizon.attention.labels.label_demos`)."""
    from sahorizon.attention.labels import load_scores, write_labels
    from sahorizon.envs.robosuite_env import EnvConfig

    guard_output(out, LABELS, overwrite=overwrite, inputs=(data, scores))
    models = load_scores(scores)
    labels = {}
    with DemoFile(data, obs_keys=models.features.config.keys) as f:
        env = RobosuiteEnv(EnvConfig(f.task))
        try:
            names = f.demo_names
            for i, name in enumerate(names):
                episode = f.load(name)
                model = models.for_demo(name)
                labels[name] = object_attention(model, episode, displacement_jacobian(env, episode, model))
                emit(progress, "object-direction SA", i + 1, len(names), unit="demo")
        finally:
            env.close()
    attrs = {"source": Path(data).name, "scores": str(scores), "label_sigma": models.estimator.label_sigma,
             "norm": "squared", "expectation": "dataset", "space": "normalized", "n_samples": 1,
             "sigma": "object horizontal position (J J^T)"}
    return write_labels(out, labels, attrs)
